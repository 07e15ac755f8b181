//! The one JSON writer of a sample's field values, from its field table ([`Sample::FIELDS`]):
//! the Zenoh bridge's payloads and the record's MCAP / Foxglove channels are both built on it,
//! so a field reads the same on every wire. Bytes into a `Vec<u8>`, no serde: the recorder
//! encodes a row per period with it.
//!
//! Encoding of a value:
//! - `f64`: a JSON number, written as Rust's shortest round-trip decimal (`Display`: the
//!   digits `trace.csv` has, never an exponent); a non-finite value (NaN: "absent", ±inf) is
//!   `null`.
//! - `u64`: a JSON integer, exact; `u64::MAX`, the samples' "none" (no command this period),
//!   is `null`.
//! - `u32`: a JSON integer, exact (no "none" value).
//! - `[T; N]`: a JSON array of its elements (of the first `max_len` of them), each as above.
//!
//! Which fields an object has, and anything derived from them, is each wire's business.
//!
//! ```
//! use hysteron_base::samples::json::write_object;
//! use hysteron_base::samples::{Sample, TraceRow};
//! let mut row = TraceRow::new();
//! row.seq = 3;
//! let mut out = Vec::new();
//! write_object(&row, &mut out);
//! let text = std::str::from_utf8(&out).unwrap();
//! assert!(text.starts_with(&format!("{{\"layout\":{},\"seq\":3,", TraceRow::LAYOUT_HASH)));
//! assert!(text.contains("\"latency_ns\":null")); // u64::MAX: no command
//! ```

use super::{Field, Sample};
use std::io::Write;

/// A scalar type a field (or an array field's element) has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// `f64`: 8 bytes.
    F64,
    /// `u64`: 8 bytes.
    U64,
    /// `u32`: 4 bytes.
    U32,
}

impl Scalar {
    fn of(ty: &str) -> Option<Scalar> {
        Some(match ty.trim() {
            "f64" => Scalar::F64,
            "u64" => Scalar::U64,
            "u32" => Scalar::U32,
            _ => return None,
        })
    }

    /// Bytes of one value.
    pub const fn size(self) -> usize {
        match self {
            Scalar::F64 | Scalar::U64 => 8,
            Scalar::U32 => 4,
        }
    }
}

/// How a field is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// One value.
    Scalar(Scalar),
    /// `[T; n]`.
    Array(Scalar, usize),
}

/// One field of a sample, ready to write: its name, where its bytes are in the `#[repr(C)]`
/// layout and how they are written. Built once from a [`Field`] (the type is parsed here, not
/// per value).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JsonField {
    /// The field's name, the JSON key.
    pub name: &'static str,
    /// Its type.
    pub kind: Kind,
    /// Byte offset in the sample.
    pub offset: usize,
}

impl JsonField {
    /// The writer of field `f`.
    ///
    /// # Panics
    /// On a field type without a JSON mapping: a programming error in the samples, which the
    /// tests find (every sample's every field is mapped).
    pub fn of(f: &Field) -> JsonField {
        let kind = match Scalar::of(f.ty) {
            Some(s) => Kind::Scalar(s),
            None => {
                // `[T; N]`: N from the field's size (N may be a constant's name).
                let elem =
                    f.ty.strip_prefix('[')
                        .and_then(|t| t.split(';').next())
                        .and_then(Scalar::of);
                match elem {
                    Some(s) => Kind::Array(s, f.size / s.size()),
                    None => panic!(
                        "no JSON mapping for the sample field {} of type `{}`",
                        f.name, f.ty
                    ),
                }
            }
        };
        JsonField {
            name: f.name,
            kind,
            offset: f.offset,
        }
    }

    /// Write this field's value of the sample whose bytes are `b` ([`bytes_of`]); of an array,
    /// only its first `max_len` elements (`usize::MAX`: all).
    ///
    /// # Panics
    /// When `b` is shorter than the field's end: `b` is not the bytes of this field's sample.
    pub fn write_value(&self, b: &[u8], max_len: usize, out: &mut Vec<u8>) {
        match self.kind {
            Kind::Scalar(s) => scalar(out, s, b, self.offset),
            Kind::Array(s, n) => {
                out.push(b'[');
                for i in 0..n.min(max_len) {
                    if i > 0 {
                        out.push(b',');
                    }
                    scalar(out, s, b, self.offset + i * s.size());
                }
                out.push(b']');
            }
        }
    }
}

/// The bytes of a sample. Sound for the samples of [`crate::samples`]: `#[repr(C)]`, `Copy`,
/// and without implicit padding (their layouts spell every hole out as `reserved`, which the
/// samples' tests check), so every byte is initialised.
pub fn bytes_of<T: Sample>(s: &T) -> &[u8] {
    // SAFETY: see above; the slice lives as long as the borrow of `s`.
    unsafe { std::slice::from_raw_parts((s as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

fn scalar(out: &mut Vec<u8>, s: Scalar, b: &[u8], o: usize) {
    match s {
        Scalar::F64 => write_f64(out, f64::from_ne_bytes(word(b, o))),
        Scalar::U64 => write_u64(out, u64::from_ne_bytes(word(b, o))),
        Scalar::U32 => {
            let v = u32::from_ne_bytes(b[o..o + 4].try_into().expect("4 bytes"));
            // Writing into a Vec cannot fail.
            let _ = write!(out, "{v}");
        }
    }
}

fn word(b: &[u8], o: usize) -> [u8; 8] {
    b[o..o + 8].try_into().expect("8 bytes")
}

/// An `f64` value: the shortest decimal that parses back to the same bits, `null` when not
/// finite.
pub fn write_f64(out: &mut Vec<u8>, x: f64) {
    if x.is_finite() {
        // Display never writes an exponent: valid JSON, and the digits trace.csv has.
        let _ = write!(out, "{x}");
    } else {
        out.extend_from_slice(b"null");
    }
}

/// A `u64` value: the integer, `null` for `u64::MAX` ("none").
pub fn write_u64(out: &mut Vec<u8>, v: u64) {
    if v == u64::MAX {
        out.extend_from_slice(b"null");
    } else {
        let _ = write!(out, "{v}");
    }
}

/// The key `"name":` of an object's member, after a comma unless it is the first (`first` is
/// cleared). Names are the samples' Rust identifiers: nothing to escape.
pub fn write_key(out: &mut Vec<u8>, first: &mut bool, name: &str) {
    if !*first {
        out.push(b',');
    }
    *first = false;
    out.push(b'"');
    out.extend_from_slice(name.as_bytes());
    out.extend_from_slice(b"\":");
}

/// `s` as a JSON object of every field in [`Sample::FIELDS`], in layout order, `layout` and
/// `reserved` included, arrays whole; appended to `out`.
pub fn write_object<T: Sample>(s: &T, out: &mut Vec<u8>) {
    let b = bytes_of(s);
    out.push(b'{');
    let mut first = true;
    for f in T::FIELDS {
        let f = JsonField::of(f);
        write_key(out, &mut first, f.name);
        f.write_value(b, usize::MAX, out);
    }
    out.push(b'}');
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::*;
    use serde_json::Value;

    fn parse(out: &[u8]) -> Value {
        serde_json::from_slice(out)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(out)))
    }

    fn object<T: Sample>(s: &T) -> Value {
        let mut out = Vec::new();
        write_object(s, &mut out);
        let v = parse(&out);
        // The only strings are the keys (values are numbers, null or arrays of them), so the
        // text gives the order, whatever map serde_json parses into.
        let text = std::str::from_utf8(&out).unwrap();
        let keys: Vec<&str> = text.split('"').skip(1).step_by(2).collect();
        let names: Vec<&str> = T::FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(
            keys,
            names,
            "{}: every field, in layout order",
            T::TYPE_NAME
        );
        assert_eq!(v.as_object().unwrap().len(), names.len());
        v
    }

    #[test]
    fn every_field_of_every_sample_has_a_mapping() {
        object(&SensorSample::new());
        object(&ActuatorCommand::new());
        object(&ParameterUpdate::new());
        object(&TraceRow::new());
        object(&Control::new(control_kind::START));
        object(&ExternalObservation {
            layout: ExternalObservation::LAYOUT_HASH,
            seq: 1,
            instance: 2,
            flags: 0,
            t: 0.5,
            r: 0.0,
            y: 0.0,
            ydot: 0.0,
            u_measured: f64::NAN,
            applied_v: f64::NAN,
            period_s: 1e-3,
        });
        object(&ExternalAnswer {
            layout: ExternalAnswer::LAYOUT_HASH,
            seq: 1,
            instance: 2,
            flags: answer_flags::HELLO,
            v: 0.0,
            u_d: f64::NAN,
            ym: f64::NAN,
            sigma: f64::NAN,
        });
    }

    #[test]
    fn none_and_non_finite_are_null_integers_exact_numbers_round_trip() {
        let mut r = TraceRow::new();
        r.seq = 42;
        r.t = 0.1 + 0.2;
        r.y = 1.5e-6;
        r.u = f64::INFINITY;
        r.latency_ns = u64::MAX;
        r.compute_ns = u64::MAX - 1;
        r.controller_id = u32::MAX;
        r.flags = 17;
        let v = object(&r);
        assert_eq!(v["layout"], TraceRow::LAYOUT_HASH);
        assert_eq!(v["seq"], 42);
        assert_eq!(v["t"].as_f64(), Some(0.1 + 0.2), "shortest round trip");
        assert_eq!(v["y"], 1.5e-6);
        assert!(v["u_d"].is_null(), "NaN is null");
        assert!(v["u"].is_null(), "inf is null");
        assert!(v["latency_ns"].is_null(), "u64::MAX is none");
        assert_eq!(v["compute_ns"], u64::MAX - 1, "exact");
        assert_eq!(v["controller_id"], u32::MAX, "u32 has no none");
        assert_eq!(v["flags"], 17);
        assert_eq!(v["reserved"], 0);
    }

    #[test]
    fn an_array_is_written_whole_or_cut_to_max_len() {
        let mut p = ParameterUpdate::new();
        p.len = 2;
        p.coefficients[0] = 0.25;
        p.coefficients[1] = -1.0;
        p.coefficients[2] = f64::NAN;
        let v = object(&p);
        let c = v["coefficients"].as_array().unwrap();
        assert_eq!(c.len(), MAX_COEFFICIENTS);
        assert_eq!((c[0].as_f64(), c[1].as_f64()), (Some(0.25), Some(-1.0)));
        assert!(c[2].is_null());
        let f = JsonField::of(
            ParameterUpdate::FIELDS
                .iter()
                .find(|f| f.name == "coefficients")
                .unwrap(),
        );
        assert_eq!(f.kind, Kind::Array(Scalar::F64, MAX_COEFFICIENTS));
        let mut out = Vec::new();
        f.write_value(bytes_of(&p), 2, &mut out);
        assert_eq!(out, b"[0.25,-1]");
        out.clear();
        f.write_value(bytes_of(&p), 0, &mut out);
        assert_eq!(out, b"[]");
    }

    #[test]
    #[should_panic(expected = "no JSON mapping")]
    fn a_field_type_without_a_mapping_is_refused() {
        JsonField::of(&Field {
            name: "x",
            ty: "bool",
            offset: 0,
            size: 1,
        });
    }
}
