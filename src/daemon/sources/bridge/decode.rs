//! Decoding and bookkeeping without sockets: senders, counts, `Connected`/`Disconnected`.

#[allow(unused_imports)]
use super::*;

/// What the bridge counted, for status (`BridgeSource::stats_handle`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct BridgeStats {
    /// Frames emitted.
    pub frames: u64,
    /// Lines read (blank ones not counted).
    pub lines: u64,
    /// Lines refused whole, by reason ([`BadReason::name`]).
    pub bad_lines: BTreeMap<&'static str, u64>,
    /// Parts of kept lines refused (joints, confidences, times), by reason.
    pub dropped: BTreeMap<&'static str, u64>,
    /// Unix clients connected now plus UDP senders remembered.
    pub senders: usize,
    /// Senders that sent a frame within the silence timeout.
    pub streaming: usize,
    /// Unix clients refused (over `max_clients`).
    pub refused_clients: u64,
    /// Frames in which the subject seemed to face away from the camera.
    pub facing_away_frames: u64,
    /// Frames refused whole for being outside physical limits, by reason ([`Implausible::name`]).
    pub refused_frames: BTreeMap<&'static str, u64>,
    /// UDP datagrams refused before decoding, by reason ([`AuthRefusal::name`]).
    pub refused_datagrams: BTreeMap<&'static str, u64>,
    /// Unix clients closed for sending no line for `idle_timeout_s`.
    pub idle_closed: u64,
}

/// Who is behind a sender, for rate-limiting its warnings: a reconnecting client or a new UDP
/// port is the same peer, so it cannot buy itself a fresh allowance of log lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Peer {
    /// A Unix client's user (from the socket's peer credentials).
    Uid(u32),
    /// A Unix client whose credentials could not be read.
    UnknownUid,
    /// A UDP sender's address (without its port).
    Ip(std::net::IpAddr),
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Peer::Uid(uid) => write!(f, "uid {uid}"),
            Peer::UnknownUid => write!(f, "an unknown uid"),
            Peer::Ip(ip) => write!(f, "{ip}"),
        }
    }
}

/// Warnings logged per peer: a burst of [`LOGGED_BAD_LINES`], then one per
/// [`BAD_SUMMARY_INTERVAL_S`] (a token bucket); the rest are counted and summarised.
#[derive(Debug)]
pub(super) struct LogBudget {
    tokens: f64,
    refilled_t: f64,
    suppressed: u64,
    summarised_t: f64,
}

impl LogBudget {
    pub(super) fn new(now: f64) -> LogBudget {
        LogBudget {
            tokens: f64::from(LOGGED_BAD_LINES),
            refilled_t: now,
            suppressed: 0,
            summarised_t: now,
        }
    }

    /// Whether one more warning may be logged now (else it is counted as suppressed).
    pub(super) fn take(&mut self, now: f64) -> bool {
        let refill = (now - self.refilled_t).max(0.0) / BAD_SUMMARY_INTERVAL_S;
        self.tokens = (self.tokens + refill).min(f64::from(LOGGED_BAD_LINES));
        self.refilled_t = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            self.suppressed += 1;
            false
        }
    }
}

/// Who sent a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SenderKey {
    /// A Unix-socket connection, numbered from 1 in accept order.
    Unix(u64),
    Udp(SocketAddr),
}

#[derive(Debug)]
pub(super) struct Sender {
    desc: String,
    tracker: Option<String>,
    hello: Conventions,
    framer: LineFramer,
    line_no: u64,
    streaming: bool,
    last_frame_t: f64,
    last_input_t: f64,
    peer: Peer,
    /// Where each joint was last let through: the reference of the speed limit.
    track: JointTrack,
    facing_checked: u32,
    facing_away: u32,
    warned_facing: bool,
    warned_range: bool,
}

impl Sender {
    pub(super) fn new(desc: String, peer: Peer, max_line_bytes: usize, now: f64) -> Sender {
        Sender {
            desc,
            tracker: None,
            hello: Conventions::default(),
            framer: LineFramer::new(max_line_bytes),
            line_no: 0,
            streaming: false,
            last_frame_t: now,
            last_input_t: now,
            peer,
            track: JointTrack::default(),
            facing_checked: 0,
            facing_away: 0,
            warned_facing: false,
            warned_range: false,
        }
    }

    /// The tracker's name (escaped: it comes from the sender) and where it connected.
    fn who(&self) -> String {
        match &self.tracker {
            Some(t) => format!("{} over {}", excerpt(t), self.desc),
            None => format!("a tracker over {}", self.desc),
        }
    }
}

/// The bridge's decoding and bookkeeping: senders, their defaults and line buffers, the
/// counts, `Connected`/`Disconnected`. Fed by [`BridgeSource`] (or tests) with bytes.
#[derive(Debug)]
pub struct BridgeCore {
    settings: BridgeSettings,
    /// The listening address for messages (`unix:/run/sescd/tracker.sock`).
    listen: String,
    senders: HashMap<SenderKey, Sender>,
    /// Warning allowances per peer (one per uid or address: bounded by the machine's users).
    budgets: HashMap<Peer, LogBudget>,
    pub(super) stats: BridgeStats,
    connected: bool,
}

impl BridgeCore {
    pub fn new(settings: BridgeSettings, listen: &Listen) -> BridgeCore {
        BridgeCore {
            settings,
            listen: listen.to_string(),
            senders: HashMap::new(),
            budgets: HashMap::new(),
            stats: BridgeStats::default(),
            connected: false,
        }
    }

    #[cfg(test)]
    pub fn stats(&self) -> &BridgeStats {
        &self.stats
    }

    pub(super) fn settings(&self) -> &BridgeSettings {
        &self.settings
    }

    fn desc(&self, key: SenderKey) -> String {
        match key {
            SenderKey::Unix(id) => format!("{} (client {id})", self.listen),
            SenderKey::Udp(peer) => format!("{} from {peer}", self.listen),
        }
    }

    /// A Unix client connected (`uid`: its peer credentials, when readable).
    pub fn opened(&mut self, key: SenderKey, uid: Option<u32>, now: f64) {
        let peer = uid.map_or(Peer::UnknownUid, Peer::Uid);
        let s = Sender::new(self.desc(key), peer, self.settings.max_line_bytes, now);
        tracing::debug!("bridge: {} connected", s.desc);
        self.senders.insert(key, s);
        self.update_counts();
    }

    /// Bytes from a Unix client (any split of its stream).
    pub fn data(&mut self, key: SenderKey, bytes: &[u8], now: f64, out: &mut Vec<SourceEvent>) {
        let Some(mut s) = self.senders.remove(&key) else {
            return;
        };
        s.last_input_t = now;
        let mut framed = Vec::new();
        s.framer.push(bytes, &mut framed);
        for f in framed {
            self.framed(&mut s, f, now, out);
        }
        self.senders.insert(key, s);
        self.update_counts();
    }

    /// A Unix client closed (or its read failed, or the daemon closed it: `error` says why,
    /// as a whole sentence: "read failed: …").
    pub fn closed(
        &mut self,
        key: SenderKey,
        error: Option<&str>,
        now: f64,
        out: &mut Vec<SourceEvent>,
    ) {
        let Some(mut s) = self.senders.remove(&key) else {
            return;
        };
        let mut framed = Vec::new();
        s.framer.finish(&mut framed);
        for f in framed {
            self.framed(&mut s, f, now, out);
        }
        match error {
            Some(e) => tracing::info!("bridge: {}: {e}", s.who()),
            None => tracing::debug!("bridge: {} closed the connection", s.who()),
        }
        if s.streaming {
            let reason = match error {
                Some(e) => format!("{}: {e}", s.who()),
                None => format!("{} closed the connection", s.who()),
            };
            self.stop_streaming(&mut s, reason, false, out);
        }
        self.update_counts();
    }

    /// One UDP datagram: one or more lines.
    pub fn datagram(
        &mut self,
        peer: SocketAddr,
        bytes: &[u8],
        now: f64,
        out: &mut Vec<SourceEvent>,
    ) {
        if !peer.ip().is_loopback() {
            // cannot happen on a loopback socket; refused anyway
            count(&mut self.stats.bad_lines, BadReason::NotLoopback.name());
            let detail = format!("datagram from {peer} refused: not from this machine");
            self.warn_limited(Peer::Ip(peer.ip()), now, &detail);
            return;
        }
        let key = SenderKey::Udp(peer);
        let mut s = match self.senders.remove(&key) {
            Some(s) => s,
            None => {
                self.forget_old_udp_senders();
                let s = Sender::new(
                    self.desc(key),
                    Peer::Ip(peer.ip()),
                    self.settings.max_line_bytes,
                    now,
                );
                tracing::debug!("bridge: new sender {}", s.desc);
                s
            }
        };
        s.last_input_t = now;
        let mut lines: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
        if lines.last().is_some_and(|l| l.is_empty()) {
            lines.pop();
        }
        for line in lines {
            let f = if line.len() > self.settings.max_line_bytes {
                Framed::TooLong(line.len())
            } else {
                let line = line.strip_suffix(b"\r").unwrap_or(line);
                Framed::Line(line.to_vec())
            };
            self.framed(&mut s, f, now, out);
        }
        self.senders.insert(key, s);
        self.update_counts();
    }

    /// Time passed: silent senders stop streaming, summaries of unlogged bad lines are due.
    pub fn tick(&mut self, now: f64, out: &mut Vec<SourceEvent>) {
        let timeout = self.settings.silence_timeout_s;
        let silent: Vec<SenderKey> = self
            .senders
            .iter()
            .filter(|(_, s)| s.streaming && now - s.last_frame_t >= timeout)
            .map(|(k, _)| *k)
            .collect();
        for key in silent {
            if let Some(mut s) = self.senders.remove(&key) {
                let reason = format!("no frames from {} for {timeout} s", s.who());
                self.stop_streaming(&mut s, reason, true, out);
                self.senders.insert(key, s);
            }
        }
        self.summarise_suppressed(now);
        self.update_counts();
    }

    /// Logs `detail` as a warning unless `peer` has used up its allowance (then it is counted
    /// and summarised every [`BAD_SUMMARY_INTERVAL_S`]).
    pub(super) fn warn_limited(&mut self, peer: Peer, now: f64, detail: &str) {
        if self.log_allowed(peer, now) {
            tracing::warn!("bridge: {detail}");
        }
    }

    /// Whether `peer` may have one more log line now (else it is counted as suppressed).
    pub(super) fn log_allowed(&mut self, peer: Peer, now: f64) -> bool {
        self.budgets
            .entry(peer)
            .or_insert_with(|| LogBudget::new(now))
            .take(now)
    }

    /// One line per peer whose warnings were suppressed since the last summary.
    fn summarise_suppressed(&mut self, now: f64) {
        for (peer, b) in &mut self.budgets {
            if b.suppressed > 0 && now - b.summarised_t >= BAD_SUMMARY_INTERVAL_S {
                tracing::warn!(
                    "bridge: {} more log lines about input from {peer} not logged (see \
                     status for the counts by reason)",
                    b.suppressed
                );
                b.suppressed = 0;
                b.summarised_t = now;
            }
        }
    }

    fn forget_old_udp_senders(&mut self) {
        let udp: Vec<(SenderKey, f64, bool)> = self
            .senders
            .iter()
            .filter(|(k, _)| matches!(k, SenderKey::Udp(_)))
            .map(|(k, s)| (*k, s.last_input_t, s.streaming))
            .collect();
        if udp.len() < MAX_UDP_SENDERS {
            return;
        }
        if let Some((key, _, _)) = udp
            .iter()
            .filter(|(_, _, streaming)| !streaming)
            .min_by(|a, b| a.1.total_cmp(&b.1))
        {
            self.senders.remove(key);
        }
    }

    fn update_counts(&mut self) {
        self.stats.senders = self.senders.len();
        self.stats.streaming = self.senders.values().filter(|s| s.streaming).count();
    }

    /// A sender stops streaming. The last one gives `Disconnected` (the pipeline logs it as a
    /// warning); one that went `silent` beside others is warned about here, once, so a tracker
    /// that stops is in the log before its connection is cut (`idle_timeout_s`).
    fn stop_streaming(
        &mut self,
        s: &mut Sender,
        reason: String,
        silent: bool,
        out: &mut Vec<SourceEvent>,
    ) {
        s.streaming = false;
        let others = self.senders.values().any(|o| o.streaming);
        if others && silent {
            tracing::warn!("bridge: {reason} (other senders still streaming)");
        } else if others {
            tracing::info!("bridge: {reason} (other senders still streaming)");
        } else if self.connected {
            self.connected = false;
            out.push(SourceEvent::disconnected(NAME, reason));
        }
    }

    /// Counts and (rate limited per peer) logs a refused line or part of one.
    fn bad(&mut self, s: &mut Sender, bad: &BadLine, whole_line: bool, now: f64) {
        let map = if whole_line {
            &mut self.stats.bad_lines
        } else {
            &mut self.stats.dropped
        };
        count(map, bad.reason.name());
        let what = format!("{}: {}", bad.reason.name(), bad.detail);
        self.warn_line(s, now, &what);
    }

    /// Logs (rate limited per peer) `what` about the sender's current line.
    fn warn_line(&mut self, s: &Sender, now: f64, what: &str) {
        let detail = format!("{} line {}: {what}", s.desc, s.line_no);
        self.warn_limited(s.peer, now, &detail);
    }

    fn framed(&mut self, s: &mut Sender, f: Framed, now: f64, out: &mut Vec<SourceEvent>) {
        match f {
            Framed::TooLong(n) => {
                s.line_no += 1;
                self.stats.lines += 1;
                let bad = BadLine::new(
                    BadReason::TooLong,
                    format!(
                        "line of {n}+ bytes refused (max_line_bytes = {}); the stream carries on after it",
                        self.settings.max_line_bytes
                    ),
                );
                self.bad(s, &bad, true, now);
            }
            Framed::Line(line) => {
                if line.iter().all(u8::is_ascii_whitespace) {
                    return;
                }
                s.line_no += 1;
                self.stats.lines += 1;
                match parse_line(&line) {
                    Err(bad) => self.bad(s, &bad, true, now),
                    Ok(Message::Hello {
                        tracker,
                        conventions,
                    }) => {
                        if tracker.is_some() {
                            s.tracker = tracker;
                        }
                        s.hello = conventions;
                        // hellos cost a log line each: the peer's allowance, like warnings
                        if !self.log_allowed(s.peer, now) {
                            return;
                        }
                        tracing::info!(
                            "bridge: hello from {} (mapping {}, units {}, axes {})",
                            s.who(),
                            s.hello.mapping.unwrap_or(self.settings.mapping).name(),
                            s.hello.units.unwrap_or(self.settings.units).name(),
                            s.hello.axes.unwrap_or(self.settings.axes).name()
                        );
                    }
                    Ok(Message::Skeleton(msg)) => self.skeleton(s, &msg, now, out),
                }
            }
        }
    }

    fn skeleton(
        &mut self,
        s: &mut Sender,
        msg: &SkeletonMessage,
        now: f64,
        out: &mut Vec<SourceEvent>,
    ) {
        let defaults = Conventions {
            mapping: Some(self.settings.mapping),
            units: Some(self.settings.units),
            axes: Some(self.settings.axes),
            swap_left_right: Some(self.settings.swap_left_right),
        };
        let c = msg.conventions.or(&s.hello).or(&defaults);
        let mapping = c.mapping.unwrap_or(Mapping::Canonical);
        let conv = Resolved {
            mapping,
            metres_per_unit: c.units.unwrap_or(Units::Native).metres_per_unit(mapping),
            axes: c.axes.unwrap_or(Axes::Native),
            swap: c.swap_left_right.unwrap_or(false),
        };
        let mut issues = msg.issues.clone();
        let frame = build_frame(msg, conv, now, &mut issues);
        for bad in &issues {
            self.bad(s, bad, false, now);
        }
        let limits = check_frame(&frame).and_then(|()| check_speed(&frame, &s.track));
        if let Err(refusal) = limits {
            // refused frames do not keep the sender streaming: nothing usable came
            count(&mut self.stats.refused_frames, refusal.reason.name());
            let what = format!(
                "frame refused ({}): {}",
                refusal.reason.name(),
                refusal.detail
            );
            self.warn_line(s, now, &what);
            return;
        }
        s.track.update(&frame);
        self.check_plausible(s, &frame);
        self.stats.frames += 1;
        s.last_frame_t = now;
        if !s.streaming {
            s.streaming = true;
            if self.senders.values().any(|o| o.streaming) {
                tracing::warn!(
                    "bridge: {} streams while another sender does: their frames interleave",
                    s.who()
                );
            }
            self.connected = true;
            out.push(SourceEvent::connected(NAME, s.who()));
        }
        out.push(SourceEvent::Skeleton(Box::new(frame)));
    }

    /// Warns once per sender when the frames look like wrong axes (frames too far away for
    /// the units are refused before this: [`check_frame`]).
    fn check_plausible(&mut self, s: &mut Sender, frame: &SkeletonFrame) {
        if !s.warned_range {
            let behind = frame.joints.iter().flatten().any(|p| p[2] < 0.0);
            if behind {
                s.warned_range = true;
                tracing::warn!(
                    "bridge: {}: joints behind the camera: check units and axes (docs/bridge.md)",
                    s.who(),
                );
            }
        }
        if let Some(away) = faces_away(frame) {
            if away {
                self.stats.facing_away_frames += 1;
                s.facing_away += 1;
            }
            s.facing_checked += 1;
            if !s.warned_facing
                && s.facing_checked >= FACING_CHECK_FRAMES
                && s.facing_away * 2 > s.facing_checked
            {
                s.warned_facing = true;
                tracing::warn!(
                    "bridge: {}: the subject seems to face away from the camera in most frames; \
                     if they face it, left and right are swapped (swap_left_right) or x is \
                     mirrored (axes)",
                    s.who()
                );
            }
        }
    }
}

/// One more under `name`.
fn count(counts: &mut BTreeMap<&'static str, u64>, name: &'static str) {
    *counts.entry(name).or_default() += 1;
}
