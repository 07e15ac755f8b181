//! A sample as a JSON object, from its field table ([`Sample::FIELDS`]): the one description
//! of a sample that the Python module is generated from too, so the wire's field names and
//! order are the Rust struct's. Every field, `layout` and `reserved` included, arrays whole;
//! each value is written by the samples' one JSON writer ([`hysteron_base::samples::json`]),
//! the record's MCAP channels' too, so a value reads the same on both wires: numbers stay
//! numbers (`u64` exactly, as JSON integers), `u64::MAX` (the samples' "none", e.g. no command
//! this period) is `null`, a non-finite `f64` (NaN: "absent", ±inf) is `null`.

use hysteron_base::samples::{json, Sample};

/// `s` as a JSON object of every field in [`Sample::FIELDS`], in layout order.
pub fn sample<T: Sample>(s: &T) -> String {
    let mut out = Vec::with_capacity(64 + 24 * T::FIELDS.len());
    json::write_object(s, &mut out);
    // The writer emits ASCII only (field names are Rust identifiers, values numbers or null).
    String::from_utf8(out).expect("the sample JSON writer emits ASCII")
}

#[cfg(test)]
mod tests {
    use super::*;
    use hysteron_base::samples::{ParameterUpdate, TraceRow, MAX_COEFFICIENTS};
    use serde_json::Value;

    fn parse(s: &str) -> Value {
        serde_json::from_str(s).unwrap_or_else(|e| panic!("{e}: {s}"))
    }

    #[test]
    fn a_trace_row_has_every_field_by_name_with_nan_and_none_as_null() {
        let mut r = TraceRow::new();
        r.seq = 42;
        r.y = 1.5e-6;
        r.u_d = f64::NAN;
        r.latency_ns = u64::MAX;
        r.flags = 17;
        r.compute_ns = 250;
        let text = sample(&r);
        let v = parse(&text);
        let o = v.as_object().unwrap();
        let names: Vec<&str> = TraceRow::FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(o.len(), names.len());
        // In layout order: the keys are the text's only strings.
        let keys: Vec<&str> = text.split('"').skip(1).step_by(2).collect();
        assert_eq!(keys, names);
        assert_eq!(o["layout"], TraceRow::LAYOUT_HASH);
        assert_eq!(o["seq"], 42);
        assert_eq!(o["y"], 1.5e-6);
        assert!(o["u_d"].is_null());
        assert!(o["latency_ns"].is_null(), "u64::MAX: no command");
        assert_eq!(o["compute_ns"], 250);
        assert_eq!(o["flags"], 17);
    }

    #[test]
    fn a_parameter_update_carries_its_coefficient_array() {
        let mut p = ParameterUpdate::new();
        p.version = 3;
        p.len = 2;
        p.coefficients[0] = 0.25;
        p.coefficients[1] = -1.0;
        let v = parse(&sample(&p));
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
