//! The socket file: created with its directory and mode, stale ones replaced, live ones and
//! other files refused.

use std::io::ErrorKind;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};

use sesc::server::bind;

fn mode(path: &std::path::Path) -> u32 {
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[test]
fn bind_creates_the_directory_and_sets_the_mode() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a/b/sescd.sock");
    let listener = bind(&path, 0o660).unwrap();
    let meta = std::fs::symlink_metadata(&path).unwrap();
    assert!(meta.file_type().is_socket());
    assert_eq!(mode(&path), 0o660);
    UnixStream::connect(&path).unwrap();
    drop(listener);

    let other = dir.path().join("private.sock");
    let _l = bind(&other, 0o600).unwrap();
    assert_eq!(mode(&other), 0o600);
}

#[test]
fn a_stale_socket_is_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sescd.sock");
    drop(UnixListener::bind(&path).unwrap()); // a daemon that died: the file stays
    assert!(path.exists());
    assert_eq!(
        UnixStream::connect(&path).unwrap_err().kind(),
        ErrorKind::ConnectionRefused
    );
    let listener = bind(&path, 0o640).unwrap();
    assert_eq!(mode(&path), 0o640);
    let _client = UnixStream::connect(&path).unwrap();
    listener.set_nonblocking(false).unwrap();
    listener.accept().unwrap();
}

#[test]
fn a_live_socket_is_refused_and_left_working() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sescd.sock");
    let first = UnixListener::bind(&path).unwrap();
    let err = bind(&path, 0o660).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::AddrInUse);
    assert!(err.to_string().contains("another daemon"), "{err}");
    let _client = UnixStream::connect(&path).unwrap();
    // the probe connection from bind, then ours
    first.accept().unwrap();
    first.accept().unwrap();
}

#[test]
fn another_kind_of_file_is_refused_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sescd.sock");
    std::fs::write(&path, "precious").unwrap();
    let err = bind(&path, 0o660).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::AlreadyExists);
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "precious");
}
