//! The live view: a Foxglove WebSocket server (the Foxglove SDK's own) on a
//! [`Context`] that a [`crate::Recording`] logs into
//! ([`crate::Recording::live`]), so Foxglove shows the session as it runs,
//! on the channels and schemas the recordings use.
//!
//! The server runs on its own threads (the SDK's tokio runtime). A
//! viewer's messages wait in a queue of [`BACKLOG`] messages; a viewer that
//! reads too slowly loses the oldest, so logging never waits for it and
//! its queue never grows past the bound. The protocol has no
//! authentication: the binaries bind it to loopback unless asked otherwise.

use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

/// Messages queued per viewer before the oldest are dropped.
pub const BACKLOG: usize = 256;

/// Where the station and the vehicle serve by default.
pub const VEHICLE_DEFAULT: &str = "127.0.0.1:8765";
/// The station's default (beside a vehicle on the same machine).
pub const STATION_DEFAULT: &str = "127.0.0.1:8766";

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
#[error("--foxglove {addr}: {message}")]
pub struct LiveError {
    addr: SocketAddr,
    message: String,
}

/// A running live view.
pub struct LiveServer {
    context: Arc<Context>,
    handle: WebSocketServerHandle,
    addr: SocketAddr,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl LiveServer {
    /// Serves at `addr` as `name` (what Foxglove shows). Start it before
    /// the caller takes a real-time policy: its threads must not inherit it.
    pub fn serve(addr: SocketAddr, name: &str) -> Result<Self, LiveError> {
        if !addr.ip().is_loopback() {
            tracing::warn!(
                "live view on {addr}: Foxglove's protocol has no authentication, anyone who \
                 reaches this address sees the session"
            );
        }
        let context = Context::new();
        let handle = WebSocketServer::new()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .context(&context)
            .message_backlog_size(BACKLOG)
            .start_blocking()
            .map_err(|e| LiveError {
                addr,
                message: e.to_string(),
            })?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        tracing::info!("live view: Foxglove can open ws://{addr}");
        Ok(Self {
            context,
            handle,
            addr,
        })
    }

    /// The context to log into.
    pub fn context(&self) -> Arc<Context> {
        self.context.clone()
    }

    /// Stops serving; viewers are disconnected.
    pub fn stop(self) {
        drop(self.handle.stop());
    }
}
