//! Fixed-layout samples exchanged over iceoryx2 shared memory.
//!
//! Every sample is `#[repr(C)]`, self-contained (no pointers, no heap) and starts with a
//! `layout` word: a hash of the struct's field list, size and alignment, computed at compile
//! time. A receiver compares it with its own [`Sample::LAYOUT_HASH`] (and the launcher stores it
//! as a service attribute that every opener must match), so a node built from another version
//! of this file fails with a clear error instead of reading garbage.
//!
//! ```
//! use hysteron_base::samples::{Sample, SensorSample};
//! let s = SensorSample::new();
//! assert!(s.layout_ok());
//! assert_eq!(s.layout, SensorSample::LAYOUT_HASH);
//! ```

use iceoryx2::prelude::ZeroCopySend;

pub mod json;

/// Number of coefficients a [`ParameterUpdate`] can carry (Galerkin density coefficients, §6).
pub const MAX_COEFFICIENTS: usize = 64;

/// Bumped whenever the meaning (not only the layout) of a sample changes.
pub const PROTOCOL_VERSION: u32 = 1;

/// FNV-1a over the layout descriptor, mixed with size and alignment; `const` so it is free at
/// run time and identical in every process built from the same source.
pub const fn layout_hash(descriptor: &str, size: usize, align: usize) -> u64 {
    let bytes = descriptor.as_bytes();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        h ^= bytes[i] as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
        i += 1;
    }
    h ^= size as u64;
    h = h.wrapping_mul(0x0100_0000_01b3);
    h ^= align as u64;
    h = h.wrapping_mul(0x0100_0000_01b3);
    h ^= PROTOCOL_VERSION as u64;
    h.wrapping_mul(0x0100_0000_01b3)
}

/// One field of a sample, as another language's binding declares it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    /// The Rust type as written (`u64`, `f64`, `u32`, `[f64; MAX_COEFFICIENTS]`).
    pub ty: &'static str,
    /// Byte offset in the `#[repr(C)]` layout.
    pub offset: usize,
    /// Size in bytes.
    pub size: usize,
}

/// What every sample type offers the transport.
pub trait Sample: Copy + core::fmt::Debug + ZeroCopySend + 'static {
    /// The iceoryx2 type name: stable across crate renames, and what another language's
    /// binding (the generated Python module) declares to open the same service.
    const TYPE_NAME: &'static str;
    /// Every field in layout order, `layout` first, for the samples other programs read or
    /// write (`hysteron schema --python`); empty for the swap's, which only hysteron speaks.
    const FIELDS: &'static [Field] = &[];
    /// Human-readable field list the hash is computed from.
    const LAYOUT_DESCRIPTOR: &'static str;
    /// Compile-time layout hash, also stored in the `layout` field of each instance.
    const LAYOUT_HASH: u64;
    /// Service suffix under `hysteron/<group>/`.
    const SERVICE: &'static str;
    /// The layout word carried by this instance.
    fn layout(&self) -> u64;
    /// True when this instance was written by a peer with the same layout.
    fn layout_ok(&self) -> bool {
        self.layout() == Self::LAYOUT_HASH
    }
}

macro_rules! sample {
    (
        $(#[$meta:meta])*
        service = $service:literal;
        type_name = $type_name:literal;
        pub struct $name:ident { $( $(#[$fmeta:meta])* pub $field:ident : $ty:ty ),* $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
        #[type_name($type_name)]
        #[repr(C)]
        pub struct $name {
            /// Layout hash of the writer; see [`Sample::LAYOUT_HASH`].
            pub layout: u64,
            $( $(#[$fmeta])* pub $field: $ty ),*
        }

        impl Sample for $name {
            const TYPE_NAME: &'static str = $type_name;
            const FIELDS: &'static [Field] = &[
                Field {
                    name: "layout",
                    ty: "u64",
                    offset: core::mem::offset_of!($name, layout),
                    size: core::mem::size_of::<u64>(),
                },
                $( Field {
                    name: stringify!($field),
                    ty: stringify!($ty),
                    offset: core::mem::offset_of!($name, $field),
                    size: core::mem::size_of::<$ty>(),
                }, )*
            ];
            const LAYOUT_DESCRIPTOR: &'static str =
                concat!(stringify!($name), "{layout:u64;", $( stringify!($field), ":", stringify!($ty), ";", )* "}");
            const LAYOUT_HASH: u64 = layout_hash(
                Self::LAYOUT_DESCRIPTOR,
                core::mem::size_of::<Self>(),
                core::mem::align_of::<Self>(),
            );
            const SERVICE: &'static str = $service;
            fn layout(&self) -> u64 {
                self.layout
            }
        }
    };
}

/// Bits of [`SensorSample::flags`].
pub mod sensor_flags {
    /// The plant is in its safe state (no valid command for `silent_periods`).
    pub const SAFE_STATE: u32 = 1;
    /// The last sample of the run; nodes may exit after answering it.
    pub const LAST: u32 = 2;
    /// A live swap's candidate drives this period: the plant applies its command (the running
    /// controller's is the fallback), so a candidate conditions it for a bumpless switch.
    pub const HANDOVER: u32 = 4;
}

/// Bits of [`ActuatorCommand::flags`].
pub mod command_flags {
    /// Computed in shadow (live swap warm-up): the plant must not apply it.
    pub const SHADOW: u32 = 1;
}

/// Bits of [`ParameterUpdate::flags`].
pub mod parameter_flags {
    /// No new coefficients: the estimator only acknowledges `source_seq` (lockstep pacing).
    pub const ACK_ONLY: u32 = 1;
}

/// Bits of [`TraceRow::flags`].
pub mod trace_flags {
    /// No valid command answered this period in time: a deadline miss, last command held.
    pub const MISSED: u32 = 1;
    /// The plant was in its safe state after this period.
    pub const SAFE_STATE: u32 = 2;
    /// A command arrived but was rejected (non-finite, wrong layout).
    pub const INVALID_COMMAND: u32 = 4;
    /// The plant woke up later than one period after the deadline (overrun).
    pub const OVERRUN: u32 = 8;
    /// Last row of the run.
    pub const LAST: u32 = 16;
    /// The inverse filter received new estimator coefficients this period.
    pub const PARAMETERS_APPLIED: u32 = 32;
    /// Realtime, `group.overrun = "skip"`: the plant was stalled past this period's start;
    /// no sample went out, the simulator integrated it with the held command.
    pub const SKIPPED: u32 = 64;
}

/// Bits/kinds of [`Control::kind`].
pub mod control_kind {
    /// Start the clock: every node is connected.
    pub const START: u32 = 1;
    /// Stop after the current period (or, after the last one, release the trace memory).
    pub const STOP: u32 = 2;
    /// The recorder has every row below `at_seq` (lockstep flow control).
    pub const RECORDED: u32 = 3;
}

sample! {
    /// Published by the plant once per period, at the period's deadline.
    service = "sensor";
    type_name = "hysteron::SensorSample";
    pub struct SensorSample {
        /// Period index, from 0.
        pub seq: u64,
        /// Scheduled CLOCK_MONOTONIC time of this period (ns); the controller's wake-up aims here.
        pub deadline_ns: u64,
        /// CLOCK_MONOTONIC time the sample was written (ns).
        pub stamp_ns: u64,
        /// Plant (simulated) time, s.
        pub t: f64,
        /// Reference r(t).
        pub r: f64,
        /// Desired output ym of the command applied in the previous period (NaN before the first).
        pub ym: f64,
        /// Measured position y.
        pub y: f64,
        /// Measured velocity ẏ.
        pub ydot: f64,
        /// Measured actuator output u; NaN when the config says it is not measurable.
        pub u_measured: f64,
        /// Field the plant applied over the previous period (for the estimator).
        pub field_applied: f64,
        /// Estimator parameter version of the command applied in the previous period (0: the
        /// configured model): a restarted estimator continues its version numbers after it.
        pub parameter_version: u64,
        /// See [`sensor_flags`].
        pub flags: u32,
        /// Controller whose command was applied in the previous period (0: none).
        pub controller_id: u32,
    }
}

sample! {
    /// Published by a controller in answer to one [`SensorSample`].
    service = "command";
    type_name = "hysteron::ActuatorCommand";
    pub struct ActuatorCommand {
        /// The sensor sequence this command answers.
        pub seq: u64,
        /// Field v to apply (V/m).
        pub v: f64,
        /// Desired actuator output u_d (before inversion).
        pub u_d: f64,
        /// Reference-model output ym.
        pub ym: f64,
        /// Disturbance / inversion-error estimate σ, NaN if the law has none.
        pub sigma: f64,
        /// CLOCK_MONOTONIC time the controller took the sample (ns).
        pub received_ns: u64,
        /// CLOCK_MONOTONIC time the command was written (ns).
        pub sent_ns: u64,
        /// Version of the estimator parameters in use (0: the configured model).
        pub parameter_version: u64,
        /// Instance id of the controller process (1, 2, … across restarts and swaps).
        pub controller_id: u32,
        /// See [`command_flags`].
        pub flags: u32,
    }
}

sample! {
    /// Published by the estimator: new inverse-filter coefficients, effective from a sequence.
    service = "parameters";
    type_name = "hysteron::ParameterUpdate";
    pub struct ParameterUpdate {
        /// Monotonic version, from 1.
        pub version: u64,
        /// First sensor sequence the controller applies them to.
        pub effective_seq: u64,
        /// Sensor sequence the estimate was computed from.
        pub source_seq: u64,
        /// Number of valid entries in `coefficients`.
        pub len: u32,
        /// See [`parameter_flags`].
        pub flags: u32,
        /// Galerkin coefficients (§6, eq. (6.8)); only the first `len` are meaningful.
        pub coefficients: [f64; MAX_COEFFICIENTS],
        /// Σ e² of the a-priori prediction error e = û − u (6.7) over every sample this
        /// estimator instance processed up to `source_seq`. Cumulative, so a lost update costs
        /// the recorder resolution, never data.
        pub prediction_error_sq_sum: f64,
        /// Number of samples (finite e) in `prediction_error_sq_sum`.
        pub prediction_error_samples: u64,
        /// Estimator instance (1, 2, … across restarts): the cumulative sums restart with it.
        pub estimator_instance: u32,
        /// Explicit padding so the layout has no implicit holes.
        pub reserved: u32,
    }
}

sample! {
    /// Published by the plant once per period for the launcher's recorder (never in the loop).
    service = "trace";
    type_name = "hysteron::TraceRow";
    pub struct TraceRow {
        /// Period index.
        pub seq: u64,
        /// Plant time at the sample, s.
        pub t: f64,
        /// Reference r.
        pub r: f64,
        /// Desired output ym (from the applied command).
        pub ym: f64,
        /// Measured position y at `t`.
        pub y: f64,
        /// Measured velocity at `t`.
        pub ydot: f64,
        /// Desired actuator output u_d of the applied command (NaN if none).
        pub u_d: f64,
        /// Field the plant applied during the period.
        pub v: f64,
        /// Actuator output produced by `v` at the end of the period.
        pub u: f64,
        /// σ of the applied command.
        pub sigma: f64,
        /// Sample publication → command taken by the plant, ns (u64::MAX: no command).
        pub latency_ns: u64,
        /// Controller: sample taken → command written, ns (u64::MAX: no command).
        pub compute_ns: u64,
        /// How late the plant woke up after its deadline, ns (the timer baseline).
        pub wake_late_ns: u64,
        /// Estimator parameter version the controller used.
        pub parameter_version: u64,
        /// Commands received this period that answered an older sequence (arrived late).
        pub late_commands: u32,
        /// Controller whose command was applied (0: none).
        pub controller_id: u32,
        /// See [`trace_flags`].
        pub flags: u32,
        /// Explicit padding so the layout has no implicit holes.
        pub reserved: u32,
    }
}

sample! {
    /// Launcher → plant: start and stop.
    service = "control";
    type_name = "hysteron::Control";
    pub struct Control {
        /// See [`control_kind`].
        pub kind: u32,
        /// Explicit padding so the layout has no implicit holes.
        pub reserved: u32,
        /// RECORDED: the recorder has every row below this sequence; 0 otherwise.
        pub at_seq: u64,
    }
}

/// Bits of [`ExternalObservation::flags`].
pub mod observation_flags {
    /// Tracking mode (a live swap's warm-up): another law drives, `applied_v` is the field it
    /// applied; the external law may update its state from it and sends no answer.
    pub const TRACK: u32 = 1;
    /// The last observation of the run: the external program may exit.
    pub const LAST: u32 = 2;
}

/// Bits of [`ExternalAnswer::flags`].
pub mod answer_flags {
    /// "I am connected": the first message of an external program, before any observation.
    pub const HELLO: u32 = 1;
}

sample! {
    /// Controller node → its external law (`controller.kind = "external"`): one period's
    /// observation, addressed to one controller instance (two may run during a live swap).
    service = "external_observation";
    type_name = "hysteron::ExternalObservation";
    pub struct ExternalObservation {
        /// The sensor sequence; the answer must carry it.
        pub seq: u64,
        /// The controller instance this is for (the program's `HYSTERON_INSTANCE`).
        pub instance: u32,
        /// See [`observation_flags`].
        pub flags: u32,
        /// Plant time, s.
        pub t: f64,
        /// Reference r(t).
        pub r: f64,
        /// Measured position y.
        pub y: f64,
        /// Measured velocity ẏ.
        pub ydot: f64,
        /// Measured actuator output u (NaN when not measurable).
        pub u_measured: f64,
        /// TRACK: the field another law applied; NaN otherwise.
        pub applied_v: f64,
        /// The control period, s.
        pub period_s: f64,
    }
}

sample! {
    /// External law → its controller node: the answer to one [`ExternalObservation`].
    service = "external_answer";
    type_name = "hysteron::ExternalAnswer";
    pub struct ExternalAnswer {
        /// The observation's `seq` this answers.
        pub seq: u64,
        /// The answering instance (the observation's `instance`).
        pub instance: u32,
        /// See [`answer_flags`].
        pub flags: u32,
        /// Field v to apply, V/m (a non-finite v is rejected by the plant, as any command's).
        pub v: f64,
        /// Desired actuator output u_d (NaN if the law has none).
        pub u_d: f64,
        /// Reference-model output ym (NaN if none).
        pub ym: f64,
        /// Disturbance estimate σ (NaN if none).
        pub sigma: f64,
    }
}

impl SensorSample {
    /// A zeroed sample with the right layout word and NaN where "absent" is NaN.
    pub fn new() -> Self {
        Self {
            layout: Self::LAYOUT_HASH,
            seq: 0,
            deadline_ns: 0,
            stamp_ns: 0,
            t: 0.0,
            r: 0.0,
            ym: f64::NAN,
            y: 0.0,
            ydot: 0.0,
            u_measured: f64::NAN,
            field_applied: 0.0,
            parameter_version: 0,
            flags: 0,
            controller_id: 0,
        }
    }
}

impl Default for SensorSample {
    fn default() -> Self {
        Self::new()
    }
}

impl ActuatorCommand {
    /// An empty command with the right layout word.
    pub fn new() -> Self {
        Self {
            layout: Self::LAYOUT_HASH,
            seq: 0,
            v: 0.0,
            u_d: f64::NAN,
            ym: f64::NAN,
            sigma: f64::NAN,
            received_ns: 0,
            sent_ns: 0,
            parameter_version: 0,
            controller_id: 0,
            flags: 0,
        }
    }

    /// Valid as far as the plant can judge: right layout, finite field.
    pub fn is_valid(&self) -> bool {
        self.layout_ok() && self.v.is_finite()
    }
}

impl Default for ActuatorCommand {
    fn default() -> Self {
        Self::new()
    }
}

impl ParameterUpdate {
    /// An acknowledgement-only update.
    pub fn new() -> Self {
        Self {
            layout: Self::LAYOUT_HASH,
            version: 0,
            effective_seq: 0,
            source_seq: 0,
            len: 0,
            flags: parameter_flags::ACK_ONLY,
            coefficients: [0.0; MAX_COEFFICIENTS],
            prediction_error_sq_sum: 0.0,
            prediction_error_samples: 0,
            estimator_instance: 0,
            reserved: 0,
        }
    }

    /// The meaningful coefficients, or `None` when the update is malformed (len too big,
    /// non-finite entries): the receiver validates what crosses the process boundary.
    pub fn coefficients(&self) -> Option<&[f64]> {
        let n = self.len as usize;
        if !self.layout_ok() || n > MAX_COEFFICIENTS {
            return None;
        }
        let c = &self.coefficients[..n];
        c.iter().all(|x| x.is_finite()).then_some(c)
    }
}

impl Default for ParameterUpdate {
    fn default() -> Self {
        Self::new()
    }
}

impl TraceRow {
    /// A zeroed row with the right layout word.
    pub fn new() -> Self {
        Self {
            layout: Self::LAYOUT_HASH,
            seq: 0,
            t: 0.0,
            r: 0.0,
            ym: f64::NAN,
            y: 0.0,
            ydot: 0.0,
            u_d: f64::NAN,
            v: 0.0,
            u: 0.0,
            sigma: f64::NAN,
            latency_ns: u64::MAX,
            compute_ns: u64::MAX,
            wake_late_ns: 0,
            parameter_version: 0,
            late_commands: 0,
            controller_id: 0,
            flags: 0,
            reserved: 0,
        }
    }

    /// True when `flag` (a [`trace_flags`] bit) is set.
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }
}

impl Default for TraceRow {
    fn default() -> Self {
        Self::new()
    }
}

impl Control {
    /// A control message of `kind`.
    pub fn new(kind: u32) -> Self {
        Self {
            layout: Self::LAYOUT_HASH,
            kind,
            reserved: 0,
            at_seq: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn type_name_is_declared<T: Sample>() {
        // SAFETY: type_name only returns the name the derive was given.
        let declared = unsafe { <T as ZeroCopySend>::type_name() };
        assert_eq!(declared, T::TYPE_NAME);
        let fields = T::FIELDS;
        assert_eq!(fields[0].name, "layout");
        let end = fields.last().map(|f| f.offset + f.size).unwrap();
        assert_eq!(
            end,
            core::mem::size_of::<T>(),
            "{}: no tail padding",
            T::TYPE_NAME
        );
        for w in fields.windows(2) {
            assert_eq!(
                w[0].offset + w[0].size,
                w[1].offset,
                "{}: no holes",
                T::TYPE_NAME
            );
        }
    }

    #[test]
    fn every_sample_declares_its_stable_type_name_and_every_byte_of_its_layout() {
        type_name_is_declared::<SensorSample>();
        type_name_is_declared::<ActuatorCommand>();
        type_name_is_declared::<ParameterUpdate>();
        type_name_is_declared::<TraceRow>();
        type_name_is_declared::<Control>();
        type_name_is_declared::<ExternalObservation>();
        type_name_is_declared::<ExternalAnswer>();
    }

    #[test]
    fn hashes_differ_between_types_and_are_stamped() {
        let hashes = [
            SensorSample::LAYOUT_HASH,
            ActuatorCommand::LAYOUT_HASH,
            ParameterUpdate::LAYOUT_HASH,
            TraceRow::LAYOUT_HASH,
            Control::LAYOUT_HASH,
        ];
        for (i, a) in hashes.iter().enumerate() {
            for b in &hashes[i + 1..] {
                assert_ne!(a, b);
            }
        }
        assert!(SensorSample::new().layout_ok());
        assert!(TraceRow::new().layout_ok());
    }

    #[test]
    fn descriptor_names_every_field() {
        let d = SensorSample::LAYOUT_DESCRIPTOR;
        for f in [
            "seq:u64",
            "u_measured:f64",
            "flags:u32",
            "controller_id:u32",
        ] {
            assert!(d.contains(f), "{d} lacks {f}");
        }
    }

    #[test]
    fn foreign_layout_is_rejected() {
        let mut c = ActuatorCommand::new();
        assert!(c.is_valid());
        c.layout ^= 1;
        assert!(!c.is_valid());
        let mut p = ParameterUpdate::new();
        p.len = 2;
        p.coefficients[1] = f64::NAN;
        assert!(p.coefficients().is_none());
        p.coefficients[1] = 1.0;
        assert_eq!(p.coefficients(), Some(&[0.0, 1.0][..]));
        p.len = MAX_COEFFICIENTS as u32 + 1;
        assert!(p.coefficients().is_none());
    }

    #[test]
    fn layout_hash_depends_on_size() {
        assert_ne!(layout_hash("x", 8, 8), layout_hash("x", 16, 8));
    }

    #[test]
    fn no_implicit_padding() {
        // Every field is 8 bytes or a pair of u32s, so size is the sum of the fields.
        assert_eq!(core::mem::size_of::<SensorSample>() % 8, 0);
        assert_eq!(core::mem::size_of::<TraceRow>(), 8 * 15 + 4 * 4);
        assert_eq!(core::mem::size_of::<Control>(), 8 + 4 + 4 + 8);
    }

    #[test]
    fn control_carries_no_controller_id() {
        // The launcher tells the plant only START, STOP and RECORDED(at_seq); which
        // controller's command is applied is the swap protocol's business (its own samples).
        assert_eq!(
            Control::LAYOUT_DESCRIPTOR,
            "Control{layout:u64;kind:u32;reserved:u32;at_seq:u64;}"
        );
    }
}
