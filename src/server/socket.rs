//! Creating the listening socket file.

use std::io;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;

/// Where the daemon listens unless configured otherwise.
pub const DEFAULT_SOCKET: &str = "/run/sescd/sescd.sock";
/// Owner and group may connect.
pub const DEFAULT_SOCKET_MODE: u32 = 0o660;

/// Binds the daemon's socket at `path` and sets its file mode.
///
/// Creates the parent directory if it is missing. An existing socket file nobody answers on (a
/// daemon that died) is replaced; if another process accepts connections on it, this refuses
/// with `AddrInUse`. Any other existing file is left alone and refused with `AlreadyExists`.
///
/// The listener is non-blocking, ready for [`serve`](super::serve). Between `bind` and the
/// `chmod` the socket briefly has the umask's mode: keep the parent directory restricted.
pub fn bind(path: &Path, mode: u32) -> io::Result<UnixListener> {
    let context = |e: io::Error, what: &str| {
        io::Error::new(e.kind(), format!("{}: {what}: {e}", path.display()))
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| context(e, "cannot create the socket's directory"))?;
    }
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_socket() => match UnixStream::connect(path) {
            Ok(_) => {
                return Err(io::Error::new(
                    io::ErrorKind::AddrInUse,
                    format!(
                        "{}: another daemon is listening on this socket",
                        path.display()
                    ),
                ))
            }
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
                tracing::info!("{}: removing a stale socket", path.display());
                std::fs::remove_file(path)
                    .map_err(|e| context(e, "cannot remove the stale socket"))?;
            }
            Err(e) => return Err(context(e, "cannot check the existing socket")),
        },
        Ok(_) => {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!("{}: exists and is not a socket", path.display()),
            ))
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(context(e, "cannot inspect")),
    }
    let listener = UnixListener::bind(path).map_err(|e| context(e, "cannot bind"))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
        .map_err(|e| context(e, "cannot set the socket's mode"))?;
    listener.set_nonblocking(true)?;
    Ok(listener)
}
