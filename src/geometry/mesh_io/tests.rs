//! Format-level tests on small files written here; the real corpora are in `tests/`.

use std::path::{Path, PathBuf};

use super::*;
use crate::geometry::mesh::Texture;
use crate::geometry::mesh_ops::sample_texture;

fn write(dir: &Path, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

/// A unit tetrahedron with outward triangles, uvs, colours and a 2x2 texture.
fn tetrahedron() -> Mesh {
    let positions = vec![
        [0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.1],
    ];
    let triangles = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    Mesh {
        normals: compute_vertex_normals(&positions, &triangles),
        positions,
        uvs: Some(vec![[0.25, 0.75], [0.75, 0.75], [0.25, 0.25], [0.75, 0.25]]),
        colors: None,
        triangles,
        texture: Some(Texture {
            width: 2,
            height: 2,
            rgb: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255],
        }),
        base_color: [1, 2, 3],
    }
}

fn assert_close(a: &[[f32; 3]], b: &[[f32; 3]], tol: f32) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        for k in 0..3 {
            assert!((x[k] - y[k]).abs() <= tol, "{x:?} vs {y:?}");
        }
    }
}

#[test]
fn ply_round_trips_in_both_encodings_with_scale() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = tetrahedron();
    for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
        let path = dir.path().join(format!("{format:?}.ply"));
        write_ply(&path, &mesh, format, 1000.0).unwrap();
        let back = load_mesh_with(&path, &LoadOptions::millimetres()).unwrap();
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        let back = back.mesh;
        assert_close(&back.positions, &mesh.positions, 1e-7);
        assert_close(&back.normals, &mesh.normals, 1e-6);
        assert_eq!(back.triangles, mesh.triangles);
        assert_eq!(back.uvs, mesh.uvs);
        // Colours are the texture sampled at each vertex's uv: the texel centres here.
        assert_eq!(
            back.colors.unwrap(),
            vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]
        );
        // Units really are millimetres in the file.
        let raw = load_mesh(&path).unwrap().mesh;
        assert_eq!(raw.positions[1], [100.0, 0.0, 0.0]);
    }
    // A BOP-style texture reference is followed on reading.
    let png = dir.path().join("tex.png");
    std::fs::write(&png, encode_png(mesh.texture.as_ref().unwrap()).unwrap()).unwrap();
    let path = dir.path().join("textured.ply");
    write_ply_textured(
        &path,
        &mesh,
        PlyFormat::BinaryLittleEndian,
        1.0,
        Some("tex.png"),
    )
    .unwrap();
    let back = load_mesh(&path).unwrap().mesh;
    assert_eq!(back.texture, mesh.texture);
    // Nothing but the outputs is left in the folder.
    let mut names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "Ascii.ply",
            "BinaryLittleEndian.ply",
            "tex.png",
            "textured.ply"
        ]
    );
}

#[test]
fn ply_reads_big_endian_float_colours_quads_and_point_clouds() {
    let dir = tempfile::tempdir().unwrap();
    // Binary big endian, double positions, float colours, one quad.
    let mut bytes = b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty double x\n\
property double y\nproperty double z\nproperty float red\nproperty float green\nproperty float blue\n\
element face 1\nproperty list uchar uint vertex_indices\nend_header\n"
        .to_vec();
    for (p, c) in [
        ([0.0, 0.0, 0.0], 1.0f32),
        ([1.0, 0.0, 0.0], 0.0),
        ([1.0, 1.0, 0.0], 0.5),
        ([0.0, 1.0, 0.0], 0.0),
    ] {
        for v in p {
            bytes.extend_from_slice(&f64::to_be_bytes(v));
        }
        for v in [c, 0.0, 1.0 - c] {
            bytes.extend_from_slice(&f32::to_be_bytes(v));
        }
    }
    bytes.push(4);
    for i in [0u32, 1, 2, 3] {
        bytes.extend_from_slice(&i.to_be_bytes());
    }
    let mesh = load_mesh(write(dir.path(), "be.ply", &bytes)).unwrap().mesh;
    assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(mesh.positions[2], [1.0, 1.0, 0.0]);
    assert_eq!(mesh.colors.as_ref().unwrap()[0], [255, 0, 0]);
    assert_eq!(mesh.colors.as_ref().unwrap()[1], [0, 0, 255]);
    // Computed normals: the quad faces +z.
    assert_eq!(mesh.normals, vec![[0.0, 0.0, 1.0]; 4]);

    // A point cloud: no face element, normals from the file, RGBA colours.
    let cloud = "ply\nformat ascii 1.0\ncomment a scan\nelement vertex 3\nproperty float x\nproperty float y\n\
property float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\n\
property uchar green\nproperty uchar blue\nproperty uchar alpha\nend_header\n\
0 0 0 0 0 2 10 20 30 255\n1 0 0 0 0 1 40 50 60 255\n0 1 0 0 1 0 70 80 90 0\n";
    let loaded = load_mesh(write(dir.path(), "cloud.ply", cloud)).unwrap();
    assert!(loaded.mesh.triangles.is_empty());
    assert_eq!(
        loaded.mesh.normals[0],
        [0.0, 0.0, 1.0],
        "file normals are normalised"
    );
    assert_eq!(loaded.mesh.colors.as_ref().unwrap()[2], [70, 80, 90]);
    assert_eq!(
        loaded.mesh.validate(&MeshRequirements::surface()),
        Err(MeshProblem::NoTriangles)
    );
}

fn header(vertices: usize, faces: usize) -> String {
    format!(
        "ply\nformat ascii 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\n\
property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
}

#[test]
fn ply_errors_name_file_and_problem() {
    let dir = tempfile::tempdir().unwrap();
    let ok_vertices = "0 0 0\n1 0 0\n0 1 0\n";
    let cases: Vec<(&str, String, &str)> = vec![
        ("negative.ply", format!("{}{ok_vertices}3 0 1 -1\n", header(3, 1)), "triangle 0 uses vertex -1, but there are only 3 vertices"),
        ("beyond.ply", format!("{}{ok_vertices}3 0 1 3\n", header(3, 1)), "uses vertex 3, but there are only 3"),
        ("nan.ply", format!("{}0 0 0\n1 1e999 0\n0 1 0\n3 0 1 2\n", header(3, 1)), "vertex 1 has a non-finite position"),
        ("line.ply", format!("{}0 0 0\n1 0 zero\n0 1 0\n3 0 1 2\n", header(3, 1)), "Line 11"),
        ("short.ply", format!("{}{ok_vertices}", header(3, 1)), "Unexpected end of file"),
        ("two.ply", format!("{}{ok_vertices}2 0 1\n", header(3, 1)), "face 0 has 2 vertex indices"),
        ("flat.ply", format!("{}0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n", header(3, 1)), "all 1 triangles have zero area"),
        ("same.ply", format!("{}1 1 1\n1 1 1\n1 1 1\n", header(3, 0)), "all 3 vertices are at one point"),
        ("huge.ply", format!("{}0 0 0\n200 0 0\n0 1 0\n3 0 1 2\n", header(3, 1)), "bounding box side in metres (a millimetre file needs scale 0.001) is 200"),
        ("count.ply", header(60_000_000, 0), "vertex count in the header is 60000000, the limit is 50000000"),
        ("lying.ply", header(1_000_000, 0), "declares 1000000 vertex elements"),
        ("noz.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n".into(), "no z property"),
        ("garbage.ply", "ply\nthis is not a header\n".into(), "PLY parse error"),
    ];
    for (name, text, expected) in cases {
        let path = write(dir.path(), name, text);
        let err = load_mesh(&path).unwrap_err().to_string();
        assert!(err.starts_with(&path.display().to_string()), "{err}");
        assert!(err.contains(expected), "{name}: {err}");
    }
    // A binary header promising far more than the file holds is refused before reading.
    let mut bin =
        b"ply\nformat binary_little_endian 1.0\nelement vertex 40000000\nproperty float x\n\
property float y\nproperty float z\nend_header\n"
            .to_vec();
    bin.extend_from_slice(&[0; 24]);
    let err = load_mesh(write(dir.path(), "bin.ply", bin))
        .unwrap_err()
        .to_string();
    assert!(err.contains("at least 480000000 bytes"), "{err}");
}

#[test]
fn general_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing.obj");
    assert!(matches!(
        load_mesh(&missing),
        Err(MeshError::NotFound { .. })
    ));
    assert!(matches!(
        load_mesh(dir.path().join("nothing.off")),
        Err(MeshError::NotFound { .. })
    ));
    let off = write(dir.path(), "cube.off", "OFF\n");
    let err = load_mesh(&off).unwrap_err();
    assert!(
        matches!(&err, MeshError::UnknownFormat { extension, .. } if extension == "off"),
        "{err}"
    );
    let upper = write(
        dir.path(),
        "UPPER.PLY",
        format!("{}0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", header(3, 1)),
    );
    assert_eq!(load_mesh(upper).unwrap().mesh.triangles.len(), 1);
    let bad_scale = LoadOptions::default().with_scale(-1.0);
    assert!(matches!(
        load_mesh_with(&off, &bad_scale),
        Err(MeshError::BadScale { .. })
    ));
}

fn stl_ascii(mesh: &Mesh) -> String {
    let mut s = String::from("solid test\n");
    for t in &mesh.triangles {
        s.push_str("facet normal 0 0 0\nouter loop\n");
        for &i in t {
            let p = mesh.positions[i as usize];
            s.push_str(&format!("vertex {} {} {}\n", p[0], p[1], p[2]));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s + "endsolid test\n"
}

fn stl_binary(mesh: &Mesh, header_text: &[u8]) -> Vec<u8> {
    let triangles: Vec<stl_io::Triangle> = mesh
        .triangles
        .iter()
        .map(|t| stl_io::Triangle {
            normal: stl_io::Normal::new([0.0; 3]),
            vertices: t.map(|i| stl_io::Vertex::new(mesh.positions[i as usize])),
        })
        .collect();
    let mut out = Vec::new();
    stl_io::write_stl(&mut out, triangles.iter()).unwrap();
    out[..header_text.len()].copy_from_slice(header_text);
    out
}

#[test]
fn stl_ascii_and_binary_load_shared_vertices_and_outward_normals() {
    let dir = tempfile::tempdir().unwrap();
    let tet = tetrahedron();
    let files = [
        write(dir.path(), "a.stl", stl_ascii(&tet)),
        write(dir.path(), "b.stl", stl_binary(&tet, b"binary")),
        // Binary whose free-text header starts like an ASCII file.
        write(dir.path(), "c.stl", stl_binary(&tet, b"solid but binary")),
    ];
    for path in &files {
        let mesh = load_mesh(path).unwrap_or_else(|e| panic!("{e}")).mesh;
        assert_eq!(mesh.positions.len(), 4, "{}", path.display());
        assert_eq!(mesh.triangles.len(), 4);
        // Normals point away from the centroid: the file's winding is kept.
        let c = [0.025f32; 3];
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            let d: f32 = (0..3).map(|k| (p[k] - c[k]) * n[k]).sum();
            assert!(d > 0.0);
        }
    }
    let mut absurd = stl_binary(&tet, b"binary");
    absurd[80..84].copy_from_slice(&60_000_000u32.to_le_bytes());
    let err = load_mesh(write(dir.path(), "absurd.stl", &absurd))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("triangle count in the header is 60000000"),
        "{err}"
    );
    absurd[80..84].copy_from_slice(&5u32.to_le_bytes());
    let err = load_mesh(write(dir.path(), "short.stl", &absurd))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("declares 5 triangles (334 bytes) but the file has only 284"),
        "{err}"
    );
    let err = load_mesh(write(dir.path(), "tiny.stl", b"x"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("too short for a binary STL header"), "{err}");
}

#[test]
fn obj_materials_textures_and_vertex_colours() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let tex = |c: [u8; 3]| Texture {
        width: 2,
        height: 2,
        rgb: [c, c, c, c].concat(),
    };
    std::fs::write(d.join("red.png"), encode_png(&tex([200, 0, 0])).unwrap()).unwrap();
    std::fs::write(d.join("blue.png"), encode_png(&tex([0, 0, 200])).unwrap()).unwrap();
    let quad = |o: usize| {
        format!(
            "f {}/{}/1 {}/{}/1 {}/{}/1\n",
            o + 1,
            o + 1,
            o + 2,
            o + 2,
            o + 3,
            o + 3
        )
    };
    let geometry = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\nv 0 0 2\nv 1 0 2\nv 0 1 2\n\
vt 0 0\nvt 1 0\nvt 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 3\n";
    write(
        d,
        "m.mtl",
        "newmtl r\nKd 1 0 0\nmap_Kd red.png\nnewmtl b\nKd 0 0 1\nmap_Kd blue.png\n\
newmtl gone\nKd 0 1 0\nmap_Kd -s 1 1 1 gone.png\nnewmtl plain\nKd 0.5 0.5 0.5\n",
    );

    // Two textures and a flat part: packed into one atlas; colours survive.
    let obj = write(
        d,
        "three.obj",
        format!(
            "mtllib m.mtl\n{geometry}usemtl r\n{}usemtl b\n{}usemtl gone\n{}",
            quad(0),
            quad(3),
            quad(6)
        ),
    );
    let loaded = load_mesh(&obj).unwrap();
    assert_eq!(loaded.warnings.len(), 1, "{:?}", loaded.warnings);
    assert!(loaded.warnings[0].contains("gone.png not found; using flat colour (0,255,0) from Kd"));
    let mesh = &loaded.mesh;
    let atlas = mesh.texture.as_ref().unwrap();
    assert_eq!((atlas.width, atlas.height), (2 + 4 + 2 + 4 + 4 + 4, 4 + 4));
    assert_eq!(mesh.base_color, [255, 0, 0]);
    let colours: Vec<[u8; 3]> = (0..9).map(|i| mesh.vertex_color(i).unwrap()).collect();
    assert_eq!(
        colours,
        [[200, 0, 0]; 3]
            .into_iter()
            .chain([[0, 0, 200]; 3])
            .chain([[0, 255, 0]; 3])
            .collect::<Vec<_>>()
    );
    // File normals (0 0 3) are normalised.
    assert!(mesh.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));

    // One texture: used directly.
    let obj = write(
        d,
        "one.obj",
        format!("mtllib m.mtl\n{geometry}usemtl b\n{}", quad(0)),
    );
    let mesh = load_mesh(&obj).unwrap().mesh;
    assert_eq!(mesh.texture.as_ref().unwrap(), &tex([0, 0, 200]));
    assert_eq!(
        sample_texture(
            mesh.texture.as_ref().unwrap(),
            mesh.uvs.as_ref().unwrap()[0].map(f64::from)
        ),
        [0, 0, 200]
    );

    // Flat materials only: one colour is the base colour, several become vertex colours.
    let obj = write(
        d,
        "flat.obj",
        format!("mtllib m.mtl\n{geometry}usemtl plain\n{}", quad(0)),
    );
    let mesh = load_mesh(&obj).unwrap().mesh;
    assert_eq!(
        (
            mesh.base_color,
            mesh.colors.is_none(),
            mesh.texture.is_none()
        ),
        ([128, 128, 128], true, true)
    );

    // No material: the file's vertex colours; a missing library is a warning.
    let obj = write(
        d,
        "vc.obj",
        "mtllib absent.mtl\nv 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nf 1 2 3\n",
    );
    let loaded = load_mesh(&obj).unwrap();
    assert_eq!(
        loaded.mesh.colors.as_ref().unwrap(),
        &vec![[255, 0, 0], [0, 255, 0], [0, 0, 255]]
    );
    assert!(
        loaded
            .warnings
            .iter()
            .any(|w| w.contains("absent.mtl: not found")),
        "{:?}",
        loaded.warnings
    );
    assert_eq!(loaded.mesh.normals, vec![[0.0, 0.0, 1.0]; 3], "computed");

    // MTL colour statements with fewer than three numbers (tobj 4.0.5 panics on them): one
    // number is grey by the MTL specification; none is dropped with a warning.
    write(
        d,
        "short.mtl",
        "newmtl one\nKd 0.5\nnewmtl none\nKd\nKs 1 1\n",
    );
    let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let mesh = load_mesh(write(
        d,
        "grey.obj",
        format!("mtllib short.mtl\nusemtl one\n{tri}"),
    ))
    .unwrap()
    .mesh;
    assert_eq!(mesh.base_color, [128, 128, 128]);
    let loaded = load_mesh(write(
        d,
        "none.obj",
        format!("mtllib short.mtl\nusemtl none\n{tri}"),
    ))
    .unwrap();
    assert_eq!(loaded.mesh.base_color, DEFAULT_GREY);
    assert!(
        loaded
            .warnings
            .iter()
            .any(|w| w.contains("line 4: Kd with 0 numbers")),
        "{:?}",
        loaded.warnings
    );
    assert!(
        loaded
            .warnings
            .iter()
            .any(|w| w.contains("line 5: Ks with 2 numbers")),
        "{:?}",
        loaded.warnings
    );

    // Errors.
    let err = load_mesh(write(d, "oob.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\n"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("OBJ parse error: face vertex index out of bounds"),
        "{err}"
    );
    let err = load_mesh(write(
        d,
        "inf.obj",
        "v 0 0 0\nv 1 0 inf\nv 0 1 0\nf 1 2 3\n",
    ))
    .unwrap_err()
    .to_string();
    assert!(err.contains("vertex 1 has a non-finite position"), "{err}");
    let err = load_mesh(write(d, "bad.obj", "v 0 0 zero\n"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("position parse error"), "{err}");
}

/// A COLLADA document around `geometries` and `scene` (the visual scene's nodes; no
/// `<scene>` element when empty), with `unit` metres per file unit.
fn collada(unit: &str, geometries: &str, scene: &str) -> String {
    let scene = if scene.is_empty() {
        String::new()
    } else {
        format!(
            "<library_visual_scenes><visual_scene id=\"s\">{scene}</visual_scene>\
             </library_visual_scenes><scene><instance_visual_scene url=\"#s\"/></scene>"
        )
    };
    format!(
        "<?xml version=\"1.0\"?><COLLADA xmlns=\"http://www.collada.org/2005/11/COLLADASchema\" \
         version=\"1.4.1\"><asset><unit meter=\"{unit}\"/><up_axis>Z_UP</up_axis></asset>\
         <library_geometries>{geometries}</library_geometries>{scene}</COLLADA>"
    )
}

/// A geometry `id` of the unit square's four corners (z = 0) and `primitive` over them.
fn square_geometry(id: &str, primitive: &str) -> String {
    format!(
        "<geometry id=\"{id}\"><mesh><source id=\"{id}-p\"><float_array id=\"{id}-a\" count=\"12\">\
         0 0 0 1 0 0 1 1 0 0 1 0</float_array><technique_common><accessor source=\"#{id}-a\" \
         count=\"4\" stride=\"3\"/></technique_common></source><vertices id=\"{id}-v\"><input \
         semantic=\"POSITION\" source=\"#{id}-p\"/></vertices>{primitive}</mesh></geometry>"
    )
}

const VERTEX: &str = "<input semantic=\"VERTEX\" source=\"#g-v\" offset=\"0\"/>";

#[test]
fn collada_polygons_become_outward_triangles_placed_by_their_nodes_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The square as a quad (polylist), as a polygon, as a fan and as a strip: two triangles
    // each, all facing +z.
    let primitives = [
        format!("<polylist count=\"1\">{VERTEX}<vcount>4</vcount><p>0 1 2 3</p></polylist>"),
        format!("<polygons count=\"1\">{VERTEX}<p>0 1 2 3</p></polygons>"),
        format!("<trifans count=\"1\">{VERTEX}<p>0 1 2 3</p></trifans>"),
        format!("<tristrips count=\"1\">{VERTEX}<p>0 1 3 2</p></tristrips>"),
    ];
    for (k, primitive) in primitives.iter().enumerate() {
        let text = collada("1", &square_geometry("g", primitive), "");
        let mesh = load_mesh(write(d, &format!("p{k}.dae"), text))
            .unwrap()
            .mesh;
        assert_eq!(mesh.triangles.len(), 2, "{primitive}");
        for n in &mesh.normals {
            assert!((n[2] - 1.0).abs() < 1e-6, "{primitive}: normal {n:?}");
        }
    }

    // Millimetres, a node moved by 10 mm and turned a quarter about z, holding a mirrored
    // child node (scale -1 in x) that instances a library node: the mirror keeps the
    // triangles outward, and the positions come out in metres.
    let triangles = format!("<triangles count=\"2\">{VERTEX}<p>0 1 2 0 2 3</p></triangles>");
    let text = collada("0.001", &square_geometry("g", &triangles), "")
        .replace(
            "</library_geometries>",
            "</library_geometries><library_nodes><node id=\"lib\">\
             <instance_geometry url=\"#g\"/></node></library_nodes>",
        )
        .replace(
            "</COLLADA>",
            "<library_visual_scenes><visual_scene id=\"s\"><node><translate>10 0 0</translate>\
             <rotate>0 0 1 90</rotate><node><scale>-1 1 1</scale><instance_node url=\"#lib\"/>\
             </node></node></visual_scene></library_visual_scenes><scene>\
             <instance_visual_scene url=\"#s\"/></scene></COLLADA>",
        );
    let mesh = load_mesh(write(d, "placed.dae", text)).unwrap().mesh;
    // (x, y) → mirrored (-x, y) → turned (-y, -x) → moved (+10 mm in x), in metres.
    let want: Vec<[f32; 3]> = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
        .iter()
        .map(|[x, y]| [0.001 * (10.0 - y), -0.001 * x, 0.0])
        .collect();
    assert_close(&mesh.positions, &want, 1e-9);
    for n in &mesh.normals {
        assert!((n[2] - 1.0).abs() < 1e-6, "mirrored: normal {n:?}");
    }

    // Two instances of one geometry: both placed.
    let scene = "<node><instance_geometry url=\"#g\"/></node>\
                 <node><translate>0 0 5</translate><instance_geometry url=\"#g\"/></node>";
    let mesh = load_mesh(write(
        d,
        "twice.dae",
        collada("1", &square_geometry("g", &triangles), scene),
    ))
    .unwrap()
    .mesh;
    assert_eq!((mesh.positions.len(), mesh.triangles.len()), (8, 4));
    assert_eq!(mesh.positions[4], [0.0, 0.0, 5.0]);
}

#[test]
fn malformed_collada_is_an_error_naming_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let triangles = |p: &str| format!("<triangles count=\"1\">{VERTEX}<p>{p}</p></triangles>");
    let good = collada("1", &square_geometry("g", &triangles("0 1 2")), "");
    let cases = [
        (
            good.replace("<COLLADA", "<COLLADX")
                .replace("</COLLADA>", "</COLLADX>"),
            "not <COLLADA>",
        ),
        (good[..good.len() / 2].to_owned(), "COLLADA parse error"),
        (
            collada("1", &square_geometry("g", &triangles("0 1 9")), ""),
            "uses vertex 9",
        ),
        (
            collada("1", &square_geometry("g", &triangles("0 1 x")), ""),
            "\"x\" is not an index",
        ),
        (
            good.replace("#g-v", "#nowhere"),
            "\"#nowhere\" names no element",
        ),
        (
            good.replace("meter=\"1\"", "meter=\"-1\""),
            "must be a finite number > 0",
        ),
        (
            collada(
                "1",
                &square_geometry("g", &triangles("0 1 2")),
                "<node id=\"n\"><lookat>0 0 1 0 0 0 0 1 0</lookat></node>",
            ),
            "<lookat>: this transform is not supported",
        ),
        (
            collada(
                "1",
                &square_geometry("g", &triangles("0 1 2")),
                "<node id=\"n\"><instance_node url=\"#n\"/></node>",
            ),
            "nest deeper than",
        ),
    ];
    for (k, (text, message)) in cases.iter().enumerate() {
        let path = write(d, &format!("bad{k}.dae"), text);
        let err = load_mesh(&path).unwrap_err().to_string();
        assert!(err.contains(message), "{message}: {err}");
        assert!(err.contains(&format!("bad{k}.dae")), "{err}");
    }
    let line = load_mesh(write(d, "line.dae", good.replace("#g-v", "#nowhere")))
        .unwrap_err()
        .to_string();
    assert!(line.contains("line 1: <input>"), "{line}");
}
