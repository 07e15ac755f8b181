//! `hysteron schema --python`: the samples as a Python module of `ctypes.Structure`s, for
//! programs that join a group through iceoryx2's own Python package (an external controller,
//! a monitor).
//!
//! Generated from the Rust types ([`Sample::FIELDS`], the layout hashes, the service and event
//! names, the flags), so the two cannot drift apart unnoticed: the repository keeps the output
//! in `examples/python/hysteron_samples.py`, and a test fails when a sample changes and the
//! module was not regenerated. iceoryx2 matches a service by type name, size and alignment:
//! each structure's `type_name()` is the Rust [`Sample::TYPE_NAME`], and its size is checked
//! against the Rust size when the module is imported.
//!
//! ```
//! let module = runtime::schema_cmd::python_module();
//! assert!(module.contains("class SensorSample(ctypes.Structure):"));
//! assert!(module.contains("def type_name() -> str:\n        return \"hysteron::SensorSample\""));
//! ```

use crate::samples::{
    answer_flags, command_flags, observation_flags, sensor_flags, trace_flags, ActuatorCommand,
    Control, ExternalAnswer, ExternalObservation, ParameterUpdate, Sample, SensorSample, TraceRow,
    MAX_COEFFICIENTS, PROTOCOL_VERSION,
};
use anyhow::{bail, Context, Result};
use clap::Args;
use hysteron_base::transport::{events, PREFIX};
use std::fmt::Write;
use std::path::PathBuf;

/// `hysteron schema`.
#[derive(Args, Debug)]
pub struct SchemaArgs {
    /// Write the Python module (ctypes structures, service names, layout checks).
    #[arg(long)]
    pub python: bool,
    /// Where to write it (default: standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: &SchemaArgs) -> Result<()> {
    if !args.python {
        bail!("say which schema to write: `hysteron schema --python [--out FILE]`");
    }
    let text = python_module();
    match &args.out {
        Some(path) => {
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?
        }
        None => print!("{text}"),
    }
    Ok(())
}

/// The ctypes type of one Rust field type (`[T; N]` as `T * N`, N from the field's size).
fn ctype(ty: &str, size: usize) -> String {
    let scalar = |t: &str| match t {
        "u64" => Some(("ctypes.c_uint64", 8)),
        "u32" => Some(("ctypes.c_uint32", 4)),
        "f64" => Some(("ctypes.c_double", 8)),
        "u8" => Some(("ctypes.c_uint8", 1)),
        _ => None,
    };
    if let Some((c, _)) = scalar(ty) {
        return c.to_string();
    }
    let inner = ty.trim_start_matches('[').trim_end_matches(']');
    let elem = inner.split(';').next().unwrap_or("").trim();
    match scalar(elem) {
        Some((c, n)) => format!("{c} * {}", size / n),
        // A sample field of another type is a programming error, found by the module's test.
        None => panic!("no ctypes mapping for the sample field type `{ty}`"),
    }
}

fn structure<T: Sample>(o: &mut String, doc: &str) {
    let name = T::TYPE_NAME.rsplit("::").next().unwrap_or(T::TYPE_NAME);
    let _ = writeln!(o, "\nclass {name}(ctypes.Structure):");
    let _ = writeln!(o, "    \"\"\"{doc}\"\"\"\n");
    let _ = writeln!(o, "    _fields_ = [");
    for f in T::FIELDS {
        let _ = writeln!(o, "        (\"{}\", {}),", f.name, ctype(f.ty, f.size));
    }
    let _ = writeln!(o, "    ]");
    let _ = writeln!(o, "    LAYOUT_HASH = 0x{:016x}", T::LAYOUT_HASH);
    let _ = writeln!(o, "    SIZE = {}", std::mem::size_of::<T>());
    let _ = writeln!(o, "    ALIGNMENT = {}", std::mem::align_of::<T>());
    let _ = writeln!(o, "    SERVICE = \"{}\"", T::SERVICE);
    let offsets: Vec<String> = T::FIELDS
        .iter()
        .map(|f| format!("\"{}\": {}", f.name, f.offset))
        .collect();
    let _ = writeln!(o, "    OFFSETS = {{{}}}", offsets.join(", "));
    let _ = writeln!(o, "\n    @staticmethod\n    def type_name() -> str:");
    let _ = writeln!(o, "        return \"{}\"", T::TYPE_NAME);
    let _ = writeln!(o, "\n    @classmethod\n    def new(cls, **fields):");
    let _ = writeln!(
        o,
        "        \"\"\"A sample with the right layout word and `fields` set.\"\"\""
    );
    let _ = writeln!(o, "        return cls(layout=cls.LAYOUT_HASH, **fields)");
    let _ = writeln!(o, "\n    def layout_ok(self) -> bool:");
    let _ = writeln!(
        o,
        "        \"\"\"True when the writer was built from the same sample layout.\"\"\""
    );
    let _ = writeln!(o, "        return self.layout == self.LAYOUT_HASH");
}

fn flags(o: &mut String, class: &str, doc: &str, values: &[(&str, u32)]) {
    let _ = writeln!(o, "\nclass {class}:\n    \"\"\"{doc}\"\"\"\n");
    for (name, v) in values {
        let _ = writeln!(o, "    {name} = {v}");
    }
}

/// The whole module, deterministic (the repository's copy is compared with it).
pub fn python_module() -> String {
    let mut o = String::new();
    o.push_str(PYTHON_HEADER);
    let _ = writeln!(o, "PROTOCOL_VERSION = {PROTOCOL_VERSION}");
    let _ = writeln!(o, "MAX_COEFFICIENTS = {MAX_COEFFICIENTS}");
    let _ = writeln!(o, "SERVICE_PREFIX = \"{PREFIX}\"");
    structure::<SensorSample>(
        &mut o,
        "Plant → controllers, estimator, monitors: one per period (service `sensor`).",
    );
    structure::<ActuatorCommand>(
        &mut o,
        "Controller → plant: the answer to one SensorSample (service `command`).",
    );
    structure::<ParameterUpdate>(
        &mut o,
        "Estimator → controllers: inverse-filter coefficients (service `parameters`).",
    );
    structure::<TraceRow>(
        &mut o,
        "Plant → recorder: one row of trace.csv per period (service `trace`).",
    );
    structure::<Control>(
        &mut o,
        "Launcher → plant: start and stop (service `control`).",
    );
    structure::<ExternalObservation>(
        &mut o,
        "Controller node → external law: one period's observation (service `external_observation`).",
    );
    structure::<ExternalAnswer>(
        &mut o,
        "External law → controller node: the answer to one observation (service `external_answer`).",
    );
    flags(
        &mut o,
        "SensorFlags",
        "Bits of SensorSample.flags.",
        &[
            ("SAFE_STATE", sensor_flags::SAFE_STATE),
            ("LAST", sensor_flags::LAST),
            ("HANDOVER", sensor_flags::HANDOVER),
        ],
    );
    flags(
        &mut o,
        "CommandFlags",
        "Bits of ActuatorCommand.flags.",
        &[("SHADOW", command_flags::SHADOW)],
    );
    flags(
        &mut o,
        "TraceFlags",
        "Bits of TraceRow.flags.",
        &[
            ("MISSED", trace_flags::MISSED),
            ("SAFE_STATE", trace_flags::SAFE_STATE),
            ("INVALID_COMMAND", trace_flags::INVALID_COMMAND),
            ("OVERRUN", trace_flags::OVERRUN),
            ("LAST", trace_flags::LAST),
            ("PARAMETERS_APPLIED", trace_flags::PARAMETERS_APPLIED),
            ("SKIPPED", trace_flags::SKIPPED),
        ],
    );
    flags(
        &mut o,
        "ObservationFlags",
        "Bits of ExternalObservation.flags.",
        &[
            ("TRACK", observation_flags::TRACK),
            ("LAST", observation_flags::LAST),
        ],
    );
    flags(
        &mut o,
        "AnswerFlags",
        "Bits of ExternalAnswer.flags.",
        &[("HELLO", answer_flags::HELLO)],
    );
    let _ = writeln!(
        o,
        "\nclass Events:\n    \"\"\"Event services of a group (`hysteron/<group>/<name>`).\"\"\"\n"
    );
    for (konst, name) in [
        ("SENSOR", events::SENSOR),
        ("COMMAND", events::COMMAND),
        ("PARAMETERS", events::PARAMETERS),
        ("EXTERNAL_OBSERVATION", events::EXTERNAL_OBSERVATION),
        ("EXTERNAL_ANSWER", events::EXTERNAL_ANSWER),
    ] {
        let _ = writeln!(o, "    {konst} = \"{name}\"");
    }
    o.push_str(PYTHON_FOOTER);
    o
}

const PYTHON_HEADER: &str = r#"# Generated by `hysteron schema --python`. Do not edit: regenerate it after a sample changes
# (`hysteron schema --python --out examples/python/hysteron_samples.py`); a test fails when
# this copy and the Rust samples differ.
"""The samples of a hysteron group as ctypes structures, for iceoryx2's Python package.

Each structure mirrors one `#[repr(C)]` Rust sample field for field; `type_name()` is the
iceoryx2 type name the Rust side declares, so `service_builder(...).publish_subscribe(T)`
opens the same service. `ipc_config()` gives the iceoryx2 config of the calling user's
groups (the root directory and shared-memory prefix hysteron uses).
"""

import ctypes
import os
"#;

const PYTHON_FOOTER: &str = r#"

SAMPLES = [
    SensorSample,
    ActuatorCommand,
    ParameterUpdate,
    TraceRow,
    Control,
    ExternalObservation,
    ExternalAnswer,
]

for _sample in SAMPLES:
    # A mismatch means this module was generated from other Rust samples than the peer's.
    assert ctypes.sizeof(_sample) == _sample.SIZE, _sample.__name__
    assert ctypes.alignment(_sample) == _sample.ALIGNMENT, _sample.__name__
    for _name, _offset in _sample.OFFSETS.items():
        assert getattr(_sample, _name).offset == _offset, (_sample.__name__, _name)


def service_name(group: str, suffix: str) -> str:
    """`hysteron/<group>/<suffix>`: a sample's SERVICE or an Events name."""
    return f"{SERVICE_PREFIX}/{group}/{suffix}"


def _fnv1a32(data: bytes) -> int:
    h = 0x811C9DC5
    for b in data:
        h ^= b
        h = (h * 0x01000193) & 0xFFFFFFFF
    return h


def ipc_location():
    """(root path with a trailing '/', file prefix) of the calling user's groups.

    `/tmp/hysteron-<uid>/iceoryx2/` and `iox2_<uid>_`; with HYSTERON_IPC_ROOT=DIR,
    `DIR/iceoryx2/` and a prefix that also names DIR (as the Rust side computes it).
    """
    uid = os.geteuid()
    env = os.environ.get("HYSTERON_IPC_ROOT", "")
    if env:
        return (
            os.path.join(env, "iceoryx2") + "/",
            f"iox2_{uid}_{_fnv1a32(os.fsencode(env)):08x}_",
        )
    return (f"/tmp/hysteron-{uid}/iceoryx2/", f"iox2_{uid}_")


def ipc_config(iox2):
    """The iceoryx2 config (of the `iceoryx2` module passed in) that reaches the groups."""
    root, prefix = ipc_location()
    config = iox2.config.default()
    config.global_cfg.root_path = iox2.Path.new(root)
    config.global_cfg.prefix = iox2.FileName.new(prefix)
    return config
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_type_of_the_samples_has_a_ctypes_mapping() {
        let m = python_module();
        assert!(
            m.contains("(\"coefficients\", ctypes.c_double * 64),"),
            "{m}"
        );
        assert!(m.contains("(\"seq\", ctypes.c_uint64),"));
        assert!(m.contains("(\"flags\", ctypes.c_uint32),"));
    }

    #[test]
    fn the_module_is_deterministic() {
        assert_eq!(python_module(), python_module());
    }
}
