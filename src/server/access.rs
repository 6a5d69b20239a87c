//! Who may change the daemon's state. Every connection may read (status, streams); commands that
//! change the state (calibration, subject, model, recordings, tare) need the `control` role,
//! given by the peer's credentials (`SO_PEERCRED`, `SO_PEERGROUPS`) or by presenting the control
//! token with `auth`. The token check is transport-neutral: a WebSocket can call
//! [`Access::token_matches`] with the token it received the same way.

use std::fmt;
use std::io;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::io::{AsRawFd, RawFd};
use std::path::{Path, PathBuf};

use tokio::net::UnixStream;

/// Who gets the `control` role from their credentials alone (`[server] control_peers`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlPeers {
    /// Root, the daemon's user, and members of the daemon's group (the default).
    Group,
    /// Root and the daemon's user.
    User,
    /// Nobody: only a client that presented the token.
    None,
}

pub use crate::protocol::Role;

/// The peer of a Unix connection, as the kernel recorded it at `connect`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    pub uid: u32,
    pub gid: u32,
    /// Supplementary groups (empty where the kernel cannot tell).
    pub groups: Vec<u32>,
}

impl Peer {
    pub fn of(stream: &UnixStream) -> io::Result<Peer> {
        let cred = stream.peer_cred()?;
        Ok(Peer {
            uid: cred.uid(),
            gid: cred.gid(),
            groups: peer_groups(stream.as_raw_fd()),
        })
    }

    fn in_group(&self, gid: u32) -> bool {
        self.gid == gid || self.groups.contains(&gid)
    }
}

/// Whether this target has `SO_PEERGROUPS` (Linux 4.13) at the asm-generic value below.
const HAS_SO_PEERGROUPS: bool = cfg!(all(
    target_os = "linux",
    not(any(
        target_arch = "mips",
        target_arch = "mips64",
        target_arch = "sparc",
        target_arch = "sparc64"
    ))
));

/// The peer's supplementary groups (`SO_PEERGROUPS`); empty where the kernel cannot tell.
fn peer_groups(fd: RawFd) -> Vec<u32> {
    // The asm-generic value (the `libc` crate does not export it).
    const SO_PEERGROUPS: libc::c_int = 59;
    const GID_BYTES: usize = std::mem::size_of::<libc::gid_t>();
    if !HAS_SO_PEERGROUPS {
        return Vec::new();
    }
    let mut gids: Vec<libc::gid_t> = vec![0; 64];
    // Twice at most: the first answer says how much room a longer list needs.
    for _ in 0..2 {
        let mut len = (gids.len() * GID_BYTES) as libc::socklen_t;
        // SAFETY: `fd` is a connected socket the caller holds open; the buffer is `len` bytes of
        // writable, initialised memory the kernel fills with gids.
        let r = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                SO_PEERGROUPS,
                gids.as_mut_ptr().cast(),
                &mut len,
            )
        };
        let n = len as usize / GID_BYTES;
        if r == 0 {
            gids.truncate(n.min(gids.len()));
            return gids;
        }
        let erange = io::Error::last_os_error().raw_os_error() == Some(libc::ERANGE);
        if !(erange && n > gids.len() && n <= 65_536) {
            break;
        }
        gids.resize(n, 0);
    }
    Vec::new()
}

/// The shortest token accepted: anything shorter can be guessed.
pub const MIN_TOKEN_CHARS: usize = 16;

/// The control token; never printed.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Token(…)")
    }
}

impl Token {
    /// Reads the token from `path`: its first line, without surrounding whitespace. Refused if
    /// missing, shorter than [`MIN_TOKEN_CHARS`], or readable by every user.
    pub fn from_file(path: &Path) -> Result<Token, String> {
        let meta = std::fs::metadata(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mode = meta.permissions().mode();
        if mode & 0o004 != 0 {
            return Err(format!(
                "{}: readable by every user (mode {:o}): a token must be secret (chmod 0640)",
                path.display(),
                mode & 0o777
            ));
        }
        let text = crate::regular_file::read_to_string(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let token = text.lines().next().unwrap_or("").trim();
        Token::new(token).map_err(|e| format!("{}: {e} on its first line", path.display()))
    }

    /// A token given as text (the dashboard's `[web] token`): at least [`MIN_TOKEN_CHARS`]
    /// characters, surrounding whitespace removed.
    pub fn new(token: &str) -> Result<Token, String> {
        let token = token.trim();
        if token.chars().count() < MIN_TOKEN_CHARS {
            return Err(format!(
                "the token must be at least {MIN_TOKEN_CHARS} characters"
            ));
        }
        Ok(Token(token.to_string()))
    }

    /// The token itself, for a client to send.
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// Compares in time independent of where the first difference is.
    pub fn matches(&self, presented: &str) -> bool {
        let (a, b) = (self.0.as_bytes(), presented.as_bytes());
        let mut diff = a.len() ^ b.len();
        for i in 0..a.len().max(b.len()) {
            let x = a.get(i).copied().unwrap_or(0);
            let y = b.get(i).copied().unwrap_or(0);
            diff |= usize::from(x ^ y);
        }
        diff == 0
    }
}

/// The access policy: who gets `control` from credentials, and the token for everyone else.
#[derive(Debug, Clone, PartialEq)]
pub struct Access {
    pub control_peers: ControlPeers,
    pub token: Option<Token>,
    /// Where the token came from, for the refusal message.
    pub token_file: Option<PathBuf>,
    /// The daemon's own effective uid and gid.
    pub daemon_uid: u32,
    pub daemon_gid: u32,
}

impl Default for Access {
    fn default() -> Access {
        Access::for_this_process(ControlPeers::Group, None, None)
    }
}

impl Access {
    /// The policy for peers of this process (its effective uid and gid).
    pub fn for_this_process(
        control_peers: ControlPeers,
        token: Option<Token>,
        token_file: Option<PathBuf>,
    ) -> Access {
        // SAFETY: geteuid and getegid have no preconditions and cannot fail.
        let (daemon_uid, daemon_gid) = unsafe { (libc::geteuid(), libc::getegid()) };
        Access {
            control_peers,
            token,
            token_file,
            daemon_uid,
            daemon_gid,
        }
    }

    /// The role a peer gets on connecting.
    pub fn role_of(&self, peer: &Peer) -> Role {
        let user = peer.uid == 0 || peer.uid == self.daemon_uid;
        let allowed = match self.control_peers {
            ControlPeers::Group => user || peer.in_group(self.daemon_gid),
            ControlPeers::User => user,
            ControlPeers::None => false,
        };
        if allowed {
            Role::Control
        } else {
            Role::ReadOnly
        }
    }

    /// Whether `presented` is the control token (false when none is configured).
    pub fn token_matches(&self, presented: &str) -> bool {
        self.token.as_ref().is_some_and(|t| t.matches(presented))
    }

    /// How a read-only client could get `control`, for the `forbidden` reply.
    pub fn how_to_get_control(&self) -> String {
        let who = match self.control_peers {
            ControlPeers::Group => Some(format!(
                "connect as root, as the daemon's user (uid {}) or as a member of its group (gid {})",
                self.daemon_uid, self.daemon_gid
            )),
            ControlPeers::User => Some(format!(
                "connect as root or as the daemon's user (uid {})",
                self.daemon_uid
            )),
            ControlPeers::None => None,
        };
        let token = self.token.as_ref().map(|_| {
            let file = self
                .token_file
                .as_ref()
                .map_or(String::new(), |p| format!(" from {}", p.display()));
            format!("send {{\"cmd\":\"auth\",\"token\":…}} with the control token{file} (sesc ctl --token-file)")
        });
        match (who, token) {
            (Some(w), Some(t)) => format!("{w}, or {t}"),
            (Some(w), None) => w,
            (None, Some(t)) => t,
            (None, None) => {
                "nobody may: server.control_peers is \"none\" and no server.token_file is set"
                    .into()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn access(control_peers: ControlPeers) -> Access {
        Access {
            control_peers,
            token: Some(Token("0123456789abcdef".into())),
            token_file: None,
            daemon_uid: 990,
            daemon_gid: 980,
        }
    }

    fn peer(uid: u32, gid: u32, groups: &[u32]) -> Peer {
        Peer {
            uid,
            gid,
            groups: groups.to_vec(),
        }
    }

    #[test]
    fn roles_follow_the_policy() {
        let member = peer(1000, 1000, &[27, 980]);
        let stranger = peer(1001, 1001, &[27]);
        let g = access(ControlPeers::Group);
        assert_eq!(g.role_of(&member), Role::Control);
        assert_eq!(g.role_of(&peer(1002, 980, &[])), Role::Control);
        assert_eq!(g.role_of(&stranger), Role::ReadOnly);
        assert_eq!(g.role_of(&peer(990, 1, &[])), Role::Control);
        assert_eq!(g.role_of(&peer(0, 0, &[])), Role::Control);
        let u = access(ControlPeers::User);
        assert_eq!(u.role_of(&member), Role::ReadOnly);
        assert_eq!(u.role_of(&peer(990, 1, &[])), Role::Control);
        let n = access(ControlPeers::None);
        assert_eq!(n.role_of(&peer(0, 0, &[])), Role::ReadOnly);
    }

    #[test]
    fn the_token_must_match_exactly() {
        let a = access(ControlPeers::None);
        assert!(a.token_matches("0123456789abcdef"));
        assert!(!a.token_matches("0123456789abcde"));
        assert!(!a.token_matches("0123456789abcdefX"));
        assert!(!a.token_matches(""));
        let none = Access {
            token: None,
            ..a.clone()
        };
        assert!(!none.token_matches(""));
        assert!(format!("{a:?}").contains("Token(…)"));
        assert!(!format!("{a:?}").contains("0123"));
    }

    #[test]
    fn token_files_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("token");
        std::fs::write(&f, "  s3cret-s3cret-s3cret \nsecond line\n").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o640)).unwrap();
        assert!(Token::from_file(&f)
            .unwrap()
            .matches("s3cret-s3cret-s3cret"));
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(Token::from_file(&f).unwrap_err().contains("every user"));
        std::fs::write(&f, "short\n").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(Token::from_file(&f).unwrap_err().contains("16 characters"));
        assert!(Token::from_file(&dir.path().join("missing")).is_err());
    }
}
