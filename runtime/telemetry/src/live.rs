//! The live view: the record's channels served over the Foxglove WebSocket protocol by the
//! SDK's server, fed by a thread of its own.
//!
//! Rates: every trace row goes out on `/hysteron/trace`, and the same rows thinned to each of
//! [`crate::channels::LIVE_TRACE_RATES_HZ`] on `/hysteron/trace/<rate>Hz`, so a viewer that
//! cannot take the loop's rate subscribes to the rate it can.
//!
//! Never back-pressures the recorder: [`Live::offer`] is a `try_send` on a bounded channel (a
//! full one drops the record and counts it). Per client, the SDK's server queues at most
//! `BACKLOG` messages and drops the oldest beyond that, so a slow client sees a thinned
//! stream while the others, and the file writers, see every row.

use crate::{fox, Publisher, Record, RunShape, TelemetryError};
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Where `--live` serves without an address.
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";

/// Records between the recorder and the live thread: 4 s at 1 kHz.
const CAPACITY: usize = 4096;

/// Messages the server queues per client before it drops that client's oldest.
const BACKLOG: usize = 4096;

/// What the live feed did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LiveStats {
    /// Records handed to the server.
    pub sent: u64,
    /// Records dropped because the live thread was behind (the files have them).
    pub dropped: u64,
}

/// A running live server and the thread that feeds it.
pub struct Live {
    tx: Option<Sender<Record>>,
    join: Option<JoinHandle<u64>>,
    dropped: AtomicU64,
    addr: SocketAddr,
    server: Option<WebSocketServerHandle>,
}

/// Split `HOST:PORT` (port 0: any free port).
pub(crate) fn parse_addr(addr: &str) -> Result<(String, u16), TelemetryError> {
    let bad = || TelemetryError::Address(addr.to_string());
    let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
    let port: u16 = port.parse().map_err(|_| bad())?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad());
    }
    Ok((host.to_string(), port))
}

/// Start the SDK's server on `addr` for the channels of `ctx`; returns it and the bound
/// address (the real port when `addr` asked for port 0).
pub(crate) fn serve(
    ctx: &Arc<Context>,
    addr: &str,
    listener: Option<Arc<dyn foxglove::websocket::ServerListener>>,
) -> Result<(WebSocketServerHandle, SocketAddr), TelemetryError> {
    let (host, port) = parse_addr(addr)?;
    let mut server = WebSocketServer::new();
    if let Some(l) = listener {
        server = server.listener(l);
    }
    let server = server
        .context(ctx)
        .name("hysteron")
        .bind(host.clone(), port)
        .message_backlog_size(BACKLOG)
        .start_blocking()
        .map_err(fox(&format!("live server on {addr}")))?;
    // A host name (not an address) is shown as the loopback address it binds here.
    let ip = host
        .parse::<std::net::IpAddr>()
        .unwrap_or(std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST));
    let bound = SocketAddr::new(ip, server.port());
    Ok((server, bound))
}

impl Live {
    /// Serve the record's channels on `addr` (`HOST:PORT`).
    pub fn start(addr: &str, shape: RunShape, rate_hz: f64) -> Result<Live, TelemetryError> {
        let ctx = Context::new();
        let mut publisher = Publisher::new(&ctx, shape)?.with_thinned_trace(&ctx, rate_hz)?;
        let (server, bound) = serve(&ctx, addr, None)?;
        let (tx, rx): (Sender<Record>, Receiver<Record>) = bounded(CAPACITY);
        let join = std::thread::Builder::new()
            .name("live".into())
            .spawn(move || {
                let mut sent = 0u64;
                for r in rx {
                    publisher.log(&r, rate_hz);
                    sent += 1;
                }
                drop(ctx);
                sent
            })
            .map_err(|source| TelemetryError::Io {
                path: "live thread".into(),
                source,
            })?;
        Ok(Live {
            tx: Some(tx),
            join: Some(join),
            dropped: AtomicU64::new(0),
            addr: bound,
            server: Some(server),
        })
    }

    /// The address served (with the real port).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL a client opens.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Hand one record to the live thread without waiting: false (and counted) when it is
    /// behind and the record was dropped.
    pub fn offer(&self, r: Record) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(r) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Stop feeding, stop the server; returns what was sent and dropped.
    pub fn finish(mut self) -> LiveStats {
        self.shutdown()
    }

    fn shutdown(&mut self) -> LiveStats {
        self.tx.take();
        let sent = self.join.take().map_or(0, |j| j.join().unwrap_or(0));
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
        LiveStats {
            sent,
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_host_and_port() {
        assert_eq!(
            parse_addr("127.0.0.1:8765").unwrap(),
            ("127.0.0.1".into(), 8765)
        );
        assert_eq!(parse_addr("[::1]:0").unwrap(), ("::1".into(), 0));
        for bad in ["127.0.0.1", ":80", "host:port", "h:70000"] {
            assert!(parse_addr(bad).is_err(), "{bad}");
        }
    }
}
