//! A robot brought as ROS describes it: our UR5e rewritten in ur_description's layout, every
//! collision shape a mesh named by `package://` — STL, and every other one COLLADA in
//! millimetres under a placed node, as exporters write it — the case where, before, every link
//! lost its collision geometry and plans went unchecked.

use std::path::{Path, PathBuf};

use crate::common::{physcell, test_cell};

/// The corners of a URDF primitive in its own frame: a box, or a cylinder along z as a
/// 48-sided prism (inscribed: the hull is at most 0.2 % of the radius inside the cylinder).
fn primitive_corners(geometry: &str) -> Vec<[f32; 3]> {
    let number = |key: &str| -> f32 {
        let start = geometry.find(&format!("{key}=\"")).unwrap() + key.len() + 2;
        let end = start + geometry[start..].find('"').unwrap();
        geometry[start..end]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    if geometry.contains("<box") {
        let start = geometry.find("size=\"").unwrap() + 6;
        let end = start + geometry[start..].find('"').unwrap();
        let s: Vec<f32> = geometry[start..end]
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        (0..8)
            .map(|c| {
                [0, 1, 2].map(|a| {
                    if c >> a & 1 == 1 {
                        s[a] / 2.0
                    } else {
                        -s[a] / 2.0
                    }
                })
            })
            .collect()
    } else {
        let (r, l) = (number("radius"), number("length"));
        (0..48)
            .flat_map(|i| {
                let a = i as f32 / 48.0 * std::f32::consts::TAU;
                [
                    [r * a.cos(), r * a.sin(), -l / 2.0],
                    [r * a.cos(), r * a.sin(), l / 2.0],
                ]
            })
            .collect()
    }
}

/// The convex hull is all the collision checker uses: a strip of triangles over the points
/// is a valid mesh for it.
fn strip(corners: &[[f32; 3]]) -> Vec<[u32; 3]> {
    (0..corners.len() as u32 - 2)
        .map(|i| [i, i + 1, i + 2])
        .collect()
}

/// Shape `n` as a mesh file: even ones STL, odd ones COLLADA in millimetres inside a node
/// turned and moved by a different amount each (the reader must undo both).
fn shape_file(n: usize, corners: &[[f32; 3]]) -> (String, Vec<u8>) {
    let triangles = strip(corners);
    if n % 2 == 1 {
        let placement = nalgebra::Isometry3::new(
            nalgebra::Vector3::new(0.01, -0.02, 0.03) * n as f64,
            nalgebra::Vector3::new(0.3, -0.5, 0.8) * n as f64 / 5.0,
        );
        let text = crate::common::collada(corners, &triangles, 0.001, &placement);
        return (format!("shape_{n}.dae"), text.into_bytes());
    }
    let facets: Vec<stl_io::Triangle> = triangles
        .iter()
        .map(|t| stl_io::Triangle {
            normal: stl_io::Normal::new([0.0; 3]),
            vertices: t.map(|i| stl_io::Vertex::new(corners[i as usize])),
        })
        .collect();
    let mut bytes = Vec::new();
    stl_io::write_stl(&mut bytes, facets.iter()).unwrap();
    (format!("shape_{n}.stl"), bytes)
}

/// A collision mesh's file name and the corners of the primitive it replaces.
type Shape = (String, Vec<[f32; 3]>);

/// `root/ur_description/urdf/ur5e.urdf` with each collision geometry a mesh file under
/// `ur_description/meshes/ur5e/collision/`; returns the URDF and each mesh's file name with the
/// primitive's corners.
fn ur_description(root: &Path) -> (PathBuf, Vec<Shape>) {
    let package = root.join("ur_description");
    let meshes = package.join("meshes/ur5e/collision");
    std::fs::create_dir_all(package.join("urdf")).unwrap();
    std::fs::create_dir_all(&meshes).unwrap();
    let ours = std::fs::read_to_string(crate::common::ur5e_path()).unwrap();
    let mut out = String::new();
    let mut rest = ours.as_str();
    let mut shapes = Vec::new();
    while let Some(start) = rest.find("<collision>") {
        let end = start + rest[start..].find("</collision>").unwrap();
        let block = &rest[start..end];
        let g0 = block.find("<geometry>").unwrap();
        let g1 = block.find("</geometry>").unwrap() + "</geometry>".len();
        let corners = primitive_corners(&block[g0..g1]);
        let (file, bytes) = shape_file(shapes.len(), &corners);
        std::fs::write(meshes.join(&file), bytes).unwrap();
        out.push_str(&rest[..start]);
        out.push_str(&block[..g0]);
        out.push_str(&format!(
            "<geometry><mesh filename=\"package://ur_description/meshes/ur5e/collision/{file}\"/></geometry>"
        ));
        out.push_str(&block[g1..]);
        rest = &rest[end..];
        shapes.push((file, corners));
    }
    out.push_str(rest);
    let urdf = package.join("urdf/ur5e.urdf");
    std::fs::write(&urdf, out).unwrap();
    (urdf, shapes)
}

/// The built-in cell on `urdf`.
fn cell_on(urdf: &Path, tag: &str) -> crate::common::TestCell {
    let cell = test_cell(tag, None);
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(&cell.path).unwrap()).unwrap();
    table["robot"]
        .as_table_mut()
        .unwrap()
        .insert("urdf".into(), urdf.display().to_string().into());
    std::fs::write(&cell.path, toml::to_string(&table).unwrap()).unwrap();
    cell
}

#[test]
fn a_ur_description_layout_keeps_every_collision_shape_and_plans_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let (urdf, shapes) = ur_description(dir.path());
    let meshes = shapes.len();
    assert_eq!(meshes, 11, "our UR5e has 11 collision shapes");

    // Every package:// collision mesh is found (in the folders above the URDF) and read, the
    // COLLADA ones in metres and in the link's frame.
    let loaded = physcell::robot::load_urdf(&urdf).unwrap();
    assert_eq!(
        loaded.collision_meshes.len(),
        meshes,
        "{:?}",
        loaded.warnings
    );
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    for (file, corners) in &shapes {
        let (_, mesh) = loaded
            .collision_meshes
            .iter()
            .find(|(name, _)| name.ends_with(file.as_str()))
            .unwrap();
        assert_eq!(mesh.points.len(), corners.len(), "{file}");
        for (got, want) in mesh.points.iter().zip(corners) {
            let off = (0..3).map(|a| (got[a] - want[a]).abs()).fold(0.0, f32::max);
            assert!(off < 1e-6, "{file}: {got:?} is not {want:?}");
        }
    }
    let (code, info, err) =
        physcell(&["robot", "info", "--urdf", urdf.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{err}");
    let collision = &serde_json::from_str::<serde_json::Value>(&info).unwrap()["collision"];
    assert_eq!(collision["used"], meshes, "{collision}");

    // The same motion into the resting area as with our primitive shapes is refused.
    let into_the_table = "3.14159,0.8,0,-1.5708,-1.5708,0";
    let cell = cell_on(&urdf, "urdfmesh");
    let plan = |cell: &Path| {
        physcell(&[
            "robot",
            "plan",
            "--cell",
            cell.to_str().unwrap(),
            "--to",
            into_the_table,
            "--json",
        ])
    };
    let (code, out, err) = plan(&cell.path);
    assert_eq!(code, 1, "{out}{err}");
    assert!(out.contains("collides with obstacle"), "{out}");
    let (code, primitives, _) = plan(&crate::common::repo().join("sim/cell.toml"));
    assert_eq!(code, 1);
    // "collision 1.110 s into the motion: link "right_finger" collides with obstacle …"
    let what = |out: &str| {
        let error = serde_json::from_str::<serde_json::Value>(out).unwrap()["error"]
            .as_str()
            .unwrap()
            .to_owned();
        error
            .split_once("motion: ")
            .map(|(_, w)| w.to_owned())
            .unwrap_or(error)
    };
    assert_eq!(
        what(&out),
        what(&primitives),
        "the mesh hulls stop the motion where the primitives do"
    );

    // Without its meshes the robot still loads (kinematics need none), says so per link, and
    // nothing stops the motion: what every real robot's plans were before.
    std::fs::remove_dir_all(dir.path().join("ur_description/meshes")).unwrap();
    let bare = physcell::robot::load_urdf(&urdf).unwrap();
    assert_eq!(bare.warnings.len(), meshes);
    let (_, info, _) = physcell(&["robot", "info", "--urdf", urdf.to_str().unwrap(), "--json"]);
    let collision = &serde_json::from_str::<serde_json::Value>(&info).unwrap()["collision"];
    assert_eq!(collision["used"], 0, "{collision}");
    assert!(
        bare.warnings[0].message.contains("not found"),
        "{}",
        bare.warnings[0]
    );
    let (code, out, err) = plan(&cell.path);
    assert_eq!(code, 0, "{out}{err}");
}

/// A xacro file is refused with the command that expands it.
#[test]
fn a_xacro_file_is_refused_with_how_to_expand_it() {
    let dir = tempfile::tempdir().unwrap();
    let xacro = r#"<robot name="ur" xmlns:xacro="http://www.ros.org/wiki/xacro">
        <xacro:property name="d1" value="0.1625"/><link name="base"/></robot>"#;
    for name in ["ur5e.urdf.xacro", "ur5e.urdf"] {
        let path = dir.path().join(name);
        std::fs::write(&path, xacro).unwrap();
        let err = physcell::robot::load_urdf(&path).unwrap_err().to_string();
        assert!(err.contains("xacro FILE > robot.urdf"), "{name}: {err}");
    }
    // An expanded file that keeps the namespace declaration is a URDF.
    let expanded = dir.path().join("expanded.urdf");
    std::fs::write(
        &expanded,
        r#"<robot name="ur" xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="base"/></robot>"#,
    )
    .unwrap();
    physcell::robot::load_urdf(&expanded).unwrap();
}
