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
//! 2. otherwise ONNX Runtime when a library is found: `ORT_DYLIB_PATH`, then
//!    [`DEFAULT_LIBRARY_LOCATIONS`] (`~` is `$HOME`);
//! 3. otherwise tract.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;

/// Where ONNX Runtime is looked for when `ORT_DYLIB_PATH` is not set.
pub const DEFAULT_LIBRARY_LOCATIONS: [&str; 3] = [
    "~/.local/share/physcell/onnxruntime/libonnxruntime.so",
    "/usr/local/lib/libonnxruntime.so",
    "/usr/lib/libonnxruntime.so",
];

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
    /// ONNX Runtime was asked for and none was found.
    #[error(
        "{BACKEND_VARIABLE}=onnxruntime, but no library was found: set ORT_DYLIB_PATH or install \
         libonnxruntime.so at one of {DEFAULT_LIBRARY_LOCATIONS:?}"
    )]
    NotFound,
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
            let kind = choose()?;
            install(&kind)?;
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

fn choose() -> Result<BackendKind, BackendError> {
    let preferred = PREFERENCE.lock().expect("not poisoned").clone();
    let forced = preferred.or_else(|| {
        std::env::var(BACKEND_VARIABLE)
            .ok()
            .filter(|v| !v.is_empty())
    });
    let found = find_library();
    match forced.as_deref() {
        Some("tract") => Ok(BackendKind::Tract),
        Some("onnxruntime") => found
            .map(BackendKind::OnnxRuntime)
            .ok_or(BackendError::NotFound),
        Some(other) => Err(BackendError::UnknownBackend(other.to_owned())),
        None => Ok(found.map_or(BackendKind::Tract, BackendKind::OnnxRuntime)),
    }
}

/// `ORT_DYLIB_PATH` when set (whether or not it exists: a wrong path should fail loudly),
/// otherwise the first default location that exists.
fn find_library() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(path));
    }
    DEFAULT_LIBRARY_LOCATIONS
        .iter()
        .map(|p| expand_home(p))
        .find(|p| p.is_file())
}

fn expand_home(path: &str) -> PathBuf {
    match (path.strip_prefix("~/"), std::env::var_os("HOME")) {
        (Some(rest), Some(home)) => Path::new(&home).join(rest),
        _ => PathBuf::from(path),
    }
}

fn install(kind: &BackendKind) -> Result<(), BackendError> {
    let api = match kind {
        BackendKind::Tract => ort_tract::api(),
        BackendKind::OnnxRuntime(path) => load_onnxruntime(path)?,
    };
    // Only this function sets the API, once, under the OnceLock above.
    let _ = ort::set_api(api);
    Ok(())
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
