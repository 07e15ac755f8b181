//! Time signals: references r(t) and load disturbances f_d(t).
//!
//! One serde enum, tagged by `kind`, read from the `[reference]` and `[plant.disturbance]`
//! tables. Every signal is a pure function of time: `value(t)` is deterministic (the
//! band-limited noise draws its frequencies and phases from a seeded ChaCha RNG once, when the
//! signal is built), and neither `value` nor `sample` allocates.
//!
//! The seed's signals: r(t) = 4 sin 3t, r = 4, r = 4t and f_d = 0.4 sin 30t (§4.4),
//! r = cos t (§5.5.1), x_d = 5 sin 2t + cos 3.2t (§7.3).
//!
//! ```
//! use plant::signal::Signal;
//! let r: Signal = toml::from_str(r#"
//!     kind = "multisine"
//!     terms = [ { amplitude = 5.0, angular_frequency = 2.0 },
//!               { amplitude = 1.0, angular_frequency = 3.2, shape = "cosine" } ]
//! "#).unwrap();
//! r.validate("reference").unwrap();
//! let t = 0.7_f64;
//! assert!((r.value(t) - (5.0 * (2.0 * t).sin() + (3.2 * t).cos())).abs() < 1e-12);
//! ```

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::ParamError;

/// Most sinusoids a band-limited noise may sum; bounds the table built at deserialization.
pub const MAX_NOISE_COMPONENTS: usize = 4096;

/// A time signal. TOML: a table with `kind = "..."` and the fields of that kind.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Signal {
    /// `value`, for all t.
    Constant { value: f64 },
    /// offset + amplitude·sin(ωt + phase).
    Sine(Sinusoid),
    /// offset + amplitude·cos(ωt + phase).
    Cosine(Sinusoid),
    /// offset + Σ terms (each a sine or a cosine).
    Multisine {
        terms: Vec<SineTerm>,
        #[serde(default)]
        offset: f64,
    },
    /// offset + slope·max(0, t − start).
    Ramp {
        slope: f64,
        #[serde(default)]
        offset: f64,
        #[serde(default)]
        start: f64,
    },
    /// offset for t < time, offset + amplitude from t = time on.
    Step {
        amplitude: f64,
        #[serde(default)]
        time: f64,
        #[serde(default)]
        offset: f64,
    },
    /// Triangle raster scan with the sine's phase convention: offset + amplitude·tri(ωt + phase),
    /// tri(θ) = (2/π)·asin(sin θ) (zero at θ = 0, peaks ±1 at θ = ±π/2).
    Triangle(Sinusoid),
    /// A step that rises over `rise_time` along the quintic 10s³ − 15s⁴ + 6s⁵ (C², so the
    /// plant is not kicked by an infinite jerk).
    SmoothedStep {
        amplitude: f64,
        #[serde(default)]
        time: f64,
        rise_time: f64,
        #[serde(default)]
        offset: f64,
    },
    /// Band-limited noise: a seeded random-phase sum of sinusoids in [low_hz, bandwidth_hz].
    Noise(BandLimitedNoise),
    /// The sum of several signals (e.g. a step load plus noise).
    Sum { signals: Vec<Signal> },
}

/// Amplitude, frequency (exactly one of `angular_frequency` in rad/s or `frequency_hz`),
/// phase (rad) and offset of a sine, cosine or triangle.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sinusoid {
    pub amplitude: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angular_frequency: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    #[serde(default)]
    pub phase: f64,
    #[serde(default)]
    pub offset: f64,
}

/// Wave shape of one multisine term.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Wave {
    #[default]
    Sine,
    Cosine,
}

/// One term of a multisine: amplitude·sin(ωt + phase) or amplitude·cos(ωt + phase).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SineTerm {
    pub amplitude: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angular_frequency: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    #[serde(default)]
    pub phase: f64,
    #[serde(default)]
    pub shape: Wave,
}

/// The TOML fields of a band-limited noise signal.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// Standard deviation (time average over a long window).
    pub std: f64,
    /// Upper band edge (Hz).
    pub bandwidth_hz: f64,
    /// Lower band edge (Hz); 0 keeps the band from DC.
    #[serde(default)]
    pub low_hz: f64,
    /// Seed of the ChaCha8 RNG that draws frequencies and phases.
    #[serde(default)]
    pub seed: u64,
    /// Number of sinusoids summed; more is closer to Gaussian and costs more per `value`.
    #[serde(default = "default_noise_components")]
    pub components: usize,
    #[serde(default)]
    pub offset: f64,
}

fn default_noise_components() -> usize {
    32
}

/// Band-limited noise n(t) = offset + std·√(2/N)·Σ cos(2π f_i t + φ_i), with f_i uniform in
/// the band and φ_i uniform in [0, 2π), drawn once from `ChaCha8Rng::seed_from_u64(seed)`.
/// Each cosine has mean square 1/2, so the time-averaged variance is std². Being a function of
/// t (not a filtered random walk), it is the same in every run, with any step size.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(from = "NoiseSpec", into = "NoiseSpec")]
pub struct BandLimitedNoise {
    spec: NoiseSpec,
    angular_frequencies: Vec<f64>,
    phases: Vec<f64>,
    component_amplitude: f64,
}

impl BandLimitedNoise {
    pub fn new(spec: NoiseSpec) -> Self {
        let n = spec.components.min(MAX_NOISE_COMPONENTS);
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let mut angular_frequencies = Vec::with_capacity(n);
        let mut phases = Vec::with_capacity(n);
        let band = (spec.bandwidth_hz - spec.low_hz).max(0.0);
        for _ in 0..n {
            let u: f64 = rng.random();
            let p: f64 = rng.random();
            angular_frequencies.push(TAU * (spec.low_hz + band * u));
            phases.push(TAU * p);
        }
        let component_amplitude = if n == 0 {
            0.0
        } else {
            spec.std * (2.0 / n as f64).sqrt()
        };
        Self {
            spec,
            angular_frequencies,
            phases,
            component_amplitude,
        }
    }

    pub fn spec(&self) -> &NoiseSpec {
        &self.spec
    }

    fn derivatives(&self, t: f64) -> [f64; 3] {
        let mut d = [self.spec.offset, 0.0, 0.0];
        let a = self.component_amplitude;
        for (&w, &p) in self.angular_frequencies.iter().zip(&self.phases) {
            let (s, c) = (w * t + p).sin_cos();
            d[0] += a * c;
            d[1] -= a * w * s;
            d[2] -= a * w * w * c;
        }
        d
    }
}

impl From<NoiseSpec> for BandLimitedNoise {
    fn from(spec: NoiseSpec) -> Self {
        Self::new(spec)
    }
}

impl From<BandLimitedNoise> for NoiseSpec {
    fn from(n: BandLimitedNoise) -> Self {
        n.spec
    }
}

impl PartialEq for BandLimitedNoise {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

impl Sinusoid {
    /// ω in rad/s (from `angular_frequency`, or 2π·`frequency_hz`).
    pub fn omega(&self) -> f64 {
        omega_of(self.angular_frequency, self.frequency_hz)
    }
}

impl SineTerm {
    pub fn omega(&self) -> f64 {
        omega_of(self.angular_frequency, self.frequency_hz)
    }
}

fn omega_of(angular: Option<f64>, hz: Option<f64>) -> f64 {
    match (angular, hz) {
        (Some(w), _) => w,
        (None, Some(f)) => TAU * f,
        // validate() rejects this; a silent zero keeps value() total.
        (None, None) => 0.0,
    }
}

fn sin_derivatives(amplitude: f64, w: f64, theta: f64) -> [f64; 3] {
    let (s, c) = theta.sin_cos();
    [amplitude * s, amplitude * w * c, -amplitude * w * w * s]
}

fn cos_derivatives(amplitude: f64, w: f64, theta: f64) -> [f64; 3] {
    let (s, c) = theta.sin_cos();
    [amplitude * c, -amplitude * w * s, -amplitude * w * w * c]
}

/// tri(θ) = (2/π) asin(sin θ), computed from the phase fraction so it is exact at the corners.
fn triangle_wave(theta: f64) -> (f64, f64) {
    let p = (theta / TAU).rem_euclid(1.0);
    if p < 0.25 {
        (4.0 * p, 1.0)
    } else if p < 0.75 {
        (2.0 - 4.0 * p, -1.0)
    } else {
        (4.0 * p - 4.0, 1.0)
    }
}

fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl Signal {
    /// The signal at time t (s).
    pub fn value(&self, t: f64) -> f64 {
        self.derivatives(t)[0]
    }

    /// [value, first, second] time derivative at t. Jumps (step) and corners (ramp start,
    /// triangle peaks) contribute no impulses: the one-sided derivative from the right is given.
    /// Backstepping (§7) needs ẋ_d and ẍ_d of the reference.
    pub fn derivatives(&self, t: f64) -> [f64; 3] {
        match self {
            Signal::Constant { value } => [*value, 0.0, 0.0],
            Signal::Sine(s) => {
                let w = s.omega();
                let mut d = sin_derivatives(s.amplitude, w, w * t + s.phase);
                d[0] += s.offset;
                d
            }
            Signal::Cosine(s) => {
                let w = s.omega();
                let mut d = cos_derivatives(s.amplitude, w, w * t + s.phase);
                d[0] += s.offset;
                d
            }
            Signal::Multisine { terms, offset } => {
                let mut d = [*offset, 0.0, 0.0];
                for term in terms {
                    let w = term.omega();
                    let theta = w * t + term.phase;
                    let td = match term.shape {
                        Wave::Sine => sin_derivatives(term.amplitude, w, theta),
                        Wave::Cosine => cos_derivatives(term.amplitude, w, theta),
                    };
                    d = add3(d, td);
                }
                d
            }
            Signal::Ramp {
                slope,
                offset,
                start,
            } => {
                if t >= *start {
                    [offset + slope * (t - start), *slope, 0.0]
                } else {
                    [*offset, 0.0, 0.0]
                }
            }
            Signal::Step {
                amplitude,
                time,
                offset,
            } => {
                if t >= *time {
                    [offset + amplitude, 0.0, 0.0]
                } else {
                    [*offset, 0.0, 0.0]
                }
            }
            Signal::Triangle(s) => {
                let w = s.omega();
                let (tri, dir) = triangle_wave(w * t + s.phase);
                // d tri/dθ = ±2/π·… : the wave climbs 4 units per period 2π, i.e. slope 2/π.
                [
                    s.offset + s.amplitude * tri,
                    s.amplitude * dir * w * 2.0 / PI,
                    0.0,
                ]
            }
            Signal::SmoothedStep {
                amplitude,
                time,
                rise_time,
                offset,
            } => {
                let x = (t - time) / rise_time;
                if x <= 0.0 {
                    [*offset, 0.0, 0.0]
                } else if x >= 1.0 {
                    [offset + amplitude, 0.0, 0.0]
                } else {
                    let x2 = x * x;
                    let x3 = x2 * x;
                    let s = x3 * (10.0 - 15.0 * x + 6.0 * x2);
                    let ds = 30.0 * x2 * (1.0 - x) * (1.0 - x);
                    let dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x);
                    [
                        offset + amplitude * s,
                        amplitude * ds / rise_time,
                        amplitude * dds / (rise_time * rise_time),
                    ]
                }
            }
            Signal::Noise(n) => n.derivatives(t),
            Signal::Sum { signals } => signals
                .iter()
                .fold([0.0; 3], |acc, s| add3(acc, s.derivatives(t))),
        }
    }

    /// Fills `out[i] = value(t0 + i·dt)`; no allocation.
    pub fn sample(&self, t0: f64, dt: f64, out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.value(t0 + i as f64 * dt);
        }
    }

    /// Checks every field; `key_prefix` is the TOML table this signal was read from
    /// (e.g. `"reference"` or `"plant.disturbance"`; `""` for keys relative to the signal's
    /// own table), so errors name the dotted key.
    pub fn validate(&self, key_prefix: &str) -> Result<(), ParamError> {
        let key = |field: &str| join(key_prefix, field);
        match self {
            Signal::Constant { value } => finite(&key("value"), *value),
            Signal::Sine(s) | Signal::Cosine(s) | Signal::Triangle(s) => {
                finite(&key("amplitude"), s.amplitude)?;
                finite(&key("phase"), s.phase)?;
                finite(&key("offset"), s.offset)?;
                frequency(key_prefix, s.angular_frequency, s.frequency_hz)
            }
            Signal::Multisine { terms, offset } => {
                finite(&key("offset"), *offset)?;
                if terms.is_empty() {
                    return Err(ParamError {
                        key: key("terms"),
                        value: "[]".into(),
                        fix: "give at least one term, e.g. terms = [{ amplitude = 1.0, angular_frequency = 3.0 }]".into(),
                    });
                }
                for (i, term) in terms.iter().enumerate() {
                    let p = join(key_prefix, &format!("terms[{i}]"));
                    finite(&format!("{p}.amplitude"), term.amplitude)?;
                    finite(&format!("{p}.phase"), term.phase)?;
                    frequency(&p, term.angular_frequency, term.frequency_hz)?;
                }
                Ok(())
            }
            Signal::Ramp {
                slope,
                offset,
                start,
            } => {
                finite(&key("slope"), *slope)?;
                finite(&key("offset"), *offset)?;
                finite(&key("start"), *start)
            }
            Signal::Step {
                amplitude,
                time,
                offset,
            } => {
                finite(&key("amplitude"), *amplitude)?;
                finite(&key("time"), *time)?;
                finite(&key("offset"), *offset)
            }
            Signal::SmoothedStep {
                amplitude,
                time,
                rise_time,
                offset,
            } => {
                finite(&key("amplitude"), *amplitude)?;
                finite(&key("time"), *time)?;
                finite(&key("offset"), *offset)?;
                positive(
                    &key("rise_time"),
                    *rise_time,
                    "a rise time in seconds, e.g. 0.01",
                )
            }
            Signal::Noise(n) => {
                let s = &n.spec;
                finite(&key("offset"), s.offset)?;
                if !(s.std.is_finite() && s.std >= 0.0) {
                    return Err(ParamError {
                        key: key("std"),
                        value: s.std.to_string(),
                        fix: "give a finite standard deviation >= 0".into(),
                    });
                }
                positive(
                    &key("bandwidth_hz"),
                    s.bandwidth_hz,
                    "the upper band edge in Hz, e.g. 100.0",
                )?;
                if !(s.low_hz.is_finite() && s.low_hz >= 0.0 && s.low_hz < s.bandwidth_hz) {
                    return Err(ParamError {
                        key: key("low_hz"),
                        value: s.low_hz.to_string(),
                        fix: format!(
                            "give a lower band edge in [0, bandwidth_hz = {})",
                            s.bandwidth_hz
                        ),
                    });
                }
                if s.components == 0 || s.components > MAX_NOISE_COMPONENTS {
                    return Err(ParamError {
                        key: key("components"),
                        value: s.components.to_string(),
                        fix: format!(
                            "give between 1 and {MAX_NOISE_COMPONENTS} sinusoids (default 32)"
                        ),
                    });
                }
                Ok(())
            }
            Signal::Sum { signals } => {
                if signals.is_empty() {
                    return Err(ParamError {
                        key: key("signals"),
                        value: "[]".into(),
                        fix: "give at least one signal, e.g. signals = [{ kind = \"constant\", value = 0.0 }]".into(),
                    });
                }
                for (i, s) in signals.iter().enumerate() {
                    s.validate(&join(key_prefix, &format!("signals[{i}]")))?;
                }
                Ok(())
            }
        }
    }
}

impl Default for Signal {
    /// Zero for all t: no load, no reference.
    fn default() -> Self {
        Signal::Constant { value: 0.0 }
    }
}

fn join(prefix: &str, field: &str) -> String {
    if prefix.is_empty() {
        field.to_string()
    } else {
        format!("{prefix}.{field}")
    }
}

fn finite(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ParamError {
            key: key.into(),
            value: v.to_string(),
            fix: "give a finite number".into(),
        })
    }
}

fn positive(key: &str, v: f64, what: &str) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            key: key.into(),
            value: v.to_string(),
            fix: format!("give a finite value > 0: {what}"),
        })
    }
}

fn frequency(prefix: &str, angular: Option<f64>, hz: Option<f64>) -> Result<(), ParamError> {
    match (angular, hz) {
        (Some(w), None) => positive(
            &join(prefix, "angular_frequency"),
            w,
            "the angular frequency in rad/s, e.g. 3.0 for sin(3t)",
        ),
        (None, Some(f)) => positive(&join(prefix, "frequency_hz"), f, "the frequency in Hz"),
        (Some(w), Some(f)) => Err(ParamError {
            key: join(prefix, "frequency_hz"),
            value: format!("{f} (with angular_frequency = {w})"),
            fix: "give either angular_frequency (rad/s) or frequency_hz, not both".into(),
        }),
        (None, None) => Err(ParamError {
            key: join(prefix, "angular_frequency"),
            value: "missing".into(),
            fix: "give angular_frequency (rad/s, e.g. 3.0 for sin(3t)) or frequency_hz".into(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Signal {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn tagged_kinds_parse_and_evaluate() {
        let s = parse("kind = \"sine\"\namplitude = 4.0\nangular_frequency = 3.0");
        assert!((s.value(0.3) - 4.0 * 0.9_f64.sin()).abs() < 1e-15);
        let c = parse("kind = \"cosine\"\namplitude = 1.0\nfrequency_hz = 1.0\noffset = 2.0");
        assert!((c.value(0.25) - 2.0).abs() < 1e-12);
        let r = parse("kind = \"ramp\"\nslope = 4.0");
        assert_eq!(r.value(2.5), 10.0);
        assert_eq!(r.value(-1.0), 0.0);
        let st = parse("kind = \"step\"\namplitude = 4.0\ntime = 1.0");
        assert_eq!(st.value(0.999), 0.0);
        assert_eq!(st.value(1.0), 4.0);
    }

    #[test]
    fn unknown_fields_and_kinds_are_rejected() {
        assert!(toml::from_str::<Signal>("kind = \"sine\"\namplitude = 1.0\nfreq = 2.0").is_err());
        assert!(toml::from_str::<Signal>("kind = \"step\"\namplitude = 1.0\nwhen = 2.0").is_err());
        assert!(toml::from_str::<Signal>("kind = \"chirp\"\namplitude = 1.0").is_err());
        assert!(toml::from_str::<Signal>(
            "kind = \"noise\"\nstd = 1.0\nbandwidth_hz = 5.0\ncolour = 1"
        )
        .is_err());
    }

    #[test]
    fn validate_names_the_key() {
        let s = parse("kind = \"sine\"\namplitude = 1.0");
        let e = s.validate("plant.disturbance").unwrap_err();
        assert_eq!(e.key, "plant.disturbance.angular_frequency");
        let s = parse("kind = \"multisine\"\nterms = [{ amplitude = 1.0, frequency_hz = -2.0 }]");
        let e = s.validate("reference").unwrap_err();
        assert_eq!(e.key, "reference.terms[0].frequency_hz");
        let s = parse("kind = \"smoothed_step\"\namplitude = 1.0\nrise_time = 0.0");
        assert_eq!(
            s.validate("reference").unwrap_err().key,
            "reference.rise_time"
        );
    }

    #[test]
    fn triangle_matches_arcsine_of_sine() {
        let s = parse("kind = \"triangle\"\namplitude = 2.0\nangular_frequency = 5.0\nphase = 0.3");
        for i in 0..1000 {
            let t = i as f64 * 0.0037;
            let expect = 2.0 * (2.0 / PI) * (5.0 * t + 0.3).sin().asin();
            assert!((s.value(t) - expect).abs() < 1e-9, "t = {t}");
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let signals = [
            parse("kind = \"sine\"\namplitude = 4.0\nangular_frequency = 3.0\nphase = 0.2"),
            parse("kind = \"multisine\"\nterms = [{ amplitude = 5.0, angular_frequency = 2.0 }, { amplitude = 1.0, angular_frequency = 3.2, shape = \"cosine\" }]"),
            parse("kind = \"smoothed_step\"\namplitude = 2.0\ntime = 0.1\nrise_time = 0.5"),
            parse("kind = \"noise\"\nstd = 0.3\nbandwidth_hz = 2.0\nseed = 4"),
        ];
        let h = 1e-5;
        for s in &signals {
            for i in 0..50 {
                let t = 0.13 + i as f64 * 0.011;
                let d = s.derivatives(t);
                let fd1 = (s.value(t + h) - s.value(t - h)) / (2.0 * h);
                let fd2 = (s.derivatives(t + h)[1] - s.derivatives(t - h)[1]) / (2.0 * h);
                assert!(
                    (d[1] - fd1).abs() < 1e-5 * (1.0 + d[1].abs()),
                    "{s:?} t={t}"
                );
                assert!(
                    (d[2] - fd2).abs() < 1e-4 * (1.0 + d[2].abs()),
                    "{s:?} t={t}"
                );
            }
        }
    }

    #[test]
    fn noise_is_seeded_band_limited_and_has_the_requested_std() {
        let a =
            parse("kind = \"noise\"\nstd = 0.5\nbandwidth_hz = 50.0\nseed = 7\ncomponents = 64");
        let b =
            parse("kind = \"noise\"\nstd = 0.5\nbandwidth_hz = 50.0\nseed = 7\ncomponents = 64");
        let c =
            parse("kind = \"noise\"\nstd = 0.5\nbandwidth_hz = 50.0\nseed = 8\ncomponents = 64");
        assert_eq!(a.value(1.234).to_bits(), b.value(1.234).to_bits());
        assert_ne!(a.value(1.234), c.value(1.234));
        if let Signal::Noise(n) = &a {
            assert!(n
                .angular_frequencies
                .iter()
                .all(|&w| (0.0..=TAU * 50.0).contains(&w)));
        } else {
            panic!("not noise");
        }
        // Time-averaged variance over many periods of the slowest components.
        let n = 200_000;
        let dt = 1e-3;
        let (mut s1, mut s2) = (0.0, 0.0);
        for i in 0..n {
            let v = a.value(i as f64 * dt);
            s1 += v;
            s2 += v * v;
        }
        let mean = s1 / n as f64;
        let std = (s2 / n as f64 - mean * mean).sqrt();
        assert!((std - 0.5).abs() < 0.05, "std = {std}");
    }

    #[test]
    fn serde_round_trip() {
        let s = parse("kind = \"sum\"\nsignals = [{ kind = \"step\", amplitude = 1.0, time = 0.5 }, { kind = \"noise\", std = 0.1, bandwidth_hz = 10.0, seed = 3 }]");
        let text = toml::to_string(&s).unwrap();
        let back: Signal = toml::from_str(&text).unwrap();
        assert_eq!(s, back);
        assert_eq!(s.value(0.77).to_bits(), back.value(0.77).to_bits());
    }
}
