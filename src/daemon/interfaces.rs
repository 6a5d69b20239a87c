//! The seams between the daemon's parts: the pipeline thread publishes [`ServerMessage`]s
//! through a [`Publisher`] (the server's hub, or a test collector) and receives
//! [`CommandRequest`]s from the server over a crossbeam channel.

use serde_json::Value;

use crate::protocol::{Command, ProtocolError, ServerMessage, Stream};

/// Where the pipeline sends what it computes. Must never block: the pipeline thread runs the
/// 15 Hz signal path and a slow consumer must not slow it.
pub trait Publisher: Send + Sync {
    fn publish(&self, msg: &ServerMessage);

    /// Whether anyone wants `stream` now (lets the pipeline skip building raw messages).
    fn wants(&self, stream: Stream) -> bool {
        let _ = stream;
        true
    }
}

/// A command from a client, with the way back for its reply.
#[derive(Debug)]
pub struct CommandRequest {
    pub command: Command,
    pub reply: tokio::sync::oneshot::Sender<Result<Value, ProtocolError>>,
}

/// A publisher that keeps everything (for tests and replay tools).
#[derive(Debug, Default)]
pub struct CollectingPublisher {
    pub messages: std::sync::Mutex<Vec<ServerMessage>>,
}

impl Publisher for CollectingPublisher {
    fn publish(&self, msg: &ServerMessage) {
        if let Ok(mut m) = self.messages.lock() {
            m.push(msg.clone());
        }
    }
}
