//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use physcell::robot::{RobotModel, ValidatedUrdf, load_urdf};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `tests/data`: the part of the corpus the repository carries (every URDF, LINEMOD's
/// `obj_01`, two APC objects; see its SOURCES.md).
pub fn vendored() -> PathBuf {
    repo().join("tests/data")
}

/// `../shared/data`, the whole corpus of real robots and meshes from other projects, when it
/// is beside the repository. Without it a test that needs it prints one line and skips (the
/// caller returns on `None`); with `PHYSCELL_REQUIRE_CORPUS` set (as `.ci/run` does) a missing
/// corpus fails the test instead.
pub fn full_corpus(what: &str) -> Option<PathBuf> {
    let dir = repo().join("../shared/data");
    if dir.is_dir() {
        return Some(dir);
    }
    assert!(
        std::env::var_os("PHYSCELL_REQUIRE_CORPUS").is_none(),
        "PHYSCELL_REQUIRE_CORPUS is set but {} is missing",
        dir.display()
    );
    // Straight to the process's stderr, not through `eprintln!`: the test harness captures
    // that for passing tests, and the skip must show in a plain `cargo test`.
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "skipping {what}: it needs the full test corpus at {} (all APC 2016 and LINEMOD models; \
         see tests/data/SOURCES.md for where they come from)",
        dir.display()
    );
    None
}

/// The six real URDFs of the test corpus.
pub fn urdf_corpus() -> Vec<PathBuf> {
    [
        "ur5e.urdf",
        "motoman_sia20d.urdf",
        "kuka_iiwa14.urdf",
        "pybullet_panda.urdf",
        "pybullet_kuka_iiwa.urdf",
        "pybullet_xarm6.urdf",
    ]
    .iter()
    .map(|f| vendored().join("urdf").join(f))
    .collect()
}

/// `mesh`'s triangles as STL facets (normals left zero: readers recompute them).
pub fn stl_triangles(mesh: &physcell::geometry::Mesh) -> Vec<stl_io::Triangle> {
    mesh.triangles
        .iter()
        .map(|t| stl_io::Triangle {
            normal: stl_io::Normal::new([0.0; 3]),
            vertices: t.map(|i| stl_io::Vertex::new(mesh.positions[i as usize])),
        })
        .collect()
}

/// A COLLADA document of `positions` and `triangles` (metres) as an exporter in other units
/// and frames writes one: the coordinates in the file are `placement⁻¹ · p / unit`, inside a
/// node placed by `placement` (a `<translate>`, in the file's units, and a `<rotate>`) under `<unit meter=unit>`, so
/// that a reader applying the unit and the node's transforms gets `positions` back. The
/// triangles carry a (zero) NORMAL input at offset 1, as exporters write them.
pub fn collada(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    unit: f64,
    placement: &nalgebra::Isometry3<f64>,
) -> String {
    let inverse = placement.inverse();
    let coordinates: Vec<String> = positions
        .iter()
        .map(|p| {
            let q = inverse * nalgebra::Point3::from(p.map(f64::from)) / unit;
            format!("{:.9} {:.9} {:.9}", q.x, q.y, q.z)
        })
        .collect();
    let corners: Vec<String> = triangles
        .iter()
        .flat_map(|t| t.iter().map(|i| format!("{i} 0")))
        .collect();
    let t = placement.translation.vector;
    let (axis, angle) = placement
        .rotation
        .axis_angle()
        .map_or((nalgebra::Vector3::z(), 0.0), |(a, angle)| {
            (a.into_inner(), angle)
        });
    format!(
        r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="unit" meter="{unit}"/><up_axis>Y_UP</up_axis></asset>
  <library_geometries>
    <geometry id="shape" name="shape"><mesh>
      <source id="shape-positions">
        <float_array id="shape-positions-array" count="{n3}">{coordinates}</float_array>
        <technique_common><accessor source="#shape-positions-array" count="{n}" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
        </accessor></technique_common>
      </source>
      <source id="shape-normals">
        <float_array id="shape-normals-array" count="3">0 0 0</float_array>
        <technique_common><accessor source="#shape-normals-array" count="1" stride="3"/></technique_common>
      </source>
      <vertices id="shape-vertices"><input semantic="POSITION" source="#shape-positions"/></vertices>
      <triangles count="{triangle_count}">
        <input semantic="VERTEX" source="#shape-vertices" offset="0"/>
        <input semantic="NORMAL" source="#shape-normals" offset="1"/>
        <p>{corners}</p>
      </triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="scene">
      <node id="placed">
        <translate>{tx} {ty} {tz}</translate>
        <rotate>{ax} {ay} {az} {degrees}</rotate>
        <instance_geometry url="#shape"/>
      </node>
    </visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>
"##,
        n = positions.len(),
        n3 = positions.len() * 3,
        coordinates = coordinates.join(" "),
        triangle_count = triangles.len(),
        corners = corners.join(" "),
        // Node transforms are in the file's units too.
        tx = t.x / unit,
        ty = t.y / unit,
        tz = t.z / unit,
        ax = axis.x,
        ay = axis.y,
        az = axis.z,
        degrees = angle.to_degrees(),
    )
}

/// Our UR5e.
pub fn ur5e_path() -> PathBuf {
    repo().join("robots/ur5e/ur5e.urdf")
}

pub fn load(path: &std::path::Path) -> (ValidatedUrdf, RobotModel) {
    let urdf = load_urdf(path).unwrap_or_else(|e| panic!("{e}"));
    let model = RobotModel::from_urdf(&urdf);
    (urdf, model)
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A random configuration inside the limits.
pub fn random_configuration(model: &RobotModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
    model
        .variables
        .iter()
        .map(|v| {
            let (lo, hi) = v.sampling_range();
            rng.random_range(lo..=hi)
        })
        .collect()
}
/// The 16 APC 2016 object folders of the full corpus, sorted.
pub fn apc_objects(corpus: &Path) -> Vec<PathBuf> {
    sorted_dirs(&corpus.join("apc2016/obj_models"))
}

/// The OBJ file of an APC object folder.
pub fn apc_obj(dir: &Path) -> PathBuf {
    let name = dir.file_name().unwrap().to_string_lossy().to_string();
    dir.join(format!("{name}.obj"))
}

/// The 15 LINEMOD PLY files of the full corpus, sorted.
pub fn linemod_models(corpus: &Path) -> Vec<PathBuf> {
    sorted_dirs(&corpus.join("linemod/obj_models"))
        .into_iter()
        .map(|d| {
            let name = d.file_name().unwrap().to_string_lossy().to_string();
            d.join(format!("{name}.ply"))
        })
        .collect()
}

fn sorted_dirs(dir: &Path) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs
}

/// The closest point to `p` on triangle `abc`, as barycentric coordinates (Ericson, Real-Time
/// Collision Detection, 5.1.5).
pub fn closest_barycentric(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let sub = |x: [f64; 3], y: [f64; 3]| [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [1.0 - v - w, v, w]
}

/// The triangle of `mesh` nearest to `p` and the barycentric coordinates of the nearest point
/// on it (brute force: test meshes are small).
pub fn locate(mesh: &physcell::geometry::mesh::Mesh, p: [f64; 3]) -> (usize, [f64; 3]) {
    let corner = |i: u32| mesh.positions[i as usize].map(|v| v as f64);
    let mut best = (0, [1.0, 0.0, 0.0], f64::INFINITY);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = tri.map(corner);
        let w = closest_barycentric(p, a, b, c);
        let q: Vec<f64> = (0..3)
            .map(|k| w[0] * a[k] + w[1] * b[k] + w[2] * c[k])
            .collect();
        let d = (0..3).map(|k| (q[k] - p[k]).powi(2)).sum::<f64>();
        if d < best.2 {
            best = (t, w, d);
        }
    }
    (best.0, best.1)
}

/// The built-in cell and its object library, ready to drop and render.
pub struct BuiltinWorld {
    pub cell: physcell::cell::Cell,
    pub library: physcell::objects::ObjectLibrary,
    pub set: physcell::physics::ObjectSet,
}

/// Loaded once per test binary: decomposing the objects is the slow part (cached on disk in
/// `target/test-hull-cache` across runs).
pub fn builtin_world() -> &'static BuiltinWorld {
    static WORLD: std::sync::OnceLock<BuiltinWorld> = std::sync::OnceLock::new();
    WORLD.get_or_init(|| {
        let cell = physcell::cell::Cell::load(&repo().join("sim/cell.toml")).unwrap();
        let library = physcell::objects::ObjectLibrary::load(&cell.config.objects_dir).unwrap();
        let cache = physcell::physics::ConvexCache::on_disk(repo().join("target/test-hull-cache"));
        let set = physcell::physics::ObjectSet::new(&library, &cache).unwrap();
        BuiltinWorld { cell, library, set }
    })
}

/// Runs the `physcell` binary with `args` from the repository root: (exit code, stdout,
/// stderr).
pub fn physcell(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_physcell"))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A copy of the built-in cell under a name of its own (so that tests running at once do
/// not share a daemon lock or services), recording into its own folder.
pub struct TestCell {
    _dir: tempfile::TempDir,
    /// The cell file.
    pub path: PathBuf,
    /// Its recordings folder.
    pub recordings: PathBuf,
    /// Its name.
    pub name: String,
}

/// A daemon keeps its lock file when it stops (unlinking a lock file another process may
/// be opening would let two daemons run); a test's cell name is used once, so its lock file
/// goes with the cell.
impl Drop for TestCell {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(physcell::daemon::lock::lock_path(&self.name));
    }
}

/// The built-in cell named `test-TAG-PID`, its camera at `frame_rate_hz` when given. Tests
/// that run a daemon give one well under the built-in 30 Hz: the simulated camera renders at
/// real-time priority, and at the test build's opt-level a 30 Hz camera takes a whole core, so
/// two daemons at once starve every other test on 2 cores (measured: bench daemon, bench record
/// and the demo timed out side by side).
pub fn test_cell(tag: &str, frame_rate_hz: Option<f64>) -> TestCell {
    let dir = tempfile::tempdir().unwrap();
    let sim = repo().join("sim");
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(sim.join("cell.toml")).unwrap()).unwrap();
    let name = format!("test-{tag}-{}", std::process::id());
    table.insert("name".into(), name.clone().into());
    let beside = |p: &str| sim.join(p).display().to_string();
    for key in ["calibration", "objects"] {
        let v = table[key].as_str().unwrap().to_string();
        table.insert(key.into(), beside(&v).into());
    }
    let robot = table["robot"].as_table_mut().unwrap();
    let urdf = robot["urdf"].as_str().unwrap().to_string();
    robot.insert("urdf".into(), beside(&urdf).into());
    let s = table["sim"].as_table_mut().unwrap();
    for key in ["camera_domain", "training_domain"] {
        let v = s[key].as_str().unwrap().to_string();
        s.insert(key.into(), beside(&v).into());
    }
    let recordings = dir.path().join("recordings");
    let d = table["daemon"].as_table_mut().unwrap();
    d.insert(
        "detector".into(),
        format!("onnx:{}", beside("detector/segmenter.onnx")).into(),
    );
    d.insert("recordings".into(), recordings.display().to_string().into());
    // A free port each: tests run daemons side by side.
    d.insert("live_view".into(), "127.0.0.1:0".into());
    if let Some(rate) = frame_rate_hz {
        d.insert("frame_rate_hz".into(), rate.into());
    }
    let path = dir.path().join("cell.toml");
    std::fs::write(&path, toml::to_string(&table).unwrap()).unwrap();
    TestCell {
        _dir: dir,
        path,
        recordings,
        name,
    }
}

/// `world` rendered from each of `cell`'s views in the cell's camera domain under `lighting`
/// (sensor noise seeded by the view's index), with its labels.
pub fn render_views(
    cell: &physcell::cell::Cell,
    world: &physcell::sim::scene::SimScene,
    lighting: &physcell::sim::scene::WorldLighting,
) -> Vec<physcell::dataset::render_scene::LabeledImage> {
    use physcell::dataset::labels::Listed;
    use physcell::dataset::render_scene::{ImageRenderer, ImageSpec};
    let mut renderer = ImageRenderer::new();
    cell.views
        .iter()
        .enumerate()
        .map(|(i, view)| {
            renderer
                .render(
                    world,
                    &view.camera_pose,
                    &ImageSpec {
                        camera: &cell.config.camera,
                        domain: &cell.camera_domain,
                        lighting,
                        albedo_gains: &[],
                        sensor_seed: i as u64,
                        listed: Listed::Seen,
                    },
                )
                .unwrap()
        })
        .collect()
}

/// The main job's check on an estimate's objects (the daemon's JSON, with the simulator's
/// `sim_truth_error`): every confident estimate of an object that is in the world is within
/// 5° / 10 mm of it, and at least `found` objects are estimated so. Returns how many were.
/// A confident object that is not in the world (`sim_truth_error` null) is the detector's
/// precision, counted elsewhere.
pub fn confident_estimates_near_truth(objects: &[serde_json::Value], found: usize) -> usize {
    let confident_and_real: Vec<&serde_json::Value> = objects
        .iter()
        .filter(|o| o["confident"].as_bool().unwrap())
        .filter(|o| !o["sim_truth_error"].is_null())
        .collect();
    for o in &confident_and_real {
        let error = &o["sim_truth_error"];
        assert!(
            error["rotation_deg"].as_f64().is_some_and(|d| d < 5.0),
            "{o}"
        );
        assert!(
            error["translation_mm"].as_f64().is_some_and(|d| d < 10.0),
            "{o}"
        );
    }
    assert!(
        confident_and_real.len() >= found,
        "{} objects found confidently, fewer than {found}: {objects:?}",
        confident_and_real.len()
    );
    confident_and_real.len()
}

/// A proptest configuration with a fixed seed and no regression files: the same cases every
/// run, nothing written to the tree.
pub fn seeded(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6d65_7368),
        ..proptest::test_runner::Config::default()
    }
}

/// `scenes generate --per-category 1 --categories independent --seed 2` (one scene, five
/// views), generated once per test process under Cargo's test scratch folder: the tests that
/// only read such a set share this one rather than each generating its own.
pub fn independent_scenes() -> &'static str {
    static SET: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    SET.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("independent-scenes-seed-2");
        let _ = std::fs::remove_dir_all(&dir);
        independent_scenes_in(&dir)
    })
}

/// The set of [`independent_scenes`] generated into `dir`, for a test that changes its copy.
pub fn independent_scenes_in(dir: &Path) -> String {
    let out = dir.to_str().unwrap().to_owned();
    let (code, _, err) = physcell(&[
        "scenes",
        "generate",
        "--per-category",
        "1",
        "--categories",
        "independent",
        "--seed",
        "2",
        "--out",
        &out,
    ]);
    assert_eq!(code, 0, "{err}");
    out
}

/// A daemon on `options`' cell with the sim backend, served on a thread of the test, and a
/// control client connected to it.
pub fn serve_daemon(
    options: &physcell::daemon::DaemonOptions,
) -> (
    physcell::daemon::BackgroundDaemon,
    physcell::ipc::services::ControlClient,
) {
    let daemon = physcell::daemon::Daemon::start(options, physcell::assembly::open_backend)
        .unwrap()
        .serve_in_background()
        .unwrap();
    let client = physcell::ipc::services::ControlClient::connect_within(
        &daemon.shared.names,
        std::time::Duration::from_secs(30),
    )
    .unwrap();
    (daemon, client)
}

/// The Python interpreter that can `import {modules}` (e.g. `"iceoryx2, mcap"`), if there is
/// one: `PHYSCELL_PYTHON`, else `python3`. `.ci/run` installs the packages and sets
/// `PHYSCELL_PYTHON`, and then they must be there; without it a test skips what needs them.
pub fn python_with(modules: &str) -> Option<String> {
    let python = std::env::var("PHYSCELL_PYTHON").ok();
    let candidate = python.clone().unwrap_or_else(|| "python3".into());
    let available = std::process::Command::new(&candidate)
        .args(["-c", &format!("import {modules}")])
        .status()
        .is_ok_and(|s| s.success());
    if available {
        return Some(candidate);
    }
    assert!(
        python.is_none(),
        "PHYSCELL_PYTHON={candidate} cannot import {modules}"
    );
    eprintln!("skipping what needs Python's {modules}: {candidate} lacks them");
    None
}
