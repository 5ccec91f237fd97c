//! Which ONNX engine runs the models, chosen once per process.
//!
//! `ort` is built with `alternative-backend`: it drives whatever `OrtApi` it is handed. We
//! hand it either ONNX Runtime's own, from a `libonnxruntime.so` loaded at run time (the
//! fast one: the PyPI `onnxruntime` wheel ships a usable library), or `ort-tract`'s, a pure
//! Rust implementation of the same API, so that every model also runs where no library is
//! installed. Nothing is linked at build time, so plain `cargo` works on a fresh machine.
//!
//! Selection, in order:
//! 1. [`prefer`] or `PHYSCELL_ONNX_BACKEND=tract` / `=onnxruntime` forces one (an `onnxruntime` that
//!    cannot be loaded is then an error, not a silent fallback);
//! 2. otherwise ONNX Runtime when a usable library is found: a path named by `PHYSCELL_ORT_LIB`
//!    or `ORT_DYLIB_PATH` (which must load: a wrong path fails loudly), else the first of
//!    [`library_candidates`] that loads and serves the API `ort` needs — one too old is skipped
//!    with a warning naming its version;
//! 3. otherwise tract.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;

/// The variables that name the ONNX Runtime library to use, physcell's first.
pub const LIBRARY_VARIABLES: [&str; 2] = ["PHYSCELL_ORT_LIB", "ORT_DYLIB_PATH"];

/// The library's file name; versioned ones (`libonnxruntime.so.1.31.1`, as the PyPI wheel
/// ships it) are found too.
const LIBRARY_NAME: &str = "libonnxruntime.so";

/// The environment variable that forces a backend.
pub const BACKEND_VARIABLE: &str = "PHYSCELL_ONNX_BACKEND";

/// The engine behind `ort`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BackendKind {
    /// ONNX Runtime, loaded from this library.
    OnnxRuntime(PathBuf),
    /// tract, compiled in.
    Tract,
}

impl BackendKind {
    /// `onnxruntime` or `tract`, as reports name it.
    pub fn name(&self) -> &'static str {
        match self {
            Self::OnnxRuntime(_) => "onnxruntime",
            Self::Tract => "tract",
        }
    }
}

/// Why no backend could be set up.
#[derive(Debug, Clone, thiserror::Error)]
pub enum BackendError {
    /// `PHYSCELL_ONNX_BACKEND` holds something else.
    #[error("{BACKEND_VARIABLE}={0:?}: expected onnxruntime or tract")]
    UnknownBackend(String),
    /// The library could not be loaded or is not ONNX Runtime.
    #[error("ONNX Runtime at {path}: {message}")]
    Library {
        /// The library.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// ONNX Runtime was asked for and no usable library was found.
    #[error(
        "{BACKEND_VARIABLE}=onnxruntime, but no usable library was found (looked in {looked}): set \
         PHYSCELL_ORT_LIB to a libonnxruntime.so ≥ 1.{api}",
        looked = .0.join(", "),
        api = ort::sys::ORT_API_VERSION
    )]
    NotFound(Vec<String>),
    /// `ort` refused to build its environment.
    #[error("ONNX environment: {0}")]
    Environment(String),
}

/// The process's backend and its `ort` environment.
pub struct Backend {
    /// Which engine.
    pub kind: BackendKind,
    /// The one `ort` environment of the process.
    pub environment: Environment,
}

static BACKEND: OnceLock<Result<Backend, BackendError>> = OnceLock::new();
static PREFERENCE: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// Asks for `onnxruntime` or `tract` in place of `PHYSCELL_ONNX_BACKEND`, for a program (or
/// test) that knows which it wants. Takes effect only before the first [`backend`] call;
/// returns whether the backend in use (or to be set up) is the one asked for.
pub fn prefer(name: &str) -> bool {
    *PREFERENCE.lock().expect("not poisoned") = Some(name.to_owned());
    match BACKEND.get() {
        Some(Ok(b)) => b.kind.name() == name,
        Some(Err(_)) => false,
        None => true,
    }
}

/// The process's backend, set up on first use (and logged); the same one afterwards.
///
/// # Errors
/// See [`BackendError`]; a failed set-up is reported again on every call.
pub fn backend() -> Result<&'static Backend, BackendError> {
    BACKEND
        .get_or_init(|| {
            let (kind, api) = choose()?;
            // Only here is the API set, once, under the OnceLock.
            let _ = ort::set_api(api);
            let environment = ort::init()
                .with_name("physcell")
                .build()
                .map_err(|e| BackendError::Environment(e.to_string()))?;
            match &kind {
                BackendKind::OnnxRuntime(path) => {
                    tracing::info!("ONNX backend: onnxruntime ({})", path.display())
                }
                BackendKind::Tract => tracing::info!("ONNX backend: tract (pure Rust)"),
            }
            Ok(Backend { kind, environment })
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// The engine, and its API as loaded (a library is loaded once, when it is chosen).
fn choose() -> Result<(BackendKind, ort::sys::OrtApi), BackendError> {
    let preferred = PREFERENCE.lock().expect("not poisoned").clone();
    let forced = preferred.or_else(|| {
        std::env::var(BACKEND_VARIABLE)
            .ok()
            .filter(|v| !v.is_empty())
    });
    let onnxruntime = |(path, api)| (BackendKind::OnnxRuntime(path), api);
    let tract = || (BackendKind::Tract, ort_tract::api());
    match forced.as_deref() {
        Some("tract") => Ok(tract()),
        Some("onnxruntime") => find_library()?.map(onnxruntime).ok_or_else(|| {
            let looked = library_candidates()
                .into_iter()
                .map(|p| p.display().to_string());
            let named = LIBRARY_VARIABLES.map(|v| format!("${v}"));
            BackendError::NotFound(named.into_iter().chain(looked).collect())
        }),
        Some(other) => Err(BackendError::UnknownBackend(other.to_owned())),
        None => Ok(find_library()?.map_or_else(tract, onnxruntime)),
    }
}

/// The library named by [`LIBRARY_VARIABLES`] (it must load), otherwise the first of
/// [`library_candidates`] that loads and serves `ort`'s API, with that API; `None` when none
/// does.
fn find_library() -> Result<Option<(PathBuf, ort::sys::OrtApi)>, BackendError> {
    if let Some(path) = LIBRARY_VARIABLES
        .iter()
        .find_map(|v| std::env::var_os(v).filter(|p| !p.is_empty()))
    {
        let path = PathBuf::from(path);
        let api = load_onnxruntime(&path)?;
        return Ok(Some((path, api)));
    }
    for path in library_candidates() {
        match load_onnxruntime(&path) {
            Ok(api) => return Ok(Some((path, api))),
            Err(e) => tracing::warn!("skipping {e}"),
        }
    }
    // Last, the system loader's own search (its cache, `/etc/ld.so.conf.d`): a bare name.
    let bare = PathBuf::from(LIBRARY_NAME);
    Ok(load_onnxruntime(&bare).ok().map(|api| (bare, api)))
}

/// Where ONNX Runtime is looked for when no variable names it, in order:
/// `$XDG_DATA_HOME/physcell/onnxruntime` (`~/.local/share` without it; where `.ci/run` and the
/// README put the PyPI wheel's library), the directories of `LD_LIBRARY_PATH`,
/// `/usr/local/lib`, Debian's multiarch directory (`/usr/lib/x86_64-linux-gnu`), `/usr/lib`.
/// In each, `libonnxruntime.so` first, then versioned names newest first. Only files that
/// exist are listed.
pub fn library_candidates() -> Vec<PathBuf> {
    let data_home = std::env::var_os("XDG_DATA_HOME")
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".local/share")));
    let mut dirs: Vec<PathBuf> = data_home
        .map(|d| d.join("physcell/onnxruntime"))
        .into_iter()
        .collect();
    if let Some(paths) = std::env::var_os("LD_LIBRARY_PATH") {
        dirs.extend(std::env::split_paths(&paths).filter(|p| !p.as_os_str().is_empty()));
    }
    dirs.extend(
        [
            "/usr/local/lib".to_owned(),
            format!("/usr/lib/{}-linux-gnu", std::env::consts::ARCH),
            "/usr/lib".to_owned(),
        ]
        .map(PathBuf::from),
    );
    let mut found: Vec<PathBuf> = Vec::new();
    for path in dirs.iter().flat_map(|d| libraries_in(d)) {
        if !found.contains(&path) {
            found.push(path);
        }
    }
    found
}

/// `libonnxruntime.so` in `dir`, then `libonnxruntime.so.X.Y.Z` newest first.
fn libraries_in(dir: &Path) -> Vec<PathBuf> {
    let plain = dir.join(LIBRARY_NAME);
    let mut versioned: Vec<(Vec<u32>, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| {
            let name = entry.file_name().into_string().ok()?;
            let version = name.strip_prefix(LIBRARY_NAME)?.strip_prefix('.')?;
            let numbers = version
                .split('.')
                .map(str::parse)
                .collect::<Result<Vec<u32>, _>>()
                .ok()?;
            Some((numbers, entry.path()))
        })
        .collect();
    versioned.sort_by(|a, b| b.0.cmp(&a.0));
    plain
        .is_file()
        .then_some(plain)
        .into_iter()
        .chain(
            versioned
                .into_iter()
                .map(|(_, p)| p)
                .filter(|p| p.is_file()),
        )
        .collect()
}

/// Loads the library (kept loaded for the life of the process) and asks it for the API
/// version `ort` was built against; ONNX Runtime serves every version up to its own.
fn load_onnxruntime(path: &Path) -> Result<ort::sys::OrtApi, BackendError> {
    let fail = |message: String| BackendError::Library {
        path: path.to_owned(),
        message,
    };
    // SAFETY: loading runs the library's initialisers; ONNX Runtime's are benign.
    let library = unsafe { libloading::Library::new(path) }.map_err(|e| fail(e.to_string()))?;
    let library: &'static libloading::Library = Box::leak(Box::new(library));
    // SAFETY: the symbol has this C signature in every ONNX Runtime release.
    let get_base: libloading::Symbol<unsafe extern "C" fn() -> *const ort::sys::OrtApiBase> =
        unsafe { library.get(b"OrtGetApiBase") }
            .map_err(|_| fail("does not export OrtGetApiBase: not ONNX Runtime".into()))?;
    // SAFETY: OrtGetApiBase returns a pointer to a static struct of function pointers.
    let base = unsafe { get_base() };
    if base.is_null() {
        return Err(fail("OrtGetApiBase returned null".into()));
    }
    // SAFETY: `base` is valid (above); GetApi returns null for versions it does not serve.
    let api = unsafe { ((*base).GetApi)(ort::sys::ORT_API_VERSION) };
    if api.is_null() {
        // SAFETY: GetVersionString returns a static NUL-terminated string.
        let version = unsafe { std::ffi::CStr::from_ptr(((*base).GetVersionString)()) };
        return Err(fail(format!(
            "version {} does not serve ONNX API {} (needs ONNX Runtime ≥ 1.{})",
            version.to_string_lossy(),
            ort::sys::ORT_API_VERSION,
            ort::sys::ORT_API_VERSION
        )));
    }
    // SAFETY: a non-null API pointer points to a static OrtApi of this version.
    Ok(unsafe { std::ptr::read(api) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// In a folder, the plain name first, then versioned libraries newest first (by number,
    /// not by spelling); other files are not candidates.
    #[test]
    fn a_folders_libraries_are_listed_plain_then_newest_first() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "libonnxruntime.so.1.9.0",
            "libonnxruntime.so.1.31.1",
            "libonnxruntime.so",
            "libonnxruntime.so.1.20.0",
            "libonnxruntime.so.bak",
            "libonnxruntime_providers_shared.so",
        ] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        let names: Vec<String> = libraries_in(dir.path())
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "libonnxruntime.so",
                "libonnxruntime.so.1.31.1",
                "libonnxruntime.so.1.20.0",
                "libonnxruntime.so.1.9.0"
            ]
        );
        assert!(libraries_in(&dir.path().join("missing")).is_empty());
    }

    /// A file that is not a shared library is refused with its path, not loaded.
    #[test]
    fn a_file_that_is_not_onnx_runtime_is_refused_by_path() {
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("libonnxruntime.so");
        std::fs::write(&fake, b"not an ELF file").unwrap();
        let err = load_onnxruntime(&fake).unwrap_err();
        assert!(
            matches!(&err, BackendError::Library { path, .. } if *path == fake),
            "{err}"
        );
    }
}
