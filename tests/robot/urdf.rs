//! URDF loading: the real corpus loads (with warnings for meshes it cannot use), malformed
//! descriptions are errors naming the element, and no mutation of a real file panics.

use std::path::Path;

use crate::common::*;
use physcell::robot::{CollisionModel, IkSolver, RobotModel, parse_urdf};
use proptest::prelude::*;

#[test]
fn corpus_loads_with_mesh_warnings_and_working_kinematics() {
    for path in urdf_corpus() {
        let (urdf, model) = load(&path);
        assert!(model.dof() >= 6, "{}: {} dof", path.display(), model.dof());
        assert!(
            urdf.warnings
                .iter()
                .any(|w| w.message.contains("package://") || w.message.contains("not found")),
            "{}: meshes are absent, expected warnings, got {:?}",
            path.display(),
            urdf.warnings
        );
        let q = model.neutral_configuration();
        let tip = model.default_tip();
        let pose = model.link_pose(&q, tip);
        assert!(pose.translation.vector.iter().all(|v| v.is_finite()));
        assert!(
            pose.translation.vector.norm() > 0.1,
            "{}: tip {:?} at {:?}",
            path.display(),
            model.link_name(tip),
            pose.translation
        );
    }
}

#[test]
fn default_tips_are_the_arm_ends() {
    let expect = [
        ("ur5e.urdf", "flange"),
        ("motoman_sia20d.urdf", "tool0"),
        ("kuka_iiwa14.urdf", "tool0"),
        ("pybullet_panda.urdf", "panda_link7"),
        ("pybullet_kuka_iiwa.urdf", "lbr_iiwa_link_7"),
        ("pybullet_xarm6.urdf", "link6"),
    ];
    for (file, tip) in expect {
        let (_, model) = load(&vendored().join("urdf").join(file));
        assert_eq!(model.link_name(model.default_tip()), tip, "{file}");
    }
}

#[test]
fn our_ur5e_has_arm_gripper_and_camera() {
    let (urdf, model) = load(&ur5e_path());
    assert!(urdf.warnings.is_empty(), "{:?}", urdf.warnings);
    assert_eq!(
        model.dof(),
        7,
        "six arm joints and one finger joint (the other finger mimics it)"
    );
    for link in [
        "flange",
        "tcp",
        "camera_link",
        "camera_optical_frame",
        "left_finger",
        "right_finger",
    ] {
        assert!(model.link_id(link).is_some(), "missing {link}");
    }
    let collision = CollisionModel::new(&model, &urdf, vec![]);
    assert!(collision.shapes().len() >= 11);
}

fn err(text: &str) -> String {
    parse_urdf(text, Path::new("test.urdf"))
        .map(|_| ())
        .unwrap_err()
        .to_string()
}

const TWO_LINKS: &str = r#"<robot name="r"><link name="a"/><link name="b"/>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#;

#[test]
fn malformed_descriptions_name_the_element() {
    assert!(parse_urdf(TWO_LINKS, Path::new("t.urdf")).is_ok());
    let cases = [
        (
            TWO_LINKS.replace("<parent link=\"a\"/>", "<parent link=\"nope\"/>"),
            "test.urdf: joint \"j\": parent link \"nope\" does not exist",
        ),
        (
            TWO_LINKS.replace("xyz=\"0 0 1\" rpy", "xyz=\"0 nan 1\" rpy"),
            "test.urdf: joint \"j\": origin xyz [0.0, NaN, 1.0] is not finite",
        ),
        (
            TWO_LINKS.replace("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>"),
            "test.urdf: joint \"j\": axis is zero",
        ),
        (
            TWO_LINKS.replace("lower=\"-1\" upper=\"1\"", "lower=\"1\" upper=\"-1\""),
            "test.urdf: joint \"j\": limit lower 1 > upper -1",
        ),
        (
            TWO_LINKS.replace("<link name=\"b\"/>", "<link name=\"b\"/><link name=\"c\"/>"),
            "test.urdf: robot: has 2 root links (a, c); a URDF must be one tree",
        ),
        (
            TWO_LINKS.replace("<link name=\"b\"/>", "<link name=\"a\"/>"),
            "test.urdf: link \"a\": is defined twice",
        ),
        (
            TWO_LINKS.replace("type=\"revolute\"", "type=\"floating\""),
            "test.urdf: joint \"j\": joint type Floating is not supported (use revolute, continuous, prismatic or fixed)",
        ),
        (
            TWO_LINKS.replace("</joint>", "<mimic joint=\"ghost\"/></joint>"),
            "test.urdf: joint \"j\": mimics joint \"ghost\", which does not exist",
        ),
    ];
    for (text, message) in cases {
        assert_eq!(err(&text), message);
    }
    let cycle = r#"<robot name="r"><link name="a"/><link name="b"/>
      <joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
      <joint name="j2" type="fixed"><parent link="b"/><child link="a"/></joint></robot>"#;
    assert!(err(cycle).contains("no root link"), "{}", err(cycle));
    let truncated = &TWO_LINKS[..TWO_LINKS.len() / 2];
    assert!(
        err(truncated).starts_with("test.urdf: not a valid URDF:"),
        "{}",
        err(truncated)
    );
}

#[test]
fn missing_file_is_named() {
    let e = physcell::robot::load_urdf(Path::new("/nonexistent/robot.urdf"))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent/robot.urdf: cannot read"), "{e}");
}

/// Applies one mutation to a file's text.
fn mutate(text: &str, kind: u8, at: f64, len: usize, garbage: &str) -> String {
    let mut bytes = text.as_bytes().to_vec();
    let i = ((bytes.len() as f64) * at) as usize % bytes.len().max(1);
    match kind % 5 {
        0 => bytes.truncate(i),
        1 => {
            let end = (i + len).min(bytes.len());
            bytes.drain(i..end);
        }
        2 => {
            // Replace the number (or word) at `i` with garbage.
            let is_tok = |b: u8| b.is_ascii_alphanumeric() || b == b'.' || b == b'-';
            let (mut s, mut e) = (i, i);
            while s > 0 && is_tok(bytes[s - 1]) {
                s -= 1;
            }
            while e < bytes.len() && is_tok(bytes[e]) {
                e += 1;
            }
            bytes.splice(s..e, garbage.bytes());
        }
        3 => {
            let end = (i + len).min(bytes.len());
            let chunk = bytes[i..end].to_vec();
            bytes.splice(i..i, chunk);
        }
        _ => bytes.insert(i, garbage.bytes().next().unwrap_or(b'<')),
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

proptest! {
    #![proptest_config(crate::common::seeded(256))]
    #[test]
    fn mutated_urdfs_never_panic(
        file in 0usize..7,
        kind in any::<u8>(),
        at in 0.0f64..1.0,
        len in 1usize..400,
        garbage in prop::sample::select(vec!["nan", "inf", "-1e309", "", "abc", "1 2", "0", "<", "\"", "1e-320", "-0"]),
    ) {
        let mut files = urdf_corpus();
        files.push(ur5e_path());
        let text = std::fs::read_to_string(&files[file]).unwrap();
        let mutated = mutate(&text, kind, at, len, garbage);
        // Either a clean error or a robot that is fully usable.
        if let Ok(urdf) = parse_urdf(&mutated, &files[file]) {
            let model = RobotModel::from_urdf(&urdf);
            let q = model.neutral_configuration();
            let _ = model.link_poses(&q);
            let _ = CollisionModel::new(&model, &urdf, vec![]);
            let ik = IkSolver::new(&model, model.default_tip());
            let target = model.link_pose(&q, model.default_tip());
            let _ = ik.solve(&model, &target, &q, &physcell::robot::IkOptions::default().with_restarts(1), |_| true);
        }
    }
}
