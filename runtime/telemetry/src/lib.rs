//! The record of a run in the formats the robotics tools share: an MCAP file beside
//! `trace.csv`, and the same channels served live over the Foxglove WebSocket protocol
//! (foxglove.websocket.v1), both through the official Foxglove SDK.
//!
//! Who uses it: the launcher's recorder (one [`McapFile`] and at most one [`Live`] feed per
//! run, each on a thread of its own, fed over a bounded channel), `hysteron replay` and
//! `hysteron export`. No node links it: the SDK brings tokio, which has no place in a process
//! on the periodic path.
//!
//! What a killed launcher leaves: MCAP chunks are self-contained and written whole; the
//! summary section, the footer and the closing magic come only with [`McapFile::finish`]. The
//! writer closes a chunk at least once per second of plant time and once per second of wall
//! time, so a truncated file holds every row up to at most about a second before the kill, and
//! a streaming reader (which reads record by record and needs no footer) reads it up to the
//! last complete chunk.

pub mod channels;
mod live;
mod mcap_file;
pub mod replay;

pub use channels::Event;
pub use live::{Live, LiveStats, DEFAULT_LIVE_ADDR};
pub use mcap_file::{McapFile, McapStats, MCAP_FILE};

use channels::{LatencyHistogram, ParameterCodec, TraceCodec};
use foxglove::{Context, PartialMetadata, RawChannel, Schema};
use hysteron_base::samples::{ParameterUpdate, TraceRow};
use std::sync::Arc;

/// What can go wrong writing or serving a record.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The Foxglove SDK refused (a channel, the writer, the server).
    #[error("{what}: {source}")]
    Foxglove {
        /// What was being done.
        what: String,
        /// The SDK's error.
        source: foxglove::FoxgloveError,
    },
    /// The live address is not `HOST:PORT`.
    #[error("live address {0:?} is not HOST:PORT (e.g. 127.0.0.1:8765)")]
    Address(String),
    /// An MCAP file could not be read.
    #[error("{path}: {why}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        why: String,
    },
    /// A writer thread ended before its input did (its error was reported by `finish`).
    #[error("the {0} writer has stopped")]
    Stopped(&'static str),
}

fn fox(what: &str) -> impl FnOnce(foxglove::FoxgloveError) -> TelemetryError + '_ {
    move |source| TelemetryError::Foxglove {
        what: what.to_string(),
        source,
    }
}

/// One message of the record, as the recorder fans it out.
#[derive(Debug, Clone)]
pub enum Record {
    /// A trace row (one per period).
    Row(TraceRow),
    /// An estimator update.
    Update(Box<ParameterUpdate>),
    /// A restart or a swap.
    Event(Event),
}

/// How the channels encode a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunShape {
    /// Lockstep: no wall-clock fields, no latency histogram.
    pub lockstep: bool,
}

/// The channels of one context and the encoders behind them: what the MCAP thread, the live
/// thread and replay each own one of.
pub(crate) struct Publisher {
    trace: Arc<RawChannel>,
    params: Arc<RawChannel>,
    events: Arc<RawChannel>,
    latency: Arc<RawChannel>,
    /// The live view's thinned trace channels and the row interval of each (none in a file).
    thinned: Vec<(Arc<RawChannel>, u64)>,
    trace_codec: TraceCodec,
    param_codec: ParameterCodec,
    histogram: LatencyHistogram,
    lockstep: bool,
    /// The plant second whose histogram was last published.
    histogram_second: u64,
    buf: Vec<u8>,
}

pub(crate) fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema_name: &str,
    schema: serde_json::Value,
) -> Result<Arc<RawChannel>, TelemetryError> {
    ctx.channel_builder(topic)
        .message_encoding(channels::ENCODING)
        .schema(Schema::new(
            schema_name,
            channels::SCHEMA_ENCODING,
            serde_json::to_vec(&schema).expect("a schema serialises"),
        ))
        .build_raw()
        .map_err(fox(topic))
}

impl Publisher {
    pub(crate) fn new(ctx: &Arc<Context>, shape: RunShape) -> Result<Self, TelemetryError> {
        Ok(Publisher {
            trace: channel(
                ctx,
                channels::TRACE_TOPIC,
                TraceCodec::schema_name(),
                TraceCodec::schema(),
            )?,
            params: channel(
                ctx,
                channels::PARAMETERS_TOPIC,
                ParameterCodec::schema_name(),
                ParameterCodec::schema(),
            )?,
            events: channel(
                ctx,
                channels::EVENTS_TOPIC,
                "hysteron::Event",
                Event::schema(),
            )?,
            latency: channel(
                ctx,
                channels::LATENCY_TOPIC,
                "hysteron::LatencyHistogram",
                LatencyHistogram::schema(),
            )?,
            thinned: Vec::new(),
            trace_codec: TraceCodec::new(shape.lockstep),
            param_codec: ParameterCodec::default(),
            histogram: LatencyHistogram::default(),
            lockstep: shape.lockstep,
            histogram_second: 0,
            buf: Vec::with_capacity(1024),
        })
    }

    /// Add the thinned trace channels of [`channels::LIVE_TRACE_RATES_HZ`] below `loop_rate_hz`.
    pub(crate) fn with_thinned_trace(
        mut self,
        ctx: &Arc<Context>,
        loop_rate_hz: f64,
    ) -> Result<Self, TelemetryError> {
        for &rate in channels::LIVE_TRACE_RATES_HZ {
            let every = (loop_rate_hz / rate).round() as u64;
            if every >= 2 {
                let ch = channel(
                    ctx,
                    &channels::thinned_trace_topic(rate),
                    TraceCodec::schema_name(),
                    TraceCodec::schema(),
                )?;
                self.thinned.push((ch, every));
            }
        }
        Ok(self)
    }

    /// Encode and log one record at its plant time; `rate_hz` places a parameter update at
    /// the plant time of its effective sequence.
    pub(crate) fn log(&mut self, r: &Record, rate_hz: f64) {
        match r {
            Record::Row(row) => {
                self.trace_codec.encode(row, &mut self.buf);
                let t = channels::log_time(row.t);
                self.trace
                    .log_with_meta(&self.buf, PartialMetadata::with_log_time(t));
                for (ch, every) in &self.thinned {
                    if row.seq % every == 0 {
                        ch.log_with_meta(&self.buf, PartialMetadata::with_log_time(t));
                    }
                }
                if !self.lockstep {
                    self.histogram.push(row);
                    let second = t / 1_000_000_000;
                    if second > self.histogram_second && self.histogram.total() > 0 {
                        self.histogram_second = second;
                        self.histogram.encode(&mut self.buf);
                        self.latency
                            .log_with_meta(&self.buf, PartialMetadata::with_log_time(t));
                    }
                }
            }
            Record::Update(p) => {
                self.param_codec.encode(p, &mut self.buf);
                let t = channels::log_time(p.effective_seq as f64 / rate_hz);
                self.params
                    .log_with_meta(&self.buf, PartialMetadata::with_log_time(t));
            }
            Record::Event(e) => {
                let bytes = serde_json::to_vec(e).expect("an event serialises");
                self.events.log_with_meta(
                    &bytes,
                    PartialMetadata::with_log_time(channels::log_time(e.at_s)),
                );
            }
        }
    }
}
