//! The built-in object library: reproducible, loadable, real-sized, watertight, textured, with
//! symmetries that really are symmetries of the textured appearance, and exportable to BOP.

use std::collections::{BTreeMap, HashMap};
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use physcell::geometry::mesh::Mesh;
use physcell::geometry::mesh_io::{LoadOptions, load_mesh, load_mesh_with};
use physcell::geometry::mesh_ops::{MeshOps, MeshRequirements};
use physcell::objects::{
    BUILTIN_SEED, ObjectError, ObjectId, ObjectLibrary, ObjectModel, generate_builtin_library,
    read_models_info,
};

fn builtin_dir() -> PathBuf {
    crate::common::repo().join("sim/objects")
}

fn library() -> &'static ObjectLibrary {
    static LIBRARY: OnceLock<ObjectLibrary> = OnceLock::new();
    LIBRARY.get_or_init(|| ObjectLibrary::load(&builtin_dir()).unwrap_or_else(|e| panic!("{e}")))
}

/// Every file under `dir`, relative path → bytes.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(
                    path.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&path).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn committed_library_is_exactly_what_the_generator_writes() {
    let dir = tempfile::tempdir().unwrap();
    generate_builtin_library(dir.path(), BUILTIN_SEED).unwrap();
    let generated = tree(dir.path());
    let committed = tree(&builtin_dir());
    assert_eq!(
        generated.keys().collect::<Vec<_>>(),
        committed.keys().collect::<Vec<_>>(),
        "file lists differ: run `cargo run --example generate_builtin_objects`"
    );
    for (name, bytes) in &generated {
        assert!(
            committed[name] == *bytes,
            "{} differs from the generator's output",
            name.display()
        );
    }
    // Another seed paints other textures on the same shapes.
    let other = tempfile::tempdir().unwrap();
    generate_builtin_library(other.path(), BUILTIN_SEED + 1).unwrap();
    let other = tree(other.path());
    for (name, bytes) in &generated {
        if name.ends_with("texture.png") {
            assert!(other[name] != *bytes, "{}", name.display());
        }
        if name.ends_with("mesh.obj") {
            // Only the header line naming the seed differs.
            let strip = |b: &[u8]| {
                String::from_utf8_lossy(b)
                    .lines()
                    .skip(1)
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            assert_eq!(strip(&other[name]), strip(bytes));
        }
    }
    // The whole library stays small.
    let total: usize = committed.values().map(Vec::len).sum();
    assert!(total < 3_000_000, "{total} bytes");
}

/// Object name → the APC 2016 model it reproduces.
const APC_NAMES: [(&str, &str); 12] = [
    ("crayola_24_ct", "crayola_24_ct"),
    ("kleenex_tissue_box", "kleenex_tissue_box"),
    ("jane_eyre_dvd", "jane_eyre_dvd"),
    ("laugh_out_loud_joke_book", "laugh_out_loud_joke_book"),
    ("dove_beauty_bar", "dove_beauty_bar"),
    ("expo_eraser", "expo_dry_erase_board_eraser"),
    ("ticonderoga_12_pencils", "ticonderoga_12_pencils"),
    (
        "folgers_classic_roast_coffee",
        "folgers_classic_roast_coffee",
    ),
    ("scotch_duct_tape", "scotch_duct_tape"),
    ("rawlings_baseball", "rawlings_baseball"),
    ("dasani_water_bottle", "dasani_water_bottle"),
    ("elmers_school_glue", "elmers_washable_no_run_school_glue"),
];

fn sorted_extents(mesh: &Mesh) -> [f64; 3] {
    let e = mesh.bounds().unwrap().extents();
    let mut v = [e.x, e.y, e.z];
    v.sort_by(f64::total_cmp);
    v
}

/// Welds positions to the micrometre; every edge must be used once in each direction.
fn assert_watertight(name: &str, mesh: &Mesh) {
    let key = |i: u32| mesh.positions[i as usize].map(|v| (v as f64 * 1e6).round() as i64);
    let mut edges: HashMap<([i64; 3], [i64; 3]), u32> = HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            *edges.entry((key(t[k]), key(t[(k + 1) % 3]))).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &edges {
        assert!(
            n == 1 && edges.get(&(b, a)) == Some(&1),
            "{name}: edge {a:?}->{b:?} not closed"
        );
    }
}

#[test]
fn library_loads_real_sized_watertight_textured_objects() {
    let lib = library();
    assert!(lib.warnings().is_empty(), "{:?}", lib.warnings());
    let objects = lib.objects();
    assert_eq!(objects.len(), 12);
    let ids: Vec<u32> = objects.iter().map(|o| o.id.0).collect();
    let mut sorted = ids.clone();
    sorted.sort();
    assert_eq!(sorted, (1..=12).collect::<Vec<_>>());
    // The built-in objects' sizes are checked against the APC models they stand for.
    let apc = crate::common::full_corpus("the built-in objects' sizes against the APC models")
        .map(|c| c.join("apc2016/obj_models"));
    for object in objects {
        let name = object.name.as_str();
        let mesh = &object.mesh;
        mesh.validate(&MeshRequirements::surface()).unwrap();
        assert_watertight(name, mesh);
        // Outward: positive volume, and face normals agree with vertex normals.
        let mut volume = 0.0;
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| Vector3::from(mesh.positions[i as usize].map(|v| v as f64)));
            volume += a.dot(&b.cross(&c)) / 6.0;
            let n = (b - a).cross(&(c - a));
            for &i in t {
                assert!(
                    n.dot(&Vector3::from(mesh.normals[i as usize].map(|v| v as f64))) > 0.0,
                    "{name}: {t:?}"
                );
            }
        }
        assert!(volume > 0.0, "{name}");
        // Centred on the bounding box.
        assert!(
            mesh.bounds().unwrap().center().coords.norm() < 2e-6,
            "{name}"
        );
        // Real dimensions: those of the APC model, within 1.5 mm on each side.
        if let Some(apc) = &apc {
            let apc_name = APC_NAMES.iter().find(|(n, _)| *n == name).unwrap().1;
            let apc_mesh = load_mesh(crate::common::apc_obj(&apc.join(apc_name)))
                .unwrap()
                .mesh;
            let (ours, theirs) = (sorted_extents(mesh), sorted_extents(&apc_mesh));
            for k in 0..3 {
                assert!(
                    (ours[k] - theirs[k]).abs() < 0.0015,
                    "{name}: {ours:?} vs APC {theirs:?}"
                );
            }
        }
        // Triangle budgets: boxes a few hundred, round things 1-4k.
        let n = mesh.triangles.len();
        let is_box = mesh.positions.len() < 400;
        assert!(
            if is_box {
                (150..=600).contains(&n)
            } else {
                (1000..=4000).contains(&n)
            },
            "{name}: {n} triangles"
        );
        // A real texture, not a flat colour.
        let tex = mesh.texture.as_ref().unwrap();
        assert!(tex.width <= 256 && tex.height <= 256);
        // Its colours spread (print on a background), per channel standard deviation.
        let n = (tex.rgb.len() / 3) as f64;
        let spread = (0..3)
            .map(|k| {
                let values = tex.rgb.iter().skip(k).step_by(3).map(|&v| v as f64);
                let mean = values.clone().sum::<f64>() / n;
                (values.map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
            })
            .fold(0.0, f64::max);
        assert!(spread > 15.0, "{name}: colour spread {spread:.1}");
        assert!(object.mass > 0.0 && object.friction > 0.0);
        assert!((object.diameter - mesh.diameter()).abs() < 1e-12);
    }
}

/// A coarse colour histogram (4 levels per channel) of what a camera would see: colours of
/// area-uniform surface samples.
fn histogram(object: &ObjectModel) -> Vec<f64> {
    let samples = object.mesh.sample_surface(4000, 11).unwrap();
    let mut h = vec![0.0; 64];
    for s in &samples {
        let c = object
            .mesh
            .surface_color(s.triangle, s.barycentric)
            .unwrap();
        h[(c[0] / 64) as usize * 16 + (c[1] / 64) as usize * 4 + (c[2] / 64) as usize] +=
            1.0 / samples.len() as f64;
    }
    h
}

#[test]
fn objects_look_different_from_each_other() {
    let objects = library().objects();
    let hists: Vec<Vec<f64>> = objects.iter().map(histogram).collect();
    for i in 0..objects.len() {
        for j in i + 1..objects.len() {
            // Total variation distance between the colour distributions.
            let tv: f64 = hists[i]
                .iter()
                .zip(&hists[j])
                .map(|(a, b)| (a - b).abs())
                .sum::<f64>()
                / 2.0;
            assert!(
                tv > 0.25,
                "{} and {} look alike (colour distance {tv:.2})",
                objects[i].name,
                objects[j].name
            );
        }
    }
}

/// Fraction of surface samples whose colour changes by more than 40 levels (any channel)
/// when the object is moved by `s`, read where `s` puts each sample.
fn changed_fraction(mesh: &Mesh, s: &Isometry3<f64>) -> f64 {
    let samples = mesh.sample_surface(300, 5).unwrap();
    let changed = samples
        .iter()
        .filter(|p| {
            let before = mesh.surface_color(p.triangle, p.barycentric).unwrap();
            let q = s * p.position;
            let (t, w) = crate::common::locate(mesh, [q.x, q.y, q.z]);
            let after = mesh.surface_color(t, w).unwrap();
            (0..3).any(|k| (before[k] as i32 - after[k] as i32).abs() > 40)
        })
        .count();
    changed as f64 / samples.len() as f64
}

fn turn(axis: Vector3<f64>, angle: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_scaled_axis(axis * angle),
    )
}

#[test]
fn declared_symmetries_keep_the_appearance_and_undeclared_ones_break_it() {
    let lib = library();
    for object in lib.objects() {
        let sym = &object.symmetries;
        let mut declared: Vec<Isometry3<f64>> = sym.discrete.clone();
        for c in &sym.continuous {
            for angle in [0.37, 1.9, 4.4] {
                declared.push(c.at(angle));
                declared.extend(sym.discrete.iter().map(|d| c.at(angle) * d));
            }
        }
        for s in &declared {
            let f = changed_fraction(&object.mesh, s);
            assert!(
                f < 0.03,
                "{}: declared symmetry {s} changes {:.0}% of the surface",
                object.name,
                f * 100.0
            );
        }
        // Transforms that map the *shape* onto itself but are not declared must be visible.
        let round = object.mesh.positions.len() > 400;
        let ball = object.name == "rawlings_baseball";
        let candidates: Vec<Isometry3<f64>> = if ball {
            vec![
                turn(Vector3::z(), FRAC_PI_2),
                turn(Vector3::x(), FRAC_PI_2),
                turn(Vector3::new(1.0, 1.0, 0.0).normalize(), PI),
            ]
        } else if round {
            vec![
                turn(Vector3::z(), FRAC_PI_2),
                turn(Vector3::z(), PI),
                turn(Vector3::z(), 2.0),
                turn(Vector3::x(), PI),
            ]
        } else {
            vec![
                turn(Vector3::x(), PI),
                turn(Vector3::y(), PI),
                turn(Vector3::z(), PI),
            ]
        };
        for s in candidates {
            let is_declared =
                sym.rotation_distance(&UnitQuaternion::identity(), &s.rotation) < 1e-6;
            if is_declared {
                continue;
            }
            let f = changed_fraction(&object.mesh, &s);
            assert!(
                f > 0.1,
                "{}: undeclared {s} changes only {:.0}% of the surface",
                object.name,
                f * 100.0
            );
        }
    }
    let kinds: Vec<(&str, usize, usize)> = lib
        .objects()
        .iter()
        .filter(|o| !o.symmetries.is_empty())
        .map(|o| {
            (
                o.name.as_str(),
                o.symmetries.discrete.len(),
                o.symmetries.continuous.len(),
            )
        })
        .collect();
    assert_eq!(
        kinds,
        [
            ("expo_eraser", 1, 0),
            ("rawlings_baseball", 3, 0),
            ("scotch_duct_tape", 1, 1)
        ]
    );
}

#[test]
fn symmetry_aware_distance_on_library_objects() {
    let lib = library();
    let tape = lib.by_name("scotch_duct_tape").unwrap();
    let ball = lib.by_name("rawlings_baseball").unwrap();
    let can = lib.by_name("folgers_classic_roast_coffee").unwrap();
    let r = UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1);
    let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2.2);
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
    assert!(tape.symmetries.rotation_distance(&r, &(r * spin * flip)) < 1e-9);
    assert!(ball.symmetries.rotation_distance(&r, &(r * flip)) < 1e-9);
    assert!((ball.symmetries.rotation_distance(&r, &(r * spin)) - (PI - 2.2)).abs() < 1e-9);
    // The printed can: a turn about its axis is a real error.
    assert!((can.symmetries.rotation_distance(&r, &(r * spin)) - 2.2).abs() < 1e-9);
}

#[test]
fn builtin_library_exports_to_bop_and_reads_back() {
    let lib = library();
    let dir = tempfile::tempdir().unwrap();
    lib.export_bop(dir.path()).unwrap();
    let infos = read_models_info(&dir.path().join("models/models_info.json")).unwrap();
    assert_eq!(infos.len(), 12);
    for object in lib.objects() {
        let info = &infos[&object.id];
        assert!((info.diameter - object.diameter * 1000.0).abs() < 1e-9);
        let b = object.mesh.bounds().unwrap();
        assert!(
            (info.size_x - b.extents().x * 1000.0).abs() < 1e-9
                && (info.min_z - b.min.z * 1000.0).abs() < 1e-9
        );
        assert_eq!(
            info.symmetries_discrete.len(),
            object.symmetries.discrete.len()
        );
        assert_eq!(
            info.symmetries_continuous.len(),
            object.symmetries.continuous.len()
        );
        let stem = format!("obj_{:06}", object.id.0);
        let ply = load_mesh_with(
            &dir.path().join(format!("models/{stem}.ply")),
            &LoadOptions::millimetres(),
        )
        .unwrap();
        assert!(ply.warnings.is_empty(), "{:?}", ply.warnings);
        let ply = ply.mesh;
        assert_eq!(ply.triangles, object.mesh.triangles);
        assert_eq!(
            ply.texture, object.mesh.texture,
            "texture written beside the PLY and found again"
        );
        for (p, q) in ply.positions.iter().zip(&object.mesh.positions) {
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-6);
            }
        }
    }
    // The tape's symmetries in BOP units.
    let tape = &infos[&ObjectId(9)];
    assert_eq!(tape.symmetries_continuous[0].axis, [0.0, 0.0, 1.0]);
    assert_eq!(
        tape.symmetries_discrete[0],
        [
            1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0
        ]
    );
}

/// Copies two built-in objects into a fresh library folder.
fn scratch_library(names: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for name in names {
        let from = builtin_dir().join(name);
        let to = dir.path().join(name);
        std::fs::create_dir(&to).unwrap();
        for entry in std::fs::read_dir(&from).unwrap() {
            let path = entry.unwrap().path();
            std::fs::copy(&path, to.join(path.file_name().unwrap())).unwrap();
        }
    }
    dir
}

#[test]
fn library_reports_duplicates_empty_folders_and_stray_folders() {
    let dir = scratch_library(&["dove_beauty_bar", "expo_eraser"]);
    std::fs::create_dir(dir.path().join("notes")).unwrap();
    let lib = ObjectLibrary::load(dir.path()).unwrap();
    assert_eq!(
        lib.objects()
            .iter()
            .map(|o| o.name.as_str())
            .collect::<Vec<_>>(),
        ["dove_beauty_bar", "expo_eraser"]
    );
    assert!(
        lib.warnings()[0].contains("notes: no object.toml; skipped"),
        "{:?}",
        lib.warnings()
    );
    assert!(lib.get(ObjectId(6)).is_some() && lib.get(ObjectId(99)).is_none());

    let toml = dir.path().join("expo_eraser/object.toml");
    let text = std::fs::read_to_string(&toml).unwrap();
    std::fs::write(&toml, text.replace("id = 6", "id = 5")).unwrap();
    let err = ObjectLibrary::load(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("expo_eraser/object.toml: id = 5: already used by")
            && err.contains("dove_beauty_bar/object.toml"),
        "{err}"
    );
    std::fs::write(
        &toml,
        text.replace("\"expo_eraser\"", "\"dove_beauty_bar\""),
    )
    .unwrap();
    let err = ObjectLibrary::load(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("name = \"dove_beauty_bar\": already used by"),
        "{err}"
    );
    std::fs::write(&toml, text.replace("mass = 0.045", "mass = -1")).unwrap();
    let err = ObjectLibrary::load(dir.path()).unwrap_err().to_string();
    assert!(
        err.ends_with("expo_eraser/object.toml: mass = -1: must be > 0"),
        "{err}"
    );

    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(
        ObjectLibrary::load(empty.path()),
        Err(ObjectError::Empty { .. })
    ));
    assert!(matches!(
        ObjectLibrary::load(&empty.path().join("missing")),
        Err(ObjectError::Io { .. })
    ));
}
