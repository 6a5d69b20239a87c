//! The bridge's settings (`[bridge]`), where it listens, and its errors.

#[allow(unused_imports)]
use super::*;

/// The bridge's part of the daemon's configuration (the `[bridge]` table; every key optional).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeSettings {
    /// `unix:/path/to.sock` or `udp:127.0.0.1:7789` (loopback addresses only).
    pub listen: String,
    /// File mode of the Unix socket (TOML: `socket_mode = 0o660`).
    pub socket_mode: u32,
    /// Joint names of a sender that says nothing else (`canonical`, `nite2`, `kinect_v2`,
    /// `azure_kinect`, `mediapipe`).
    pub mapping: Mapping,
    /// Units of a sender that says nothing else; `native` = the mapping's own (docs/bridge.md).
    pub units: Units,
    /// Axes of a sender that says nothing else; `native` = the mapping's own.
    pub axes: Axes,
    /// Relabel left joints as right and right as left (a tracker naming sides from the
    /// camera's view instead of the subject's).
    pub swap_left_right: bool,
    /// A longer line is refused (counted) and the connection carries on after it.
    pub max_line_bytes: usize,
    /// Unix clients at once; more are refused (closed at once).
    pub max_clients: usize,
    /// Unix clients at once from one user (peer credentials), so one account cannot take
    /// every place from the tracker.
    pub max_clients_per_uid: usize,
    /// When not empty, only these users (peer credentials) may connect to the Unix socket,
    /// whatever its file mode lets in.
    pub allowed_uids: Vec<u32>,
    /// A Unix client that sends no complete line for this long is closed (idle connections
    /// would otherwise hold places for ever).
    pub idle_timeout_s: f64,
    /// No frame from any sender for this long gives `Disconnected`.
    pub silence_timeout_s: f64,
    /// UDP: the shared secret each datagram's HMAC-SHA256 tag is made with (a file readable
    /// by the daemon's group only). Required with a `udp:` listen unless `insecure_udp`.
    pub secret_file: Option<PathBuf>,
    /// UDP without `secret_file`: take datagrams from every account of the machine.
    pub insecure_udp: bool,
}

impl Default for BridgeSettings {
    fn default() -> Self {
        BridgeSettings {
            listen: DEFAULT_LISTEN.to_string(),
            socket_mode: DEFAULT_SOCKET_MODE,
            mapping: Mapping::Canonical,
            units: Units::Native,
            axes: Axes::Native,
            swap_left_right: false,
            max_line_bytes: 64 * 1024,
            max_clients: 8,
            max_clients_per_uid: 2,
            allowed_uids: Vec::new(),
            idle_timeout_s: 5.0,
            silence_timeout_s: 1.0,
            secret_file: None,
            insecure_udp: false,
        }
    }
}

impl BridgeSettings {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<Listen, BridgeError> {
        let listen = Listen::parse(&self.listen)?;
        if !(256..=16 * 1024 * 1024).contains(&self.max_line_bytes) {
            return Err(BridgeError::setting(
                "bridge.max_line_bytes",
                format!("{}: must be in 256..=16777216", self.max_line_bytes),
            ));
        }
        if self.max_clients == 0 {
            return Err(BridgeError::setting(
                "bridge.max_clients",
                "0: at least one client must be allowed".into(),
            ));
        }
        if self.max_clients_per_uid == 0 {
            return Err(BridgeError::setting(
                "bridge.max_clients_per_uid",
                "0: at least one client per user must be allowed".into(),
            ));
        }
        if !(self.idle_timeout_s.is_finite() && self.idle_timeout_s > 0.0) {
            return Err(BridgeError::setting(
                "bridge.idle_timeout_s",
                format!(
                    "{}: must be a positive number of seconds",
                    self.idle_timeout_s
                ),
            ));
        }
        if matches!(listen, Listen::Udp(_)) && self.secret_file.is_none() && !self.insecure_udp {
            return Err(BridgeError::setting(
                "bridge.secret_file",
                format!(
                    "missing: {} takes datagrams from every account of this machine; set \
                     secret_file (docs/bridge.md), or insecure_udp = true on a machine whose \
                     users are all trusted",
                    self.listen
                ),
            ));
        }
        if !(self.silence_timeout_s.is_finite() && self.silence_timeout_s > 0.0) {
            return Err(BridgeError::setting(
                "bridge.silence_timeout_s",
                format!(
                    "{}: must be a positive number of seconds",
                    self.silence_timeout_s
                ),
            ));
        }
        if self.socket_mode > 0o777 {
            return Err(BridgeError::setting(
                "bridge.socket_mode",
                format!("{:o}: not a file mode", self.socket_mode),
            ));
        }
        Ok(listen)
    }
}

impl BridgeError {
    fn setting(key: &'static str, detail: String) -> BridgeError {
        BridgeError::Setting { key, detail }
    }

    /// The key a configuration error is about (None: an I/O error).
    pub fn key(&self) -> Option<&'static str> {
        match self {
            BridgeError::Listen(_) => Some("bridge.listen"),
            BridgeError::Setting { key, .. } => Some(key),
            BridgeError::Io { .. } => None,
        }
    }
}

/// Where the bridge listens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Listen {
    Unix(PathBuf),
    /// Always a loopback address ([`Listen::parse`] refuses others).
    Udp(SocketAddr),
}

impl Listen {
    /// Parses `unix:/path` or `udp:<loopback ip>:<port>`. A UDP address off the loopback is
    /// refused: the daemon must not take skeletons from the network.
    pub fn parse(s: &str) -> Result<Listen, BridgeError> {
        let bad = |why: String| BridgeError::Listen(format!("bridge.listen = {s:?}: {why}"));
        if let Some(path) = s.strip_prefix("unix:") {
            if path.is_empty() {
                return Err(bad("no socket path after `unix:`".into()));
            }
            return Ok(Listen::Unix(PathBuf::from(path)));
        }
        if let Some(addr) = s.strip_prefix("udp:") {
            let addr: SocketAddr = addr.parse().map_err(|_| {
                bad("expected `udp:<ip>:<port>` with a numeric IP (127.0.0.1 or [::1])".into())
            })?;
            if !addr.ip().is_loopback() {
                return Err(bad(format!(
                    "{} is not a loopback address: the bridge only listens on 127.0.0.1 or ::1, \
                     the daemon must not take skeletons from the network",
                    addr.ip()
                )));
            }
            return Ok(Listen::Udp(addr));
        }
        Err(bad(
            "expected `unix:/path/to.sock` or `udp:127.0.0.1:<port>`".into(),
        ))
    }
}

impl fmt::Display for Listen {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Listen::Unix(p) => write!(f, "unix:{}", p.display()),
            Listen::Udp(a) => write!(f, "udp:{a}"),
        }
    }
}

/// Why the bridge cannot start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("{0}")]
    Listen(String),
    /// A value out of range: the key (`bridge.max_clients`) and why.
    #[error("{key} = {detail}")]
    Setting { key: &'static str, detail: String },
    #[error("bridge: {what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
}
