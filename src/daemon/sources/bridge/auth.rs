//! UDP datagrams' authentication: loopback is every account of the machine, so a datagram is
//! only taken when it carries an HMAC-SHA256 tag made with the shared secret of
//! `[bridge] secret_file`, over a sequence number that must grow (no replays).
//!
//! A tagged datagram is one header line, then the JSON lines as before (docs/bridge.md):
//!
//! ```text
//! SESC1 <seq> <tag>\n<payload>
//! ```
//!
//! `seq` is the sender's Unix time in microseconds (decimal), `tag` the lowercase hex
//! HMAC-SHA256 of `"<seq>\n" + payload` under the secret.

#[allow(unused_imports)]
use super::*;

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// The header line's first word.
pub const AUTH_PREFIX: &str = "SESC1";
/// Shorter secrets are refused (bytes, surrounding whitespace removed).
pub const MIN_SECRET_BYTES: usize = 16;
/// A datagram whose `seq` is this far from the daemon's clock is refused (a replay of an old
/// capture, or a sender whose clock is wrong).
pub const MAX_CLOCK_SKEW_S: f64 = 10.0;

/// Why a datagram was refused before decoding. Counted under [`AuthRefusal::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthRefusal {
    /// No `SESC1 <seq> <tag>` header line.
    Unauthenticated,
    /// The tag does not match: another secret, or the datagram was changed.
    BadTag,
    /// `seq` is more than [`MAX_CLOCK_SKEW_S`] from the daemon's clock.
    Stale,
    /// `seq` is not above the last accepted one.
    Replayed,
}

impl AuthRefusal {
    pub fn name(self) -> &'static str {
        match self {
            AuthRefusal::Unauthenticated => "unauthenticated",
            AuthRefusal::BadTag => "bad_tag",
            AuthRefusal::Stale => "stale",
            AuthRefusal::Replayed => "replayed",
        }
    }

    pub fn explain(self) -> &'static str {
        match self {
            AuthRefusal::Unauthenticated => {
                "no `SESC1 <seq> <tag>` header: UDP senders need [bridge] secret_file's secret"
            }
            AuthRefusal::BadTag => "the HMAC tag does not match (another secret?)",
            AuthRefusal::Stale => "seq is more than 10 s from the daemon's clock",
            AuthRefusal::Replayed => "seq is not above the last accepted one (a replay?)",
        }
    }
}

/// The secret and the replay guard.
pub struct UdpAuth {
    secret: Vec<u8>,
    /// The highest `seq` accepted (from any sender: one secret, one counter).
    last_seq: u64,
}

impl fmt::Debug for UdpAuth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // never the secret
        f.debug_struct("UdpAuth")
            .field("last_seq", &self.last_seq)
            .finish_non_exhaustive()
    }
}

impl UdpAuth {
    /// Reads the secret of `path`; refuses a missing, short or world-readable file. The error
    /// names the key and the file.
    pub fn from_file(path: &Path) -> Result<UdpAuth, BridgeError> {
        use std::os::unix::fs::PermissionsExt;
        let bad = |detail: String| BridgeError::Setting {
            key: "bridge.secret_file",
            detail: format!("{:?}: {detail}", path.display().to_string()),
        };
        let meta = std::fs::metadata(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o007 != 0 {
            return Err(bad(format!(
                "readable by every user (mode {mode:o}): the secret must be readable by the \
                 daemon's group only (chmod 0640)"
            )));
        }
        let bytes =
            crate::regular_file::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let secret = bytes.trim_ascii().to_vec();
        if secret.len() < MIN_SECRET_BYTES {
            return Err(bad(format!(
                "the secret is {} bytes, at least {MIN_SECRET_BYTES} are needed \
                 (e.g. `head -c 32 /dev/urandom | base64 > FILE`)",
                secret.len()
            )));
        }
        Ok(UdpAuth::new(secret))
    }

    pub fn new(secret: Vec<u8>) -> UdpAuth {
        UdpAuth {
            secret,
            last_seq: 0,
        }
    }

    fn mac(&self, seq: u64, payload: &[u8]) -> Hmac<Sha256> {
        let mut mac =
            Hmac::<Sha256>::new_from_slice(&self.secret).expect("HMAC takes a key of any length");
        mac.update(seq.to_string().as_bytes());
        mac.update(b"\n");
        mac.update(payload);
        mac
    }

    /// The header line for `payload` (senders; the tests).
    pub fn tag(&self, seq: u64, payload: &[u8]) -> String {
        let tag = self.mac(seq, payload).finalize().into_bytes();
        let hex: String = tag.iter().map(|b| format!("{b:02x}")).collect();
        format!("{AUTH_PREFIX} {seq} {hex}\n")
    }

    /// Checks `datagram` at the daemon's Unix time `wall_s`; gives the payload after the
    /// header line.
    pub fn verify<'a>(&mut self, datagram: &'a [u8], wall_s: f64) -> Result<&'a [u8], AuthRefusal> {
        let nl = datagram
            .iter()
            .position(|&b| b == b'\n')
            .ok_or(AuthRefusal::Unauthenticated)?;
        let (header, payload) = (&datagram[..nl], &datagram[nl + 1..]);
        let header = std::str::from_utf8(header).map_err(|_| AuthRefusal::Unauthenticated)?;
        let mut words = header.trim_end_matches('\r').split(' ');
        let (Some(AUTH_PREFIX), Some(seq), Some(tag), None) =
            (words.next(), words.next(), words.next(), words.next())
        else {
            return Err(AuthRefusal::Unauthenticated);
        };
        let seq: u64 = seq.parse().map_err(|_| AuthRefusal::Unauthenticated)?;
        let tag = hex_bytes(tag).ok_or(AuthRefusal::Unauthenticated)?;
        // constant time: the comparison tells an attacker nothing about the tag
        self.mac(seq, payload)
            .verify_slice(&tag)
            .map_err(|_| AuthRefusal::BadTag)?;
        if (seq as f64 / 1e6 - wall_s).abs() > MAX_CLOCK_SKEW_S {
            return Err(AuthRefusal::Stale);
        }
        if seq <= self.last_seq {
            return Err(AuthRefusal::Replayed);
        }
        self.last_seq = seq;
        Ok(payload)
    }
}

fn hex_bytes(s: &str) -> Option<Vec<u8>> {
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

/// The daemon's Unix time in seconds (the clock UDP senders' `seq` is compared with).
pub fn wall_clock_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}
