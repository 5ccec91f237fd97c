//! The real object models of the paper's experiments load, with the right colour source.

use physcell::geometry::mesh::Mesh;
use physcell::geometry::mesh_io::load_mesh;
use physcell::geometry::mesh_ops::{MeshOps, MeshRequirements};

/// Checks every property a loaded object model must have; returns its diameter (m).
fn check_plausible(path: &std::path::Path, mesh: &Mesh) -> f64 {
    mesh.validate(&MeshRequirements::surface())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(!mesh.triangles.is_empty(), "{}", path.display());
    assert!(mesh.positions.iter().flatten().all(|v| v.is_finite()));
    let d = mesh.diameter();
    assert!(
        (0.02..=0.5).contains(&d),
        "{}: diameter {d} m",
        path.display()
    );
    d
}

/// The `Kd` line of the object's MTL, as bytes.
fn mtl_kd(dir: &std::path::Path) -> [u8; 3] {
    let mtl = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mtl"))
        .unwrap();
    let text = std::fs::read_to_string(mtl).unwrap();
    let kd: Vec<f32> = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("Kd "))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    [0, 1, 2].map(|k| (kd[k] * 255.0).round() as u8)
}

#[test]
fn all_apc_objects_load_with_texture_or_warned_flat_colour() {
    let missing_upstream = [
        "crayola_24_ct",
        "i_am_a_bunny_book",
        "jane_eyre_dvd",
        "laugh_out_loud_joke_book",
    ];
    let Some(corpus) = crate::common::full_corpus("the 16 APC objects") else {
        return;
    };
    let dirs = crate::common::apc_objects(&corpus);
    assert_eq!(dirs.len(), 16);
    for dir in dirs {
        let path = crate::common::apc_obj(&dir);
        let loaded = load_mesh(&path).unwrap_or_else(|e| panic!("{e}"));
        let d = check_plausible(&path, &loaded.mesh);
        let name = dir.file_name().unwrap().to_string_lossy().to_string();
        let mesh = &loaded.mesh;
        eprintln!(
            "{name}: {} v, {} t, d = {d:.4}, warnings {:?}",
            mesh.positions.len(),
            mesh.triangles.len(),
            loaded.warnings
        );
        if missing_upstream.contains(&name.as_str()) {
            assert!(mesh.texture.is_none() && mesh.colors.is_none(), "{name}");
            assert_eq!(loaded.warnings.len(), 1, "{name}: {:?}", loaded.warnings);
            let kd = mtl_kd(&dir);
            let w = &loaded.warnings[0];
            let expected = format!(
                "not found; using flat colour ({},{},{}) from Kd",
                kd[0], kd[1], kd[2]
            );
            assert!(
                w.contains(&expected) && w.contains(&format!("{name}.png")),
                "{w}"
            );
            assert_eq!(mesh.base_color, kd);
        } else {
            assert!(loaded.warnings.is_empty(), "{name}: {:?}", loaded.warnings);
            let tex = mesh
                .texture
                .as_ref()
                .unwrap_or_else(|| panic!("{name}: no texture"));
            assert!(mesh.uvs.is_some() && tex.width >= 512, "{name}");
            // The texture is really sampled: the object is not one flat colour.
            let colours: std::collections::BTreeSet<[u8; 3]> = (0..mesh.positions.len())
                .map(|i| mesh.vertex_color(i).unwrap())
                .collect();
            assert!(
                colours.len() > 4,
                "{name}: {} distinct vertex colours",
                colours.len()
            );
        }
    }
}

/// Diameters (mm) of the BOP `lm` models, as BOP's models_info.json gives them; the LINEMOD
/// files here are those models divided by 1000, so the exact diameter must agree.
const BOP_LM_DIAMETERS_MM: [f64; 15] = [
    102.09865663,
    247.50624233,
    167.35486092,
    172.49224865,
    201.40358597,
    154.54551808,
    124.26430816,
    261.47178102,
    108.99920102,
    164.62758848,
    175.88933422,
    145.54287471,
    278.07811733,
    282.60129399,
    212.35825148,
];

#[test]
fn all_linemod_models_load_with_vertex_colours_and_bop_diameters() {
    let Some(corpus) = crate::common::full_corpus("the 15 LINEMOD models") else {
        return;
    };
    let models = crate::common::linemod_models(&corpus);
    assert_eq!(models.len(), 15);
    for (path, bop_diameter) in models.iter().zip(BOP_LM_DIAMETERS_MM) {
        let loaded = load_mesh(path).unwrap_or_else(|e| panic!("{e}"));
        assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
        let mesh = &loaded.mesh;
        let d = check_plausible(path, mesh);
        let colors = mesh.colors.as_ref().expect("vertex colours");
        assert!(mesh.texture.is_none() && mesh.uvs.is_none());
        let distinct: std::collections::BTreeSet<_> = colors.iter().collect();
        assert!(
            distinct.len() > 50,
            "{}: {} colours",
            path.display(),
            distinct.len()
        );
        eprintln!(
            "{}: d = {:.6} mm, BOP {bop_diameter}",
            path.display(),
            d * 1000.0
        );
        assert!(
            (d * 1000.0 - bop_diameter).abs() < 1e-3,
            "{}: {} mm vs BOP {bop_diameter}",
            path.display(),
            d * 1000.0
        );
    }
}

/// The duct tape has two textures: the loader packs them into one atlas, and every vertex must
/// still show the colour its own texture has at its own uv.
#[test]
fn two_texture_obj_keeps_every_vertex_colour_through_the_atlas() {
    use physcell::geometry::mesh_io::load_png;
    use physcell::geometry::mesh_ops::sample_texture;
    let Some(corpus) = crate::common::full_corpus("the scotch tape's two textures") else {
        return;
    };
    let dir = corpus.join("apc2016/obj_models/scotch_duct_tape");
    let path = dir.join("scotch_duct_tape.obj");
    let mesh = load_mesh(&path).unwrap().mesh;
    let textures = [0, 1]
        .map(|i| load_png(&dir.join(format!("scotch_duct_tape_tex_{i}.png")), 16384).unwrap());
    let atlas = mesh.texture.as_ref().unwrap();
    assert_eq!(
        atlas.width,
        textures.iter().map(|t| t.width + 4).sum::<u32>()
    );
    // Read the sub-meshes independently.
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) = tobj::load_obj(&path, &options).unwrap();
    let materials = materials.unwrap();
    let mut vertex = 0;
    let mut compared = 0;
    for model in &models {
        let name = materials[model.mesh.material_id.unwrap()]
            .diffuse_texture
            .clone()
            .unwrap();
        let texture = &textures[if name.ends_with("_0.png") { 0 } else { 1 }];
        for uv in model.mesh.texcoords.chunks_exact(2) {
            let (u, v) = (uv[0] as f64, uv[1] as f64);
            let expected = sample_texture(texture, [u, v]);
            let got = mesh.vertex_color(vertex).unwrap();
            // Within a texel of a tile edge the original wraps and the atlas clamps.
            let margin_u = 1.0 / texture.width as f64;
            let margin_v = 1.0 / texture.height as f64;
            if u > margin_u && u < 1.0 - margin_u && v > margin_v && v < 1.0 - margin_v {
                let diff = (0..3)
                    .map(|k| (expected[k] as i32 - got[k] as i32).abs())
                    .max()
                    .unwrap();
                assert!(diff <= 2, "vertex {vertex}: {got:?} vs {expected:?}");
                compared += 1;
            }
            vertex += 1;
        }
    }
    assert_eq!(vertex, mesh.positions.len());
    assert!(compared > 200, "{compared}");
}
