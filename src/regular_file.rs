//! Reading a configured file (the configuration, a profile, the control token, the bridge's
//! secret) without hanging: opening a named pipe for reading waits for a writer, so a FIFO
//! given by mistake would stop `sesc config check` or the daemon's start for good. The file
//! is opened without waiting (`O_NONBLOCK`, which changes nothing for a regular file) and its
//! type checked on the open descriptor, so nothing can swap it in between.

use std::fs::{File, FileType, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// What a file that is not a regular one is, in words.
pub fn describe(kind: FileType) -> &'static str {
    if kind.is_dir() {
        "a directory"
    } else if kind.is_fifo() {
        "a named pipe (FIFO)"
    } else if kind.is_socket() {
        "a socket"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else {
        "not a file"
    }
}

/// Errors when `path` (followed through symlinks, not opened) is not a regular file: for a
/// file another crate opens later (the Kinect's forest).
pub fn check_regular(path: &Path) -> io::Result<()> {
    let kind = std::fs::metadata(path)?.file_type();
    not_regular(kind)
}

fn not_regular(kind: FileType) -> io::Result<()> {
    if kind.is_file() {
        Ok(())
    } else {
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("is {}, not a regular file", describe(kind)),
        ))
    }
}

/// Opens `path` for reading; an error, never a wait, when it is not a regular file.
pub fn open_regular(path: &Path) -> io::Result<File> {
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    not_regular(file.metadata()?.file_type())?;
    Ok(file)
}

/// [`std::fs::read_to_string`] through [`open_regular`].
pub fn read_to_string(path: &Path) -> io::Result<String> {
    let mut text = String::new();
    open_regular(path)?.read_to_string(&mut text)?;
    Ok(text)
}

/// [`std::fs::read`] through [`open_regular`].
pub fn read(path: &Path) -> io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    open_regular(path)?.read_to_end(&mut bytes)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::ffi::OsStrExt;

    fn mkfifo(path: &Path) {
        let c = std::ffi::CString::new(path.as_os_str().as_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    }

    /// Without the check these would wait for a writer forever (the test would hang).
    #[test]
    fn a_named_pipe_or_a_directory_is_refused_without_waiting() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("token");
        mkfifo(&fifo);
        for e in [
            read_to_string(&fifo).unwrap_err(),
            read(&fifo).unwrap_err(),
            check_regular(&fifo).unwrap_err(),
        ] {
            assert_eq!(e.to_string(), "is a named pipe (FIFO), not a regular file");
        }
        let e = read_to_string(dir.path()).unwrap_err();
        assert_eq!(e.to_string(), "is a directory, not a regular file");
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&fifo, &link).unwrap();
        assert!(read(&link).is_err(), "a symlink to a FIFO is a FIFO");
        let file = dir.path().join("f");
        std::fs::write(&file, "a token\n").unwrap();
        assert_eq!(read_to_string(&file).unwrap(), "a token\n");
        assert_eq!(read(&file).unwrap(), b"a token\n");
        check_regular(&file).unwrap();
        assert_eq!(
            read(&dir.path().join("missing")).unwrap_err().kind(),
            io::ErrorKind::NotFound
        );
    }
}
