//! The record's channels: topic, JSON Schema and JSON encoding of each stream, generated from
//! the samples' field tables ([`Sample::FIELDS`]) so a field added to a sample reaches the
//! MCAP file and the live view without a second list to keep in step.
//!
//! Encoding rules (the schemas say the same). A field's value is written by the samples' one
//! JSON writer ([`hysteron_base::samples::json`]), which the Zenoh bridge uses too:
//! - `f64` fields are JSON numbers, written as Rust's shortest round-trip decimal (the digits
//!   `trace.csv` has); a non-finite value is `null`.
//! - `u64`/`u32` fields are JSON integers; `u64::MAX`, the samples' "none" (no command this
//!   period), is `null`.
//! - the parameter channel's `coefficients` has only the first `len` elements.
//! - `layout` and `reserved` words are left out: they describe the shared-memory sample, not
//!   the signal.
//! - Lockstep leaves the wall-clock fields (`latency_ns`, `compute_ns`, `wake_late_ns`) `null`,
//!   as `trace.csv` leaves their columns empty, so one config's lockstep MCAP rows are the same
//!   in every run.
//! - Derived fields a viewer plots directly come after the sample's own: see
//!   [`TRACE_DERIVED`].

use hysteron_base::samples::json::{bytes_of, write_f64, write_key, JsonField, Kind, Scalar};
use hysteron_base::samples::{trace_flags, Field, ParameterUpdate, Sample, TraceRow};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::io::Write;

/// Topic of the trace rows (one message per period).
pub const TRACE_TOPIC: &str = "/hysteron/trace";
/// Rates of the live view's thinned trace channels, Hz: a viewer asks for a rate by
/// subscribing to `/hysteron/trace/<rate>Hz` (the protocol's subscribe has no rate of its own).
/// Only rates below the loop's are offered; a thinned channel carries every row whose `seq` is
/// a multiple of loop rate / its rate, so all viewers at one rate see the same rows.
pub const LIVE_TRACE_RATES_HZ: &[f64] = &[100.0, 10.0];

/// Topic of the live view's trace thinned to `rate_hz`.
pub fn thinned_trace_topic(rate_hz: f64) -> String {
    format!("{TRACE_TOPIC}/{rate_hz}Hz")
}

/// Topic of the estimator's parameter updates.
pub const PARAMETERS_TOPIC: &str = "/hysteron/parameters";
/// Topic of the run's events (restarts, swaps).
pub const EVENTS_TOPIC: &str = "/hysteron/events";
/// Topic of the sample → command latency histogram (realtime; one message per plant second).
pub const LATENCY_TOPIC: &str = "/hysteron/latency_histogram";

/// Message encoding of every channel (MCAP's and the Foxglove protocol's well-known name).
pub const ENCODING: &str = "json";
/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// Fields of the trace channel that are computed from a row, after the row's own fields.
pub const TRACE_DERIVED: &[(&str, &str)] = &[
    (
        "missed",
        "boolean: the MISSED flag (no valid command in time)",
    ),
    ("safe_state", "boolean: the SAFE_STATE flag"),
    ("tracking_error", "number: y − ym"),
    (
        "inversion_error",
        "number: u − u_d (the inverse filter's error)",
    ),
    (
        "latency_us",
        "number: latency_ns in µs (null: none, or lockstep)",
    ),
];

/// Wall-clock fields of a trace row: `null` in lockstep.
pub const WALL_CLOCK_FIELDS: &[&str] = &["latency_ns", "compute_ns", "wake_late_ns"];

/// Bucket width of the latency histogram, µs.
pub const LATENCY_BUCKET_US: f64 = 10.0;
/// Buckets of the latency histogram; the last one also holds every longer latency.
pub const LATENCY_BUCKETS: usize = 100;

/// The channel's fields of a sample: every field but `layout` and `reserved`.
fn slots(fields: &'static [Field]) -> Vec<JsonField> {
    fields
        .iter()
        .filter(|f| f.name != "layout" && f.name != "reserved")
        .map(JsonField::of)
        .collect()
}

fn schema_of(slot: &JsonField) -> Value {
    let scalar = |s: Scalar| match s {
        Scalar::F64 => json!({"type": ["number", "null"]}),
        Scalar::U64 | Scalar::U32 => json!({"type": ["integer", "null"]}),
    };
    match slot.kind {
        Kind::Scalar(s) => scalar(s),
        Kind::Array(s, _) => json!({"type": "array", "items": scalar(s)}),
    }
}

/// The trace channel's encoder.
#[derive(Debug, Clone)]
pub struct TraceCodec {
    slots: Vec<JsonField>,
    lockstep: bool,
}

impl TraceCodec {
    /// `lockstep`: write the wall-clock fields as `null`.
    pub fn new(lockstep: bool) -> Self {
        TraceCodec {
            slots: slots(TraceRow::FIELDS),
            lockstep,
        }
    }

    /// Schema name (the sample's type name).
    pub fn schema_name() -> &'static str {
        TraceRow::TYPE_NAME
    }

    /// The JSON Schema of a trace message.
    pub fn schema() -> Value {
        let mut props = serde_json::Map::new();
        for s in slots(TraceRow::FIELDS) {
            props.insert(s.name.into(), schema_of(&s));
        }
        for (name, what) in TRACE_DERIVED {
            let ty = if what.starts_with("boolean") {
                json!("boolean")
            } else {
                json!(["number", "null"])
            };
            props.insert((*name).into(), json!({"type": ty, "description": what}));
        }
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": TraceRow::TYPE_NAME,
            "description": "One period of the plant: the trace row the plant publishes, as trace.csv has it; log time = plant time t",
            "type": "object",
            "properties": props,
        })
    }

    /// Encode `row` into `out` (cleared first).
    pub fn encode(&self, row: &TraceRow, out: &mut Vec<u8>) {
        out.clear();
        let b = bytes_of(row);
        out.push(b'{');
        let mut first = true;
        for s in &self.slots {
            write_key(out, &mut first, s.name);
            if self.lockstep && WALL_CLOCK_FIELDS.contains(&s.name) {
                out.extend_from_slice(b"null");
            } else {
                s.write_value(b, usize::MAX, out);
            }
        }
        let _ = write!(
            out,
            ",\"missed\":{},\"safe_state\":{}",
            row.has(trace_flags::MISSED),
            row.has(trace_flags::SAFE_STATE)
        );
        write_key(out, &mut first, "tracking_error");
        write_f64(out, row.y - row.ym);
        write_key(out, &mut first, "inversion_error");
        write_f64(out, row.u - row.u_d);
        write_key(out, &mut first, "latency_us");
        if self.lockstep || row.latency_ns == u64::MAX {
            out.extend_from_slice(b"null");
        } else {
            write_f64(out, row.latency_ns as f64 / 1e3);
        }
        out.push(b'}');
    }
}

/// The parameter channel's encoder: the update's fields, `coefficients` cut to `len`.
#[derive(Debug, Clone)]
pub struct ParameterCodec {
    slots: Vec<JsonField>,
}

impl Default for ParameterCodec {
    fn default() -> Self {
        ParameterCodec {
            slots: slots(ParameterUpdate::FIELDS),
        }
    }
}

impl ParameterCodec {
    /// Schema name (the sample's type name).
    pub fn schema_name() -> &'static str {
        ParameterUpdate::TYPE_NAME
    }

    /// The JSON Schema of a parameter message.
    pub fn schema() -> Value {
        let mut props = serde_json::Map::new();
        for s in slots(ParameterUpdate::FIELDS) {
            props.insert(s.name.into(), schema_of(&s));
        }
        props.insert(
            "ack_only".into(),
            json!({"type": "boolean", "description": "no new coefficients: a heartbeat"}),
        );
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": ParameterUpdate::TYPE_NAME,
            "description": "An estimator update (Galerkin coefficients, eq. (6.8)), only the first len coefficients; log time = plant time of effective_seq",
            "type": "object",
            "properties": props,
        })
    }

    /// Encode `p` into `out` (cleared first).
    pub fn encode(&self, p: &ParameterUpdate, out: &mut Vec<u8>) {
        out.clear();
        let b = bytes_of(p);
        let len = (p.len as usize).min(hysteron_base::samples::MAX_COEFFICIENTS);
        out.push(b'{');
        let mut first = true;
        for s in &self.slots {
            write_key(out, &mut first, s.name);
            s.write_value(b, len, out);
        }
        let ack = p.flags & hysteron_base::samples::parameter_flags::ACK_ONLY != 0;
        let _ = write!(out, ",\"ack_only\":{ack}");
        out.push(b'}');
    }
}

/// A run event: a node restart or a controller swap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// `restart` | `swap`.
    pub kind: String,
    /// The sequence it happened at (the recorder's position for a restart, the first period
    /// the new controller drove for a swap).
    pub at_seq: u64,
    /// `at_seq` in plant time, s.
    pub at_s: f64,
    /// One line for a viewer's log.
    pub text: String,
    /// The record as summary.json has it.
    pub detail: Value,
}

impl Event {
    /// The JSON Schema of an event message.
    pub fn schema() -> Value {
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "hysteron::Event",
            "description": "A restart or a swap, as summary.json records it; log time = plant time at_s",
            "type": "object",
            "properties": {
                "kind": {"type": "string", "enum": ["restart", "swap"]},
                "at_seq": {"type": "integer"},
                "at_s": {"type": "number"},
                "text": {"type": "string"},
                "detail": {"type": "object"}
            },
            "required": ["kind", "at_seq", "at_s", "text", "detail"]
        })
    }
}

/// The latency histogram a viewer plots by index: counts of `LATENCY_BUCKET_US`-wide buckets
/// from 0, over the run so far.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    total: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            counts: vec![0; LATENCY_BUCKETS],
            total: 0,
        }
    }
}

impl LatencyHistogram {
    /// Count one row's latency (none: nothing).
    pub fn push(&mut self, row: &TraceRow) {
        if row.latency_ns == u64::MAX {
            return;
        }
        let b = ((row.latency_ns as f64 / 1e3) / LATENCY_BUCKET_US) as usize;
        self.counts[b.min(LATENCY_BUCKETS - 1)] += 1;
        self.total += 1;
    }

    /// Latencies counted.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// The JSON Schema of a histogram message.
    pub fn schema() -> Value {
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "hysteron::LatencyHistogram",
            "description": "Sample → command latency at the plant over the run so far: counts[i] holds latencies in [i·bucket_us, (i+1)·bucket_us), the last bucket every longer one",
            "type": "object",
            "properties": {
                "bucket_us": {"type": "number"},
                "total": {"type": "integer"},
                "counts": {"type": "array", "items": {"type": "integer"}}
            }
        })
    }

    /// Encode into `out` (cleared first).
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        let _ = write!(
            out,
            "{{\"bucket_us\":{LATENCY_BUCKET_US},\"total\":{},\"counts\":[",
            self.total
        );
        for (i, c) in self.counts.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            let _ = write!(out, "{c}");
        }
        out.extend_from_slice(b"]}");
    }
}

/// Plant time `t` (s) as a log time, ns.
pub fn log_time(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_encodes_as_json_that_its_schema_names() {
        let mut row = TraceRow::new();
        row.seq = 7;
        row.t = 0.007;
        row.y = 1.25e-6;
        row.ym = 1e-6;
        row.latency_ns = 12_500;
        row.flags = trace_flags::MISSED;
        let mut out = Vec::new();
        TraceCodec::new(false).encode(&row, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["t"], 0.007);
        assert_eq!(v["y"], 1.25e-6);
        assert!(v["u_d"].is_null(), "NaN is null");
        assert!(v["compute_ns"].is_null(), "u64::MAX is null");
        assert_eq!(v["latency_us"], 12.5);
        assert_eq!(v["missed"], true);
        assert!(v.get("layout").is_none() && v.get("reserved").is_none());
        let schema = TraceCodec::schema();
        for k in v.as_object().unwrap().keys() {
            assert!(
                schema["properties"].get(k).is_some(),
                "{k} not in the schema"
            );
        }
        TraceCodec::new(true).encode(&row, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert!(v["latency_ns"].is_null() && v["latency_us"].is_null());
        assert!(v["wake_late_ns"].is_null());
    }

    #[test]
    fn an_update_carries_only_its_len_coefficients() {
        let mut p = ParameterUpdate::new();
        p.len = 3;
        p.version = 2;
        p.flags = 0;
        p.coefficients[..3].copy_from_slice(&[1.0, 2.5, -3.0]);
        let mut out = Vec::new();
        ParameterCodec::default().encode(&p, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        // 1.0 is written `1`, as trace.csv writes it: equal as a number.
        let c: Vec<f64> = serde_json::from_value(v["coefficients"].clone()).unwrap();
        assert_eq!(c, [1.0, 2.5, -3.0]);
        assert_eq!(v["version"], 2);
        assert_eq!(v["ack_only"], false);
    }

    #[test]
    fn the_histogram_counts_by_bucket() {
        let mut h = LatencyHistogram::default();
        for ns in [5_000, 15_000, 15_500, 10_000_000, u64::MAX] {
            let mut r = TraceRow::new();
            r.latency_ns = ns;
            h.push(&r);
        }
        let mut out = Vec::new();
        h.encode(&mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["total"], 4);
        assert_eq!(v["counts"][0], 1);
        assert_eq!(v["counts"][1], 2);
        assert_eq!(v["counts"][LATENCY_BUCKETS - 1], 1);
    }

    /// The layout in the repository plots only fields the channels have.
    #[test]
    fn the_foxglove_layout_names_only_fields_of_the_channels() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/foxglove/hysteron.json"
        );
        let layout: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let schemas = [
            (TRACE_TOPIC, TraceCodec::schema()),
            (PARAMETERS_TOPIC, ParameterCodec::schema()),
            (LATENCY_TOPIC, LatencyHistogram::schema()),
            (EVENTS_TOPIC, Event::schema()),
        ];
        let mut seen = 0;
        for panel in layout["configById"].as_object().unwrap().values() {
            let paths = panel["paths"]
                .as_array()
                .map(|ps| ps.iter().map(|p| p["value"].as_str().unwrap()).collect())
                .unwrap_or_else(|| vec![panel["topicPath"].as_str().unwrap()]);
            for p in paths {
                let (topic, field) = match p.split_once('.') {
                    Some((t, f)) => (t, Some(f.split('[').next().unwrap())),
                    None => (p, None),
                };
                let (_, schema) = schemas
                    .iter()
                    .find(|(t, _)| *t == topic)
                    .unwrap_or_else(|| panic!("{p}: no channel {topic}"));
                if let Some(f) = field {
                    assert!(schema["properties"].get(f).is_some(), "{p}: no field {f}");
                }
                seen += 1;
            }
        }
        assert!(seen >= 8, "{seen} paths");
    }
}
