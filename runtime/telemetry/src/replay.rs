//! Replay: a recorded MCAP file served over the live protocol at its own pace (or `speed`
//! times it), so a viewer shows a finished run as it showed the live one.

use crate::{channel, live, TelemetryError};
use foxglove::{Context, PartialMetadata, RawChannel};
use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One message of a recording.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// Topic.
    pub topic: String,
    /// Log time, ns.
    pub log_time: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

/// A channel of a recording.
#[derive(Debug, Clone)]
pub struct RecordedChannel {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema (JSON Schema text).
    pub schema: Vec<u8>,
}

/// Every message of `path`, in log-time order, and its channels. A file without its summary
/// (a killed launcher's) reads up to its last complete record.
pub fn read(path: &Path) -> Result<(Vec<RecordedChannel>, Vec<Recorded>), TelemetryError> {
    let err = |why: String| TelemetryError::Read {
        path: path.display().to_string(),
        why,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| err(e.to_string()))?;
    let mut channels: Vec<RecordedChannel> = Vec::new();
    let mut out = Vec::new();
    for m in stream {
        let m = match m {
            Ok(m) => m,
            // A truncated tail: keep what came before it.
            Err(mcap::McapError::UnexpectedEof) | Err(mcap::McapError::UnexpectedEoc) => break,
            Err(e) => return Err(err(e.to_string())),
        };
        if !channels.iter().any(|c| c.topic == m.channel.topic) {
            let (schema_name, schema) = m
                .channel
                .schema
                .as_ref()
                .map(|s| (s.name.clone(), s.data.to_vec()))
                .unwrap_or_default();
            channels.push(RecordedChannel {
                topic: m.channel.topic.clone(),
                schema_name,
                schema,
            });
        }
        out.push(Recorded {
            topic: m.channel.topic.clone(),
            log_time: m.log_time,
            data: m.data.into_owned(),
        });
    }
    out.sort_by_key(|m| m.log_time);
    Ok((channels, out))
}

/// Set once a client subscribed to any channel.
#[derive(Default)]
struct Subscribed(AtomicBool);

impl foxglove::websocket::ServerListener for Subscribed {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        _channel: foxglove::websocket::ChannelView,
    ) {
        self.0.store(true, Ordering::Release);
    }
}

/// What a replay did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplayStats {
    /// Messages served.
    pub messages: u64,
}

/// Serve `path` on `addr` at `speed` times its recorded pace; `ready` is told the bound
/// address before the first message, `wait_for_client` holds the first message until a
/// client has subscribed (so a viewer sees the run from its start), `stop` is polled between
/// messages.
pub fn serve(
    path: &Path,
    addr: &str,
    speed: f64,
    wait_for_client: bool,
    ready: impl FnOnce(std::net::SocketAddr),
    stop: impl Fn() -> bool,
) -> Result<ReplayStats, TelemetryError> {
    let (chans, messages) = read(path)?;
    let ctx = Context::new();
    let mut by_topic: HashMap<String, Arc<RawChannel>> = HashMap::new();
    for c in &chans {
        let schema: serde_json::Value =
            serde_json::from_slice(&c.schema).unwrap_or(serde_json::Value::Null);
        by_topic.insert(
            c.topic.clone(),
            channel(&ctx, &c.topic, &c.schema_name, schema)?,
        );
    }
    let subscribed = Arc::new(Subscribed::default());
    let (server, bound) = live::serve(&ctx, addr, Some(subscribed.clone()))?;
    ready(bound);
    while wait_for_client && !subscribed.0.load(Ordering::Acquire) {
        if stop() {
            return Ok(ReplayStats { messages: 0 });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // A viewer subscribes to its panels' channels one after another: give the rest a moment.
    if wait_for_client {
        std::thread::sleep(Duration::from_millis(300));
    }
    let speed = if speed > 0.0 { speed } else { 1.0 };
    let t0 = messages.first().map_or(0, |m| m.log_time);
    let start = Instant::now();
    let mut served = 0u64;
    for m in &messages {
        if stop() {
            break;
        }
        let due = Duration::from_secs_f64((m.log_time - t0) as f64 / 1e9 / speed);
        let now = start.elapsed();
        if due > now {
            std::thread::sleep(due - now);
        }
        if let Some(ch) = by_topic.get(&m.topic) {
            ch.log_with_meta(&m.data, PartialMetadata::with_log_time(m.log_time));
            served += 1;
        }
    }
    // Let the server send what it queued before it closes.
    std::thread::sleep(Duration::from_millis(300));
    server.stop().wait_blocking();
    Ok(ReplayStats { messages: served })
}
