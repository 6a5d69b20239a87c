//! What the server asks of whoever computes (the daemon's pipeline thread, a test's fake): a
//! [`Publisher`] to broadcast through, and [`CommandRequest`]s to answer. The server owns these
//! seams; the daemon implements them.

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
