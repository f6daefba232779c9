//! The one way terramem writes a file: atomically. The bytes go to a uniquely named
//! temporary file beside the target (`tempfile`), are synced, and the file is renamed over the
//! target, then the folder is synced. A reader sees the old file or the new one, never half of
//! one; two writers never share a temporary file; and a write that fails or is dropped
//! unfinished removes its temporary file and leaves the target as it was.

use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use tempfile::NamedTempFile;

/// A file being written; it appears at its path only on [`AtomicFile::commit`].
#[derive(Debug)]
pub struct AtomicFile {
    file: BufWriter<NamedTempFile>,
    path: PathBuf,
}

/// The folder a file or folder goes into (`.` for a bare name).
pub fn folder_of(path: &Path) -> &Path {
    path.parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// A `tempfile` builder whose files and folders get the permissions `File::create` and
/// `create_dir` give (0o666 and 0o777 less the umask), not tempfile's private 0o600 / 0o700:
/// what terramem writes is for the robot's other users and tools to read.
pub fn temp_builder(prefix: &str, folder: bool) -> tempfile::Builder<'_, 'static> {
    let mut b = tempfile::Builder::new();
    b.prefix(prefix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = if folder { 0o777 } else { 0o666 };
        b.permissions(std::fs::Permissions::from_mode(mode));
    }
    #[cfg(not(unix))]
    let _ = folder;
    b
}

impl AtomicFile {
    /// Starts writing `path`: a temporary `.NAME.XXXXXX` in the same folder.
    pub fn create(path: &Path) -> io::Result<Self> {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let prefix = format!(".{name}.");
        let tmp = temp_builder(&prefix, false)
            .suffix(".tmp")
            .tempfile_in(folder_of(path))?;
        Ok(Self {
            file: BufWriter::with_capacity(1 << 20, tmp),
            path: path.to_path_buf(),
        })
    }

    /// The path the file will have.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes, syncs and moves the file into place; returns its path.
    pub fn commit(self) -> io::Result<PathBuf> {
        let tmp = self.file.into_inner().map_err(|e| e.into_error())?;
        tmp.as_file().sync_all()?;
        tmp.persist(&self.path).map_err(|e| e.error)?;
        #[cfg(unix)]
        if let Ok(d) = std::fs::File::open(folder_of(&self.path)) {
            // the rename itself is durable once the folder is synced
            let _ = d.sync_all();
        }
        Ok(self.path)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.file.seek(pos)
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, &mut |f| f.write_all(bytes))
}

/// Writes `path` atomically with what `fill` writes: for files too large to hold in memory
/// twice. When `fill` fails, `path` is left as it was.
pub fn write_with(
    path: &Path,
    fill: &mut dyn FnMut(&mut AtomicFile) -> io::Result<()>,
) -> io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    fill(&mut f)?;
    f.commit().map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::{write, write_with, AtomicFile};
    use std::io::Write;

    fn names(dir: &std::path::Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn many_threads_leave_one_whole_file_and_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.json");
        std::thread::scope(|s| {
            for t in 0..8u8 {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..20 {
                        write(path, &vec![t; 4096]).unwrap();
                    }
                });
            }
        });
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 4096);
        assert!(bytes.iter().all(|&b| b == bytes[0]), "a mix of two writes");
        assert_eq!(names(dir.path()), ["f.json"], "temp files left behind");
    }

    #[test]
    fn a_failed_or_dropped_write_leaves_the_old_file_and_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bank.json");
        write(&path, b"old").unwrap();
        let failed = write_with(&path, &mut |f| {
            f.write_all(b"half of the new")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(failed.is_err());
        let mut dropped = AtomicFile::create(&path).unwrap();
        dropped.write_all(b"never committed").unwrap();
        drop(dropped);
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(names(dir.path()), ["bank.json"]);
        // readable by others, as File::create makes files (umask 022 here)
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            let umask_allows_others = mode & 0o004 != 0 || {
                let probe = dir.path().join("probe");
                std::fs::File::create(&probe).unwrap();
                std::fs::metadata(&probe).unwrap().permissions().mode() & 0o004 == 0
            };
            assert!(umask_allows_others, "mode {mode:o}");
        }
        // a folder that does not exist is an error, not a panic
        assert!(write(&dir.path().join("no/such/folder/f"), b"x").is_err());
    }
}
