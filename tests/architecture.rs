//! The layout's rules, read from the sources so that they stay true: which top-level module
//! may not import which (the issue "A hardware seam, and a layout…"; README, "Architecture"),
//! no import circles between top-level modules, and none between the files of one folder.
//!
//! The checker is tested on sources made up here too, so that a rule that stopped being
//! checked would fail.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// `(module, modules it must not import)`.
const FORBIDDEN: &[(&str, &[&str])] = &[
    ("perception", &["daemon", "ipc", "record", "robot", "sim"]),
    ("search", &["daemon", "ipc", "record", "robot", "sim"]),
    ("pose", &["daemon", "ipc", "record", "robot", "sim"]),
    ("detect", &["pose", "search", "dataset", "eval", "sim"]),
    ("onnx", &["detect"]),
    ("camera", &["sim", "render"]),
    ("robot", &["sim", "physics", "perception"]),
    ("cell", &["sim", "physics"]),
    ("daemon", &["sim"]),
    ("selflearn", &["sim"]),
    ("pick", &["sim", "daemon", "selflearn"]),
    ("ipc", &["perception", "search"]),
    ("record", &["perception", "search"]),
    ("train", &["daemon", "sim"]),
    ("physics", &["sim"]),
    ("objects", &["physics", "sim", "render"]),
    ("render", &["sim"]),
    ("calib", &["sim", "daemon", "perception"]),
];

/// The foundations and the only modules each may import.
const FOUNDATIONS: &[(&str, &[&str])] = &[("geometry", &[]), ("config", &["geometry"])];

/// One source file: its path under `src/` and its text.
struct Source {
    path: PathBuf,
    text: String,
}

impl Source {
    /// The top-level module the file belongs to (`daemon` for `daemon/jobs.rs`, `cell` for
    /// `cell.rs`).
    fn top(&self) -> String {
        let first = self.path.components().next().expect("a path under src/");
        first
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string()
    }

    /// The file's module inside its folder (`jobs` for `daemon/jobs.rs`, `super4pcs` for
    /// `pose/super4pcs/bases.rs`); `None` for a top-level file or a folder's `mod.rs`.
    fn sibling(&self) -> Option<String> {
        let parts: Vec<String> = self
            .path
            .components()
            .map(|c| {
                c.as_os_str()
                    .to_string_lossy()
                    .trim_end_matches(".rs")
                    .to_string()
            })
            .collect();
        match parts.as_slice() {
            [_, name] if name != "mod" => Some(name.clone()),
            [_, name, ..] if parts.len() > 2 => Some(name.clone()),
            _ => None,
        }
    }
}

/// The text without comments (doc links name modules without importing them) and without
/// string literals.
fn code_of(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let mut in_string = false;
        let mut prev = ' ';
        let mut kept = String::new();
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            if !in_string && c == '/' && chars.get(i + 1) == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\\' && prev != '\'' {
                in_string = !in_string;
            } else if !in_string {
                kept.push(c);
            }
            prev = c;
            i += 1;
        }
        out.push_str(&kept);
        out.push('\n');
    }
    out
}

/// The first path segment after each occurrence of `prefix` (`crate::`, `super::`),
/// expanding one level of braces: `crate::{a::x, b}` names `a` and `b`.
fn names_after(code: &str, prefix: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    for (at, _) in code.match_indices(prefix) {
        let before = code[..at].chars().last();
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        let rest = &code[at + prefix.len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let (mut depth, mut start) = (0usize, true);
            for (i, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => start = true,
                    c if start && (c.is_alphanumeric() || c == '_') => {
                        names.insert(ident(&group[i..]));
                        start = false;
                    }
                    c if !c.is_whitespace() => start = false,
                    _ => {}
                }
            }
        } else {
            let name = ident(rest);
            if !name.is_empty() {
                names.insert(name);
            }
        }
    }
    names
}

/// Every rule broken by `sources`, as readable lines.
fn violations(sources: &[Source]) -> Vec<String> {
    let mut found = Vec::new();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut folders: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for source in sources {
        let top = source.top();
        let code = code_of(&source.text);
        let imports: BTreeSet<String> = names_after(&code, "crate::")
            .into_iter()
            .filter(|m| *m != top && m != "self" && m != "super")
            .collect();
        for m in &imports {
            let forbidden = FORBIDDEN
                .iter()
                .any(|(from, to)| *from == top && to.contains(&m.as_str()));
            let beyond_foundation = FOUNDATIONS
                .iter()
                .any(|(from, allowed)| *from == top && !allowed.contains(&m.as_str()));
            if forbidden || beyond_foundation {
                found.push(format!("{}: {top} imports {m}", source.path.display()));
            }
        }
        graph.entry(top.clone()).or_default().extend(imports);
        if let Some(me) = source.sibling() {
            let mut siblings = names_after(&code, "super::");
            siblings.extend(names_after(&code, &format!("crate::{top}::")));
            siblings.remove(&me);
            folders
                .entry(top.clone())
                .or_default()
                .entry(me)
                .or_default()
                .extend(siblings);
        }
    }
    for cycle in cycles(&graph) {
        found.push(format!(
            "import circle between top-level modules: {cycle:?}"
        ));
    }
    for (folder, files) in &folders {
        let known: BTreeSet<&String> = files.keys().collect();
        let graph: BTreeMap<String, BTreeSet<String>> = files
            .iter()
            .map(|(f, to)| {
                let to = to.iter().filter(|t| known.contains(t)).cloned().collect();
                (f.clone(), to)
            })
            .collect();
        for cycle in cycles(&graph) {
            found.push(format!("import circle in {folder}/: {cycle:?}"));
        }
    }
    found
}

/// The strongly connected components of `graph` with more than one node (Tarjan).
fn cycles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct Walk<'g> {
        graph: &'g BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'g str, usize>,
        low: BTreeMap<&'g str, usize>,
        stack: Vec<&'g str>,
        found: Vec<Vec<String>>,
    }
    impl<'g> Walk<'g> {
        fn visit(&mut self, v: &'g str) {
            let i = self.index.len();
            self.index.insert(v, i);
            self.low.insert(v, i);
            self.stack.push(v);
            for w in self.graph.get(v).into_iter().flatten() {
                let w = w.as_str();
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let lw = self.low[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if self.stack.contains(&w) {
                    let iw = self.index[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
            if self.low[v] == self.index[v] {
                let mut component = Vec::new();
                while let Some(w) = self.stack.pop() {
                    component.push(w.to_string());
                    if w == v {
                        break;
                    }
                }
                if component.len() > 1 {
                    component.sort();
                    self.found.push(component);
                }
            }
        }
    }
    let mut walk = Walk {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        found: Vec::new(),
    };
    for v in graph.keys() {
        if !walk.index.contains_key(v.as_str()) {
            walk.visit(v);
        }
    }
    walk.found
}

/// Every `.rs` file of the library under `src/` (not the binaries and their command line).
fn library_sources() -> Vec<Source> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut sources = Vec::new();
    let mut folders = vec![root.clone()];
    while let Some(dir) = folders.pop() {
        for entry in std::fs::read_dir(&dir).expect("src/ is readable") {
            let path = entry.expect("a directory entry").path();
            let rel = path.strip_prefix(&root).expect("under src/").to_path_buf();
            if rel.starts_with("bin") || rel.starts_with("cli") {
                continue;
            }
            if path.is_dir() {
                folders.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") && rel != Path::new("lib.rs") {
                let text = std::fs::read_to_string(&path).expect("a readable source");
                sources.push(Source { path: rel, text });
            }
        }
    }
    sources.sort_by(|a, b| a.path.cmp(&b.path));
    sources
}

fn source(path: &str, text: &str) -> Source {
    Source {
        path: PathBuf::from(path),
        text: text.to_owned(),
    }
}

#[test]
fn the_library_keeps_its_layout_rules() {
    let sources = library_sources();
    assert!(sources.len() > 100, "read {} files", sources.len());
    let found = violations(&sources);
    assert!(
        found.is_empty(),
        "layout rules broken:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_checker_finds_forbidden_imports_and_circles() {
    let broken = [
        source("detect/oracle.rs", "use crate::pose::segment::Detection;"),
        source(
            "daemon/mod.rs",
            "use crate::{backend::Backend, sim::backend::SimBackend};",
        ),
        source(
            "geometry/mesh.rs",
            "fn f() { crate::render::Renderer::new(); }",
        ),
        source("daemon/jobs.rs", "use super::{selflearning, status};"),
        source(
            "daemon/selflearning.rs",
            "use super::jobs::start_recording;",
        ),
        source("camera/frame.rs", "use crate::sim::SimCamera;"),
        source("sim/camera.rs", "use crate::camera::frame::RgbdFrame;"),
    ];
    let found = violations(&broken);
    for expected in [
        "detect/oracle.rs: detect imports pose",
        "daemon/mod.rs: daemon imports sim",
        "geometry/mesh.rs: geometry imports render",
        "import circle in daemon/: [\"jobs\", \"selflearning\"]",
        "camera/frame.rs: camera imports sim",
        "import circle between top-level modules: [\"camera\", \"sim\"]",
    ] {
        assert!(
            found.iter().any(|f| f == expected),
            "{expected:?} not found in {found:#?}"
        );
    }
    // Doc links and strings name modules without importing them.
    let fine = [
        source(
            "detect/mod.rs",
            "/// See [`crate::pose::segment`].\nfn f() {}",
        ),
        source("daemon/status.rs", "const S: &str = \"crate::sim::x\";"),
        source("config/cell.rs", "use crate::geometry::Support;"),
    ];
    assert_eq!(violations(&fine), Vec::<String>::new());
}
