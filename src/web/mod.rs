//! The therapist's dashboard: a web page served by the daemon (axum on the daemon's tokio
//! runtime), and the HTTP/WebSocket face of the daemon's protocol. docs/protocol.md describes
//! what a client sees ("HTTP and WebSocket").
//!
//! - [`WebConfig`]: the `[web]` section, checked once here ([`WebConfig::check`]) and turned
//!   into what the server needs ([`WebConfig::prepare`]: the listening address and the token).
//! - [`security`]: the Host, Origin and token checks every request goes through.
//! - [`tickets`]: single-use tickets, so that the page's WebSocket and reports are opened
//!   without the token in their address.
//! - [`routes`]: the router: the embedded page, `GET /api/v1/status`, the store's subjects and
//!   sessions (read-only), and `GET /api/v1/stream`, a WebSocket that carries the socket's own
//!   JSON messages: each WebSocket is served by the socket server's connection code
//!   ([`crate::server::serve_connection`]) through a socket pair, so hello, subscribe,
//!   commands, the per-client drop-oldest queue and `dropped` notices are the socket's.
//!
//! Every asset is embedded in the binary (`include_str!`), hand-written HTML, CSS and canvas
//! drawing without a library or a build step.

pub mod downloads;
pub mod routes;
pub mod security;
pub mod series_cache;
pub mod tickets;

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;

pub use routes::{serve, WebState};
pub use security::{HostPolicy, WebToken};

/// Where the dashboard listens unless configured otherwise: loopback only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8750";

/// The `[web]` section (every key optional).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WebConfig {
    /// Serve the dashboard at all.
    pub enabled: bool,
    /// `address:port` (an IP address, not a name): loopback by default. Any other address
    /// needs a token.
    pub listen: String,
    /// The access token itself (at least 16 characters). Prefer `token_file`.
    pub token: Option<String>,
    /// A file whose first line is the token (not readable by every user).
    pub token_file: Option<PathBuf>,
    /// Host names (besides `localhost` and IP addresses, always allowed) under which the
    /// page may be reached: the machine's name on the home network, a reverse proxy's name.
    pub allowed_hosts: Vec<String>,
}

impl Default for WebConfig {
    fn default() -> WebConfig {
        WebConfig {
            enabled: true,
            listen: DEFAULT_LISTEN.to_string(),
            token: None,
            token_file: None,
            allowed_hosts: Vec::new(),
        }
    }
}

/// A `[web]` value the daemon cannot run with: the key (`web.listen`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct WebConfigError {
    pub key: &'static str,
    pub message: String,
}

/// What [`WebConfig::prepare`] gives the daemon: where to listen and who may.
#[derive(Debug, Clone)]
pub struct PreparedWeb {
    pub listen: SocketAddr,
    pub token: Option<WebToken>,
    pub hosts: HostPolicy,
}

impl WebConfig {
    fn listen_addr(&self) -> Result<SocketAddr, WebConfigError> {
        self.listen.parse().map_err(|_| WebConfigError {
            key: "web.listen",
            message: format!(
                "{:?} is not an IP address and port (e.g. \"127.0.0.1:8750\", \"[::1]:8750\", \
                 \"0.0.0.0:8750\")",
                self.listen
            ),
        })
    }

    /// Checks the values without reading the token file; the error names the key.
    pub fn check(&self) -> Result<(), WebConfigError> {
        let bad = |key: &'static str, message: String| Err(WebConfigError { key, message });
        let listen = self.listen_addr()?;
        if let Some(t) = &self.token {
            if let Err(message) = WebToken::new(t) {
                return bad("web.token", message);
            }
        }
        if self.token.is_some() && self.token_file.is_some() {
            return bad(
                "web.token",
                "give web.token or web.token_file, not both".into(),
            );
        }
        if self
            .token_file
            .as_ref()
            .is_some_and(|p| p.as_os_str().is_empty())
        {
            return bad("web.token_file", "empty path".into());
        }
        for h in &self.allowed_hosts {
            if h.is_empty() || h.contains([':', '/', ' ']) {
                return bad(
                    "web.allowed_hosts",
                    format!("{h:?} is not a host name (no port, no scheme: \"sesc.local\")"),
                );
            }
        }
        if self.enabled
            && !is_loopback(listen.ip())
            && self.token.is_none()
            && self.token_file.is_none()
        {
            return bad(
                "web.token",
                format!(
                    "web.listen = {:?} is not a loopback address: anyone on the network could \
                     reach the dashboard, so a token is required (web.token_file or web.token, \
                     at least {} characters); or listen on 127.0.0.1",
                    self.listen,
                    security::MIN_WEB_TOKEN_CHARS
                ),
            );
        }
        Ok(())
    }

    /// The address and the token (read from `token_file`), for the daemon's start; None when
    /// the dashboard is disabled.
    pub fn prepare(&self) -> Result<Option<PreparedWeb>, WebConfigError> {
        self.check()?;
        if !self.enabled {
            return Ok(None);
        }
        let listen = self.listen_addr()?;
        let token = match (&self.token, &self.token_file) {
            (Some(t), _) => Some(WebToken::new(t).map_err(|message| WebConfigError {
                key: "web.token",
                message,
            })?),
            (None, Some(f)) => Some(WebToken::from_file(f).map_err(|message| WebConfigError {
                key: "web.token_file",
                message,
            })?),
            (None, None) => None,
        };
        Ok(Some(PreparedWeb {
            listen,
            token,
            hosts: HostPolicy::new(&self.allowed_hosts),
        }))
    }
}

fn is_loopback(ip: IpAddr) -> bool {
    match ip {
        IpAddr::V4(v4) => v4.is_loopback(),
        IpAddr::V6(v6) => {
            v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_listen_on_loopback_without_a_token() {
        let c = WebConfig::default();
        assert!(c.check().is_ok());
        let p = c.prepare().unwrap().unwrap();
        assert_eq!(p.listen, "127.0.0.1:8750".parse().unwrap());
        assert!(p.token.is_none());
    }

    #[test]
    fn elsewhere_needs_a_token() {
        let c: WebConfig = toml::from_str("listen = \"0.0.0.0:8750\"").unwrap();
        let e = c.check().unwrap_err();
        assert_eq!(e.key, "web.token");
        assert!(e.message.contains("not a loopback address"), "{e}");
        let c = WebConfig {
            token: Some("0123456789abcdef-long".into()),
            ..c
        };
        assert!(c.check().is_ok());
        let short = WebConfig {
            token: Some("short".into()),
            ..c.clone()
        };
        assert_eq!(short.check().unwrap_err().key, "web.token");
        let disabled: WebConfig =
            toml::from_str("enabled = false\nlisten = \"0.0.0.0:8750\"").unwrap();
        assert!(disabled.prepare().unwrap().is_none());
    }

    #[test]
    fn bad_values_name_their_key() {
        let c: WebConfig = toml::from_str("listen = \"localhost:8750\"").unwrap();
        let e = c.check().unwrap_err();
        assert_eq!(e.key, "web.listen");
        assert!(e.message.contains("localhost:8750"), "{e}");
        let c: WebConfig = toml::from_str("allowed_hosts = [\"http://x\"]").unwrap();
        assert_eq!(c.check().unwrap_err().key, "web.allowed_hosts");
        assert!(toml::from_str::<WebConfig>("port = 1").is_err());
        let missing = WebConfig {
            token_file: Some("/nonexistent/web.token".into()),
            ..WebConfig::default()
        };
        assert!(missing.check().is_ok());
        let e = missing.prepare().unwrap_err();
        assert_eq!(e.key, "web.token_file");
        assert!(e.message.contains("/nonexistent/web.token"), "{e}");
        assert!(is_loopback("::1".parse().unwrap()));
        assert!(is_loopback("::ffff:127.0.0.1".parse().unwrap()));
        assert!(!is_loopback("192.168.1.2".parse().unwrap()));
    }
}
