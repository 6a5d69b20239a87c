//! The source: the sockets on a small current-thread tokio runtime driven inside `poll`.

#[allow(unused_imports)]
use super::*;

/// What the socket tasks hand to the decoder.
pub(super) enum Input {
    Opened(u64),
    Data(u64, Vec<u8>),
    Closed(u64, Option<String>),
    Datagram(SocketAddr, Vec<u8>),
    Refused(String),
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
}

impl BridgeSource {
    /// Binds the socket of `settings.listen`: a Unix socket (its directory created, a stale
    /// socket file replaced, a live one refused, mode `socket_mode`) or a loopback UDP socket.
    pub fn bind(
        settings: &BridgeSettings,
        clock: impl Clock + 'static,
    ) -> Result<BridgeSource, BridgeError> {
        let listen = settings.validate()?;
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
                runtime.spawn(accept_loop(
                    listener,
                    tx.clone(),
                    Arc::new(AtomicUsize::new(0)),
                    settings.max_clients,
                ));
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

    /// The counts, readable from another thread while the source runs (not shown in status
    /// yet: only the tests read them).
    #[cfg(test)]
    pub fn stats_handle(&self) -> BridgeStatsHandle {
        self.shared.clone()
    }

    fn handle(&mut self, input: Input, out: &mut Vec<SourceEvent>) {
        let now = self.clock.now_s();
        match input {
            Input::Opened(id) => self.core.opened(SenderKey::Unix(id), now),
            Input::Data(id, bytes) => self.core.data(SenderKey::Unix(id), &bytes, now, out),
            Input::Closed(id, err) => {
                self.core
                    .closed(SenderKey::Unix(id), err.as_deref(), now, out)
            }
            Input::Datagram(peer, bytes) => self.core.datagram(peer, &bytes, now, out),
            Input::Refused(why) => {
                self.core.stats.refused_clients += 1;
                tracing::warn!("bridge: {why}");
            }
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
    live: Arc<AtomicUsize>,
    max_clients: usize,
) {
    let mut next_id = 1u64;
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                if live.load(Ordering::Acquire) >= max_clients {
                    drop(stream);
                    let why = format!("a client refused: {max_clients} connected (max_clients)");
                    if tx.send(Input::Refused(why)).await.is_err() {
                        return;
                    }
                    continue;
                }
                live.fetch_add(1, Ordering::AcqRel);
                let id = next_id;
                next_id += 1;
                if tx.send(Input::Opened(id)).await.is_err() {
                    return;
                }
                tokio::spawn(read_loop(stream, id, tx.clone(), Arc::clone(&live)));
            }
            Err(e) => {
                // EMFILE and the like: wait instead of spinning
                tracing::warn!("bridge: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

pub(super) async fn read_loop(
    mut stream: tokio::net::UnixStream,
    id: u64,
    tx: mpsc::Sender<Input>,
    live: Arc<AtomicUsize>,
) {
    let mut buf = vec![0u8; 16 * 1024];
    let error = loop {
        match stream.read(&mut buf).await {
            Ok(0) => break None,
            Ok(n) => {
                if tx.send(Input::Data(id, buf[..n].to_vec())).await.is_err() {
                    break None;
                }
            }
            Err(e) => break Some(e.to_string()),
        }
    };
    live.fetch_sub(1, Ordering::AcqRel);
    let _ = tx.send(Input::Closed(id, error)).await;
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
