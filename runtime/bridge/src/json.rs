//! A sample as a JSON object, from its field table ([`Sample::FIELDS`]): the one description
//! of a sample that the Python module is generated from too, so the wire's field names and
//! order are the Rust struct's. Numbers stay numbers (`u64` exactly, as JSON integers); a
//! non-finite `f64` (NaN: "absent", ±inf) is `null`; an array field is a JSON array of all its
//! elements.

use hysteron_base::samples::{Field, Sample};
use serde_json::{Map, Value};

/// One scalar of type `ty` at `ptr`.
///
/// # Safety
/// `ptr` must point at `size_of(ty)` initialised bytes.
unsafe fn scalar(ty: &str, ptr: *const u8) -> Option<Value> {
    // SAFETY: the caller's contract; every read is unaligned-safe.
    unsafe {
        Some(match ty {
            "u64" => Value::from(std::ptr::read_unaligned(ptr as *const u64)),
            "u32" => Value::from(std::ptr::read_unaligned(ptr as *const u32)),
            "u8" => Value::from(std::ptr::read_unaligned(ptr)),
            "f64" => Value::from(std::ptr::read_unaligned(ptr as *const f64)),
            _ => return None,
        })
    }
}

fn scalar_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "u64" | "f64" => 8,
        "u32" => 4,
        "u8" => 1,
        _ => return None,
    })
}

/// The value of field `f` of `s`.
fn field<T: Sample>(s: &T, f: &Field) -> Value {
    let base = s as *const T as *const u8;
    // The field table is computed by `offset_of!`/`size_of` of the very struct, so the range
    // `offset..offset + size` lies within `s` and holds that field's bytes.
    assert!(f.offset + f.size <= std::mem::size_of::<T>());
    // SAFETY: in bounds (checked above) and within one initialised field.
    let at = unsafe { base.add(f.offset) };
    if let Some(v) = unsafe { scalar(f.ty, at) } {
        return v;
    }
    // `[T; N]`: N from the field's size.
    let inner = f.ty.trim_start_matches('[').trim_end_matches(']');
    let elem = inner.split(';').next().unwrap_or("").trim();
    match scalar_size(elem) {
        Some(size) => Value::Array(
            (0..f.size / size)
                // SAFETY: element k lies within the field.
                .map(|k| unsafe { scalar(elem, at.add(k * size)) }.unwrap_or(Value::Null))
                .collect(),
        ),
        // A field type without a mapping is a programming error, found by the tests.
        None => panic!("no JSON mapping for the sample field type `{}`", f.ty),
    }
}

/// `s` as a JSON object of every field in [`Sample::FIELDS`], in layout order.
pub fn sample<T: Sample>(s: &T) -> Value {
    let mut m = Map::new();
    for f in T::FIELDS {
        m.insert(f.name.to_string(), field(s, f));
    }
    Value::Object(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hysteron_base::samples::{ParameterUpdate, TraceRow, MAX_COEFFICIENTS};

    #[test]
    fn a_trace_row_has_every_field_by_name_with_nan_as_null() {
        let mut r = TraceRow::new();
        r.seq = 42;
        r.y = 1.5e-6;
        r.u_d = f64::NAN;
        r.latency_ns = u64::MAX;
        r.flags = 17;
        let v = sample(&r);
        let o = v.as_object().unwrap();
        let names: Vec<&str> = TraceRow::FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(
            o.keys().map(String::as_str).collect::<Vec<_>>().len(),
            names.len()
        );
        assert_eq!(o["layout"], TraceRow::LAYOUT_HASH);
        assert_eq!(o["seq"], 42);
        assert_eq!(o["y"], 1.5e-6);
        assert!(o["u_d"].is_null());
        assert_eq!(o["latency_ns"], u64::MAX);
        assert_eq!(o["flags"], 17);
    }

    #[test]
    fn a_parameter_update_carries_its_coefficient_array() {
        let mut p = ParameterUpdate::new();
        p.version = 3;
        p.len = 2;
        p.coefficients[0] = 0.25;
        p.coefficients[1] = -1.0;
        let v = sample(&p);
        let c = v["coefficients"].as_array().unwrap();
        assert_eq!(c.len(), MAX_COEFFICIENTS);
        assert_eq!(c[0], 0.25);
        assert_eq!(c[1], -1.0);
        assert_eq!(v["version"], 3);
        assert_eq!(v["len"], 2);
    }
}

#[cfg(test)]
mod doc_tests {
    use hysteron_base::samples::{ParameterUpdate, Sample, TraceRow};

    /// docs/zenoh.md names every field of the samples on the wire, in layout order.
    #[test]
    fn the_wire_doc_lists_every_field_in_order() {
        let doc = include_str!("../../../docs/zenoh.md");
        for (name, fields) in [
            ("Trace row (`TraceRow`)", TraceRow::FIELDS),
            (
                "Parameter update (`ParameterUpdate`)",
                ParameterUpdate::FIELDS,
            ),
        ] {
            let at = doc
                .find(name)
                .unwrap_or_else(|| panic!("{name} not in the doc"));
            let list = &doc[at..];
            let list = &list[list.find(':').unwrap() + 1..list.find("`.").unwrap()];
            let names: Vec<String> = list
                .split(',')
                .map(|s| s.trim().trim_matches('`').trim().to_string())
                .collect();
            let want: Vec<String> = fields.iter().map(|f| f.name.to_string()).collect();
            assert_eq!(names, want, "{name}: docs/zenoh.md is stale");
        }
    }
}
