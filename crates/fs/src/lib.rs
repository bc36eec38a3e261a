//! Atomic output files, the one implementation every Tarmac crate writes its outputs through.
//!
//! [`AtomicFile`] writes into a temporary sibling `.NAME.tmp.PID.N`, flushes it to disk and renames
//! it over the target on [`AtomicFile::commit`], so a crash, a full disk or an error never leaves a
//! torn file and never destroys the previous version. Around that core:
//!
//! - a **symlink** is followed, not replaced: the file written is the one it points to (the temporary
//!   file sits beside that one, so the rename stays within one file system);
//! - an existing **FIFO or character device** (`/dev/null`, `/dev/stdout`, a named pipe) is written
//!   through, as a shell redirection would, never replaced by a regular file; any other non-regular
//!   target (a directory, a socket, a block device) is refused;
//! - **stale temporaries** are removed: the first write into a directory in a process deletes the
//!   `.NAME.tmp.PID[.N]` files there whose process no longer runs (one killed by SIGKILL or SIGTERM
//!   half-way), so a crash leaves no litter for longer than the next run.
//!
//! Reading is bounded ([`read_limited`], [`read_text`]), and [`npy`] is the one reader of the
//! `.npy` container the BEV and the cost share.

pub mod npy;

use std::collections::HashSet;
use std::ffi::OsString;
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// How many symlinks [`AtomicFile::create`] follows before giving up (as Linux's `ELOOP` does).
const MAX_SYMLINK_HOPS: usize = 40;

/// An output file being written; it appears at its path only on [`AtomicFile::commit`].
///
/// Dropped without a commit, it removes its temporary file and leaves the target untouched.
pub struct AtomicFile {
    writer: BufWriter<File>,
    /// `Some((temporary, target))` for a rename on commit; `None` when writing through a FIFO or
    /// a device.
    rename: Option<(PathBuf, PathBuf)>,
}

impl AtomicFile {
    /// Starts writing `path`: follows symlinks, opens a FIFO or character device for writing
    /// through, refuses other non-regular files, and otherwise creates the temporary sibling
    /// (creating the parent directories if needed).
    pub fn create(path: &Path) -> io::Result<AtomicFile> {
        // `metadata` and `canonicalize` let the kernel follow the links, /proc's magic ones
        // (`/dev/stdout` → `/proc/self/fd/1` → a pipe) included.
        let target = match fs::metadata(path) {
            Ok(meta) if !meta.is_file() => {
                if is_write_through(&meta) {
                    let file = OpenOptions::new().write(true).open(path)?;
                    return Ok(AtomicFile {
                        writer: BufWriter::new(file),
                        rename: None,
                    });
                }
                return Err(io::Error::other(format!(
                    "{} exists and is not a regular file, a FIFO or a character device; refusing \
                     to replace it",
                    path.display()
                )));
            }
            Ok(_) => fs::canonicalize(path)?,
            // Nothing there yet, or a dangling symlink: the file appears where the links end.
            Err(e) if e.kind() == io::ErrorKind::NotFound => follow_symlinks(path)?,
            Err(e) => return Err(e),
        };
        let name = target
            .file_name()
            .ok_or_else(|| io::Error::other(format!("{}: not a file name", target.display())))?;
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        fs::create_dir_all(&dir)?;
        remove_stale_temporaries(&dir);
        let tmp = dir.join(temporary_name(name));
        let file = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        Ok(AtomicFile {
            writer: BufWriter::new(file),
            rename: Some((tmp, target)),
        })
    }

    /// Flushes everything to disk and moves the file into place.
    pub fn commit(mut self) -> io::Result<()> {
        self.writer.flush()?;
        let Some((tmp, target)) = self.rename.take() else {
            return Ok(());
        };
        let result = self
            .writer
            .get_ref()
            .sync_all()
            .and_then(|()| fs::rename(&tmp, &target));
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.writer.flush()
    }
}

impl Drop for AtomicFile {
    /// An uncommitted file leaves nothing behind.
    fn drop(&mut self) {
        if let Some((tmp, _)) = self.rename.take() {
            let _ = fs::remove_file(tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically (see [`AtomicFile`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes)?;
    file.commit()
}

/// The most bytes an input file of the project is read to (maps, routes, scenes, configs,
/// results): 1 GiB, some 300 times the largest bundled town. A path naming `/dev/zero` or a
/// runaway file is an error, not a read without end.
pub const MAX_INPUT_BYTES: u64 = 1 << 30;

/// Reads `path` whole, up to `limit` bytes: a file holding more is an error (of kind
/// [`io::ErrorKind::FileTooLarge`]) after reading `limit + 1` bytes, never an unbounded read.
pub fn read_limited(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    use std::io::Read;
    let file = File::open(path)?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(io::Error::new(
            io::ErrorKind::FileTooLarge,
            format!("larger than {limit} bytes, the most this input may hold"),
        ));
    }
    Ok(bytes)
}

/// [`read_limited`] to [`MAX_INPUT_BYTES`], as UTF-8 text (an error of kind
/// [`io::ErrorKind::InvalidData`] naming the first bad byte otherwise).
pub fn read_text(path: &Path) -> io::Result<String> {
    let bytes = read_limited(path, MAX_INPUT_BYTES)?;
    String::from_utf8(bytes).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// The path a chain of symlinks ends at (the path itself when it is no symlink or does not exist).
fn follow_symlinks(path: &Path) -> io::Result<PathBuf> {
    let mut current = path.to_path_buf();
    for _ in 0..MAX_SYMLINK_HOPS {
        match fs::symlink_metadata(&current) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = fs::read_link(&current)?;
                current = match current.parent() {
                    Some(dir) => dir.join(link),
                    None => link,
                };
            }
            _ => return Ok(current),
        }
    }
    Err(io::Error::other(format!(
        "{}: more than {MAX_SYMLINK_HOPS} levels of symlinks",
        path.display()
    )))
}

/// Whether an existing non-regular file is one to write through: a FIFO or a character device.
fn is_write_through(meta: &fs::Metadata) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        t.is_fifo() || t.is_char_device()
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        false
    }
}

/// `.NAME.tmp.PID.N`: unique within the process (N counts up), and naming the process so a later
/// run can tell a stale one from one being written right now.
fn temporary_name(name: &std::ffi::OsStr) -> OsString {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut tmp = OsString::from(".");
    tmp.push(name);
    tmp.push(format!(
        ".tmp.{}.{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    tmp
}

/// The process id in a temporary file's name, `.NAME.tmp.PID` or `.NAME.tmp.PID.N`; `None` for
/// any other name.
fn temporary_owner(file_name: &str) -> Option<u32> {
    let rest = file_name.strip_prefix('.')?;
    let (stem, tail) = rest.rsplit_once(".tmp.")?;
    if stem.is_empty() {
        return None;
    }
    let pid = match tail.split_once('.') {
        Some((pid, n)) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => pid,
        Some(_) => return None,
        None => tail,
    };
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Whether process `pid` still runs (or may: anything but a clear "no such process" counts).
fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return true;
        };
        // SAFETY: signal 0 only checks that the process exists and may be signalled.
        let rc = unsafe { libc::kill(pid, 0) };
        rc == 0 || io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// Removes, once per directory and process, the temporaries in `dir` left by processes that no
/// longer run. Best effort: an unreadable directory or a file that vanished is no error.
fn remove_stale_temporaries(dir: &Path) {
    static CLEANED: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);
    let key = fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    {
        let mut cleaned = CLEANED.lock().unwrap_or_else(|e| e.into_inner());
        if !cleaned.get_or_insert_with(HashSet::new).insert(key) {
            return;
        }
    }
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(temporary_owner) else {
            continue;
        };
        let regular = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
        if regular && pid != me && !process_alive(pid) {
            let _ = fs::remove_file(entry.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tarmac-fs-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp."))
            .collect()
    }

    #[test]
    fn replaces_a_regular_file_and_leaves_no_temporary() {
        let dir = scratch("regular");
        let path = dir.join("a.json");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"two");
        assert!(leftovers(&dir).is_empty());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_uncommitted_file_leaves_the_old_version() {
        let dir = scratch("drop");
        let path = dir.join("a.json");
        write_atomic(&path, b"old").unwrap();
        let mut f = AtomicFile::create(&path).unwrap();
        f.write_all(b"half").unwrap();
        drop(f);
        assert_eq!(fs::read(&path).unwrap(), b"old");
        assert!(leftovers(&dir).is_empty());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_is_followed_not_replaced() {
        let dir = scratch("link");
        let real = dir.join("real.png");
        fs::write(&real, b"old").unwrap();
        let link = dir.join("link.png");
        std::os::unix::fs::symlink("real.png", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(
            fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(fs::read(&real).unwrap(), b"new");
        // A dangling link is followed too: the file appears where it points.
        let dangling = dir.join("dangling.png");
        std::os::unix::fs::symlink("later.png", &dangling).unwrap();
        write_atomic(&dangling, b"x").unwrap();
        assert!(
            fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(fs::read(dir.join("later.png")).unwrap(), b"x");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn a_character_device_is_written_through_not_replaced() {
        // /dev/null takes the bytes and stays a device.
        write_atomic(Path::new("/dev/null"), b"anything").unwrap();
        use std::os::unix::fs::FileTypeExt;
        assert!(
            fs::metadata("/dev/null")
                .unwrap()
                .file_type()
                .is_char_device()
        );
        // /dev/full fails the write, as a redirection would, and stays a device.
        if Path::new("/dev/full").exists() {
            let err = write_atomic(Path::new("/dev/full"), b"anything").unwrap_err();
            assert_eq!(err.raw_os_error(), Some(libc::ENOSPC));
            assert!(
                fs::metadata("/dev/full")
                    .unwrap()
                    .file_type()
                    .is_char_device()
            );
        }
    }

    /// `-o /dev/stdout` with stdout a pipe: the link ends at `pipe:[N]`, no path at all; the
    /// kernel's own following finds the pipe.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_magic_proc_link_to_a_pipe_is_written_through() {
        use std::io::Read;
        use std::os::fd::FromRawFd;
        let mut fds = [0; 2];
        // SAFETY: `fds` has room for the two descriptors pipe(2) writes.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let path = PathBuf::from(format!("/proc/self/fd/{}", fds[1]));
        write_atomic(&path, b"through the pipe").unwrap();
        // SAFETY: both descriptors are ours and each is closed once, by its File.
        let (mut reader, writer) =
            unsafe { (File::from_raw_fd(fds[0]), File::from_raw_fd(fds[1])) };
        drop(writer);
        let mut got = Vec::new();
        reader.read_to_end(&mut got).unwrap();
        assert_eq!(got, b"through the pipe");
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_is_written_through_not_replaced() {
        use std::os::unix::fs::FileTypeExt;
        let dir = scratch("fifo");
        let fifo = dir.join("f.png");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path and mode.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || fs::read(fifo).unwrap())
        };
        write_atomic(&fifo, b"through").unwrap();
        assert_eq!(reader.join().unwrap(), b"through");
        assert!(fs::metadata(&fifo).unwrap().file_type().is_fifo());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_directory_is_refused() {
        let dir = scratch("dir");
        let sub = dir.join("out.png");
        fs::create_dir(&sub).unwrap();
        let err = write_atomic(&sub, b"x").unwrap_err();
        assert!(err.to_string().contains("not a regular file"), "{err}");
        assert!(sub.is_dir());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = scratch("stale");
        // A process id above Linux's maximum (2^22) never runs.
        let dead = ".world.safetensors.tmp.4194305";
        let dead_n = ".result.json.tmp.4194306.7";
        let alive = format!(".other.json.tmp.{}.0", std::process::id());
        let unrelated = ".notes.tmp.txt";
        for n in [dead, dead_n, alive.as_str(), unrelated] {
            fs::write(dir.join(n), b"x").unwrap();
        }
        write_atomic(&dir.join("world.safetensors"), b"weights").unwrap();
        let mut left = leftovers(&dir);
        left.sort();
        let mut kept = vec![alive.clone(), unrelated.to_string()];
        kept.sort();
        assert_eq!(left, kept);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn reads_stop_at_their_limit() {
        let err = read_limited(Path::new("/dev/zero"), 1000).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::FileTooLarge);
        assert!(err.to_string().contains("larger than 1000 bytes"), "{err}");
        let dir = scratch("limit");
        let p = dir.join("a.txt");
        fs::write(&p, b"12345").unwrap();
        assert_eq!(read_limited(&p, 5).unwrap(), b"12345");
        assert!(read_limited(&p, 4).is_err());
        assert_eq!(read_text(&p).unwrap(), "12345");
        fs::write(&p, b"ab\xff").unwrap();
        assert!(read_text(&p).unwrap_err().to_string().contains("byte 2"));
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_names_parse_back_to_their_owner() {
        assert_eq!(temporary_owner(".a.json.tmp.123"), Some(123));
        assert_eq!(temporary_owner(".a.json.tmp.123.4"), Some(123));
        assert_eq!(temporary_owner("a.json.tmp.123"), None);
        assert_eq!(temporary_owner(".a.json.tmp.x"), None);
        assert_eq!(temporary_owner(".a.json.tmp.12.x"), None);
        assert_eq!(temporary_owner(".tmp.12"), None);
        assert!(
            temporary_name(std::ffi::OsStr::new("a.json"))
                .to_str()
                .and_then(temporary_owner)
                == Some(std::process::id())
        );
    }
}
