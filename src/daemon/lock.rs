//! One daemon per cell: an advisory `flock` on a file named after the cell. The kernel drops
//! the lock when the process dies, however it dies, so a daemon killed with SIGKILL never
//! blocks the next one.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use super::DaemonError;

/// Held while the daemon runs.
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
    path: PathBuf,
}

/// The lock file of `cell`: in `$XDG_RUNTIME_DIR` when set, else the temporary folder.
pub fn lock_path(cell: &str) -> PathBuf {
    let dir = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .filter(|d| d.is_dir())
        .unwrap_or_else(std::env::temp_dir);
    dir.join(format!("physcell-{cell}.lock"))
}

impl InstanceLock {
    /// Takes the lock of `cell`, writing this process' id into the file.
    ///
    /// # Errors
    /// [`DaemonError::AlreadyRunning`] naming the holder's pid; I/O errors on the file.
    pub fn acquire(cell: &str) -> Result<Self, DaemonError> {
        let path = lock_path(cell);
        let io = |source| DaemonError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock on a descriptor this function owns.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            return Err(DaemonError::AlreadyRunning {
                cell: cell.to_string(),
                pid: holder.trim().to_string(),
                lock: path,
            });
        }
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        Ok(InstanceLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
