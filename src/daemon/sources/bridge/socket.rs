//! The source: the sockets on a small current-thread tokio runtime driven inside `poll`.

#[allow(unused_imports)]
use super::*;

/// What the socket tasks hand to the decoder.
pub(super) enum Input {
    /// A Unix client connected: its number and its user (peer credentials).
    Opened(u64, Option<u32>),
    Data(u64, Vec<u8>),
    Closed(u64, Option<String>),
    /// A Unix client sent no complete line for `idle_timeout_s` and was closed.
    Idle(u64),
    Datagram(SocketAddr, Vec<u8>),
    Refused(Option<u32>, String),
}

/// How often, at most, the counts are sent to the pipeline (for `status`) when they change.
const COUNTERS_INTERVAL_S: f64 = 0.5;

/// Unix clients connected, in all and per user: the accept loop's limits.
#[derive(Debug, Default)]
pub(super) struct Places {
    total: usize,
    per_uid: HashMap<Option<u32>, usize>,
}

impl Places {
    /// Takes a place for a client of `uid`, or says which limit is full.
    fn take(
        &mut self,
        uid: Option<u32>,
        max_total: usize,
        max_per_uid: usize,
    ) -> Result<(), String> {
        let mine = self.per_uid.get(&uid).copied().unwrap_or(0);
        if self.total >= max_total {
            return Err(format!("{max_total} connected (max_clients)"));
        }
        if mine >= max_per_uid {
            return Err(format!(
                "{mine} connected from this user (max_clients_per_uid)"
            ));
        }
        self.total += 1;
        *self.per_uid.entry(uid).or_default() += 1;
        Ok(())
    }

    fn free(&mut self, uid: Option<u32>) {
        self.total = self.total.saturating_sub(1);
        if let Some(n) = self.per_uid.get_mut(&uid) {
            *n -= 1;
            if *n == 0 {
                self.per_uid.remove(&uid);
            }
        }
    }
}

/// The accept loop's limits, from the settings.
#[derive(Debug, Clone)]
pub(super) struct ClientLimits {
    /// Empty: every user the socket's file mode lets in.
    pub(super) allowed_uids: Vec<u32>,
    pub(super) max_clients: usize,
    pub(super) max_clients_per_uid: usize,
    pub(super) idle_timeout: Duration,
}

/// Shared, readable counts for status while the source runs on its thread.
#[derive(Debug, Clone, Default)]
pub struct BridgeStatsHandle(Arc<Mutex<BridgeStats>>);

impl BridgeStatsHandle {
    #[cfg(test)]
    pub fn snapshot(&self) -> BridgeStats {
        self.0.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// The external-tracker bridge as a skeleton source.
pub struct BridgeSource {
    core: BridgeCore,
    listen: Listen,
    clock: Box<dyn Clock>,
    runtime: Option<tokio::runtime::Runtime>,
    rx: mpsc::Receiver<Input>,
    // keeps `rx` open whatever the tasks do
    _tx: mpsc::Sender<Input>,
    socket_path: Option<PathBuf>,
    shared: BridgeStatsHandle,
    /// UDP with `secret_file`: the datagrams' tags are checked.
    auth: Option<UdpAuth>,
    /// The counts last sent to the pipeline, and when.
    counters_sent: Option<(BridgeStats, f64)>,
}

impl BridgeSource {
    /// Binds the socket of `settings.listen`: a Unix socket (its directory created, a stale
    /// socket file replaced, a live one refused, mode `socket_mode`) or a loopback UDP socket.
    pub fn bind(
        settings: &BridgeSettings,
        clock: impl Clock + 'static,
    ) -> Result<BridgeSource, BridgeError> {
        let listen = settings.validate()?;
        let auth = match (&listen, &settings.secret_file) {
            (Listen::Udp(_), Some(path)) => Some(UdpAuth::from_file(path)?),
            (Listen::Unix(_), Some(_)) => {
                tracing::warn!(
                    "bridge: secret_file is for UDP and is not used: the Unix socket is guarded \
                     by its file mode and allowed_uids"
                );
                None
            }
            _ => None,
        };
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(|e| BridgeError::Io {
                what: "cannot start the socket runtime".into(),
                source: e,
            })?;
        let (tx, rx) = mpsc::channel(INPUT_CAPACITY);
        let _guard = runtime.enter();
        let (listen, socket_path) = match listen {
            Listen::Unix(path) => {
                let std_listener =
                    crate::server::bind(&path, settings.socket_mode).map_err(|e| {
                        BridgeError::Io {
                            what: "cannot listen".into(),
                            source: e,
                        }
                    })?;
                let listener = tokio::net::UnixListener::from_std(std_listener).map_err(|e| {
                    BridgeError::Io {
                        what: format!("{}: cannot register the socket", path.display()),
                        source: e,
                    }
                })?;
                let limits = ClientLimits {
                    allowed_uids: settings.allowed_uids.clone(),
                    max_clients: settings.max_clients,
                    max_clients_per_uid: settings.max_clients_per_uid,
                    idle_timeout: Duration::from_secs_f64(settings.idle_timeout_s),
                };
                runtime.spawn(accept_loop(listener, tx.clone(), limits));
                (Listen::Unix(path.clone()), Some(path))
            }
            Listen::Udp(addr) => {
                let io = |what: String| move |e| BridgeError::Io { what, source: e };
                let sock = std::net::UdpSocket::bind(addr)
                    .map_err(io(format!("cannot bind udp:{addr}")))?;
                sock.set_nonblocking(true)
                    .map_err(io(format!("udp:{addr}: cannot set non-blocking")))?;
                let local = sock
                    .local_addr()
                    .map_err(io(format!("udp:{addr}: no local address")))?;
                let sock = tokio::net::UdpSocket::from_std(sock)
                    .map_err(io(format!("udp:{addr}: cannot register the socket")))?;
                runtime.spawn(udp_loop(sock, tx.clone()));
                (Listen::Udp(local), None)
            }
        };
        drop(_guard);
        if matches!(listen, Listen::Udp(_)) && auth.is_none() {
            tracing::warn!(
                "bridge: {listen} takes skeletons from every account of this machine \
                 (insecure_udp = true, no secret_file)"
            );
        }
        tracing::info!("bridge: listening on {listen}");
        Ok(BridgeSource {
            core: BridgeCore::new(settings.clone(), &listen),
            listen,
            clock: Box::new(clock),
            runtime: Some(runtime),
            rx,
            _tx: tx,
            socket_path,
            shared: BridgeStatsHandle::default(),
            auth,
            counters_sent: None,
        })
    }

    /// Where it listens (for UDP with port 0: the port the system chose).
    pub fn local_addr(&self) -> &Listen {
        &self.listen
    }

    #[cfg(test)]
    pub fn stats(&self) -> BridgeStats {
        self.core.stats.clone()
    }

    /// The counts, readable from another thread while the source runs (the daemon's status
    /// gets them as `SourceEvent::Counters` instead).
    #[cfg(test)]
    pub fn stats_handle(&self) -> BridgeStatsHandle {
        self.shared.clone()
    }

    fn handle(&mut self, input: Input, out: &mut Vec<SourceEvent>) {
        let now = self.clock.now_s();
        match input {
            Input::Opened(id, uid) => self.core.opened(SenderKey::Unix(id), uid, now),
            Input::Data(id, bytes) => self.core.data(SenderKey::Unix(id), &bytes, now, out),
            Input::Closed(id, err) => {
                self.core
                    .closed(SenderKey::Unix(id), err.as_deref(), now, out)
            }
            Input::Idle(id) => {
                self.core.stats.idle_closed += 1;
                let why = format!(
                    "closed by the daemon: no complete line for {} s (idle_timeout_s)",
                    self.core.settings().idle_timeout_s
                );
                self.core.closed(SenderKey::Unix(id), Some(&why), now, out);
            }
            Input::Datagram(peer, bytes) => match self.auth.as_mut() {
                None => self.core.datagram(peer, &bytes, now, out),
                Some(auth) => match auth.verify(&bytes, wall_clock_s()) {
                    Ok(payload) => self.core.datagram(peer, payload, now, out),
                    Err(refusal) => {
                        *self
                            .core
                            .stats
                            .refused_datagrams
                            .entry(refusal.name())
                            .or_default() += 1;
                        let detail = format!(
                            "datagram from {peer} refused ({}): {}",
                            refusal.name(),
                            refusal.explain()
                        );
                        self.core.warn_limited(Peer::Ip(peer.ip()), now, &detail);
                    }
                },
            },
            Input::Refused(uid, why) => {
                self.core.stats.refused_clients += 1;
                let peer = uid.map_or(Peer::UnknownUid, Peer::Uid);
                self.core
                    .warn_limited(peer, now, &format!("a client of {peer} refused: {why}"));
            }
        }
    }

    /// The counts for `status`, when they changed and the last ones are old enough.
    fn send_counters(&mut self, now: f64, out: &mut Vec<SourceEvent>) {
        let due = match &self.counters_sent {
            None => self.core.stats != BridgeStats::default(),
            Some((sent, t)) => *sent != self.core.stats && now - t >= COUNTERS_INTERVAL_S,
        };
        if due {
            let counters = serde_json::to_value(&self.core.stats).unwrap_or(Value::Null);
            out.push(SourceEvent::Counters {
                source: NAME.to_string(),
                counters,
            });
            self.counters_sent = Some((self.core.stats.clone(), now));
        }
    }
}

pub(super) fn remove_socket(path: &Path) {
    use std::os::unix::fs::FileTypeExt;
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_socket()) {
        if let Err(e) = std::fs::remove_file(path) {
            tracing::debug!("bridge: {}: cannot remove the socket: {e}", path.display());
        }
    }
}

impl Source for BridgeSource {
    fn name(&self) -> String {
        NAME.to_string()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        // a huge timeout waits for events, it does not overflow
        let deadline = Instant::now()
            .checked_add(timeout)
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(365 * 86_400));
        loop {
            let Some(runtime) = self.runtime.as_ref() else {
                return false;
            };
            let remaining = deadline.saturating_duration_since(Instant::now());
            let rx = &mut self.rx;
            let first =
                runtime.block_on(async { tokio::time::timeout(remaining, rx.recv()).await });
            if let Ok(Some(input)) = first {
                self.handle(input, out);
                while let Ok(input) = self.rx.try_recv() {
                    self.handle(input, out);
                }
            }
            let now = self.clock.now_s();
            self.core.tick(now, out);
            self.send_counters(now, out);
            if let Ok(mut shared) = self.shared.0.lock() {
                shared.clone_from(&self.core.stats);
            }
            if !out.is_empty() || Instant::now() >= deadline {
                return true;
            }
        }
    }

    fn close(&mut self) {
        // dropping the runtime drops the listener, the connections and their tasks
        self.runtime.take();
        if let Some(path) = self.socket_path.take() {
            remove_socket(&path);
        }
    }
}

impl Drop for BridgeSource {
    fn drop(&mut self) {
        self.close();
    }
}

pub(super) async fn accept_loop(
    listener: tokio::net::UnixListener,
    tx: mpsc::Sender<Input>,
    limits: ClientLimits,
) {
    let places = Arc::new(Mutex::new(Places::default()));
    let mut next_id = 1u64;
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                let uid = stream.peer_cred().ok().map(|c| c.uid());
                let allowed = limits.allowed_uids.is_empty()
                    || uid.is_some_and(|u| limits.allowed_uids.contains(&u));
                let taken = if allowed {
                    places.lock().map_or(Ok(()), |mut p| {
                        p.take(uid, limits.max_clients, limits.max_clients_per_uid)
                    })
                } else {
                    Err("its user is not in allowed_uids".to_string())
                };
                if let Err(why) = taken {
                    drop(stream);
                    if tx.send(Input::Refused(uid, why)).await.is_err() {
                        return;
                    }
                    continue;
                }
                let id = next_id;
                next_id += 1;
                if tx.send(Input::Opened(id, uid)).await.is_err() {
                    return;
                }
                let places = Arc::clone(&places);
                let idle = limits.idle_timeout;
                let tx = tx.clone();
                tokio::spawn(async move {
                    read_loop(stream, id, tx, idle).await;
                    if let Ok(mut p) = places.lock() {
                        p.free(uid);
                    }
                });
            }
            Err(e) => {
                // EMFILE and the like: wait instead of spinning
                tracing::warn!("bridge: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

/// Reads a client until it closes, fails, or sends no complete line for `idle`: bytes
/// without a newline do not count, so a trickle cannot hold a place either.
pub(super) async fn read_loop(
    mut stream: tokio::net::UnixStream,
    id: u64,
    tx: mpsc::Sender<Input>,
    idle: Duration,
) {
    let mut buf = vec![0u8; 16 * 1024];
    let mut deadline = tokio::time::Instant::now() + idle;
    let closed = loop {
        match tokio::time::timeout_at(deadline, stream.read(&mut buf)).await {
            Err(_) => break Input::Idle(id),
            Ok(Ok(0)) => break Input::Closed(id, None),
            Ok(Ok(n)) => {
                if buf[..n].contains(&b'\n') {
                    deadline = tokio::time::Instant::now() + idle;
                }
                if tx.send(Input::Data(id, buf[..n].to_vec())).await.is_err() {
                    return;
                }
            }
            Ok(Err(e)) => break Input::Closed(id, Some(format!("read failed: {e}"))),
        }
    };
    drop(stream);
    let _ = tx.send(closed).await;
}

pub(super) async fn udp_loop(sock: tokio::net::UdpSocket, tx: mpsc::Sender<Input>) {
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        match sock.recv_from(&mut buf).await {
            Ok((n, peer)) => {
                if tx
                    .send(Input::Datagram(peer, buf[..n].to_vec()))
                    .await
                    .is_err()
                {
                    return;
                }
            }
            Err(e) => {
                tracing::debug!("bridge: udp receive failed: {e}");
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        }
    }
}
