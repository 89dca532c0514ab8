//! The one-coordinator-per-database rule: an exclusive advisory lock (`flock`) on a file beside
//! the database, held for the life of [`crate::run`]. Not a lock on the database itself: SQLite's
//! own locking lets two processes write in turn, which for two coordinators means each re-queues
//! the other's leases.
//!
//! The kernel releases the lock when the holder's file is closed or the process dies (even by
//! `kill -9`), so a crashed coordinator never blocks its restart. The file holds the holder's
//! process id, for the message a refused second coordinator prints.

use std::{
    fs::{File, OpenOptions},
    io::{Read, Seek, SeekFrom, Write},
    os::fd::AsRawFd,
    path::{Path, PathBuf},
};

use thiserror::Error;

/// Why the lock could not be taken.
#[derive(Debug, Error)]
pub enum LockError {
    #[error(
        "another evolve-server (pid {holder}) holds {path}: one coordinator per database; stop \
         it first"
    )]
    Held { path: String, holder: String },
    #[error("cannot lock {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// The held lock; dropping it (closing the file) releases it.
#[derive(Debug)]
pub struct DatabaseLock {
    _file: File,
}

/// The lock file of a database: its path with `.lock` appended (`evolve.db.lock`).
pub fn lock_path(db_path: &Path) -> PathBuf {
    let mut name = db_path.as_os_str().to_owned();
    name.push(".lock");
    PathBuf::from(name)
}

impl DatabaseLock {
    /// Takes the lock of `db_path` without waiting, and writes this process's id into it.
    pub fn acquire(db_path: &Path) -> Result<DatabaseLock, LockError> {
        let path = lock_path(db_path);
        let io = |source| LockError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock on a file descriptor this function owns; no memory is shared.
        let locked = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if locked != 0 {
            let error = std::io::Error::last_os_error();
            if error.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(io(error));
            }
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            return Err(LockError::Held {
                path: path.display().to_string(),
                holder: if holder.is_empty() {
                    "unknown".into()
                } else {
                    holder.into()
                },
            });
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(DatabaseLock { _file: file })
    }
}
