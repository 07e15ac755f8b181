//! Second-order plants of the control chapters, given by (m, c, k) or by (A, b).
//!
//! - ch. 4 (4.17): 1.5ẍ + 1.8ẋ + 8.1x = u, i.e. A = [[0,1],[−8.1/1.5, −1.8/1.5]], b = [0, 1/1.5]
//!   (erratum 1: the printed A has its entries swapped).
//! - ch. 5 (§5.5): A = [[0,1],[5,7]], b = [0,1], unstable (erratum 9: no zeros, so not
//!   "non-minimum phase").
//! - ch. 7 (7.14): ÿ + (1.8/1.5)ẏ + (8.1/1.5)y = u, i.e. m = 1, c = 1.2, k = 5.4.
//!
//! The load f_d enters where u does (ẋ = Ax + b(u + f_d)), as in §4.4 where the disturbance
//! 0.4 sin 30t is added at the plant input.
//!
//! ```
//! use plant::dynamics::second_order::{Preset, SecondOrder};
//! let p = SecondOrder::preset(Preset::Ch4);
//! assert_eq!(p.a, [[0.0, 1.0], [-8.1 / 1.5, -1.8 / 1.5]]);
//! assert!((p.natural_frequency().unwrap() - (8.1_f64 / 1.5).sqrt()).abs() < 1e-12);
//! ```

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::{positive, LinearSystem};
use crate::error::ParamError;

/// The seed's named plants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    Ch4,
    Ch5,
    Ch7,
}

/// `[plant.second_order]`: `preset = "ch4" | "ch5" | "ch7"`, or `m`, `c`, `k`, or `a`, `b`.
/// An empty table is the ch. 4 plant.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SecondOrderConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<Preset>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<[[f64; 2]; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<[f64; 2]>,
}

impl SecondOrderConfig {
    /// Keys in errors are relative to this table (`m`, `a[1][0]`, ...).
    pub fn validate(&self) -> Result<(), ParamError> {
        self.resolve().map(|_| ())
    }

    /// The plant this table describes; errors name the offending key (relative to the table).
    pub fn resolve(&self) -> Result<SecondOrder, ParamError> {
        let mck = self.m.is_some() || self.c.is_some() || self.k.is_some();
        let ab = self.a.is_some() || self.b.is_some();
        let forms = self.preset.is_some() as u8 + mck as u8 + ab as u8;
        if forms > 1 {
            return Err(ParamError {
                key: String::new(),
                value: format!(
                    "{}{}{}",
                    if self.preset.is_some() { "preset " } else { "" },
                    if mck { "m/c/k " } else { "" },
                    if ab { "a/b" } else { "" }
                ),
                fix: "give only one of: preset, or m + c + k, or a + b".into(),
            });
        }
        if let Some(p) = self.preset {
            return Ok(SecondOrder::preset(p));
        }
        if mck {
            let get = |v: Option<f64>, name: &str| {
                v.ok_or_else(|| ParamError {
                    key: name.to_string(),
                    value: "missing".into(),
                    fix: "give all of m, c and k (e.g. m = 1.5, c = 1.8, k = 8.1)".into(),
                })
            };
            let (m, c, k) = (get(self.m, "m")?, get(self.c, "c")?, get(self.k, "k")?);
            positive("m", m, "the mass (kg)")?;
            finite("c", c)?;
            finite("k", k)?;
            return Ok(SecondOrder::from_mck(m, c, k));
        }
        if ab {
            let a = self.a.ok_or_else(|| ParamError {
                key: "a".into(),
                value: "missing".into(),
                fix: "give a = [[a11, a12], [a21, a22]] with b".into(),
            })?;
            let b = self.b.ok_or_else(|| ParamError {
                key: "b".into(),
                value: "missing".into(),
                fix: "give b = [b1, b2] with a".into(),
            })?;
            for (i, row) in a.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    finite(&format!("a[{i}][{j}]"), *v)?;
                }
            }
            for (i, v) in b.iter().enumerate() {
                finite(&format!("b[{i}]"), *v)?;
            }
            if b == [0.0, 0.0] {
                return Err(ParamError {
                    key: "b".into(),
                    value: "[0, 0]".into(),
                    fix: "the input vector must not be zero, e.g. b = [0.0, 1.0]".into(),
                });
            }
            return Ok(SecondOrder::from_ab(a, b));
        }
        Ok(SecondOrder::preset(Preset::Ch4))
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

/// ẋ = A x + b (u + f_d), x = [y, ẏ]. `mck` is kept when the plant was given physically,
/// for its energy and modal figures.
#[derive(Clone, Debug, PartialEq)]
pub struct SecondOrder {
    pub a: [[f64; 2]; 2],
    pub b: [f64; 2],
    pub mck: Option<(f64, f64, f64)>,
}

impl SecondOrder {
    /// m ẍ + c ẋ + k x = u: A = [[0,1],[−k/m, −c/m]], b = [0, 1/m] (the form of (3.16)).
    pub fn from_mck(m: f64, c: f64, k: f64) -> Self {
        Self {
            a: [[0.0, 1.0], [-k / m, -c / m]],
            b: [0.0, 1.0 / m],
            mck: Some((m, c, k)),
        }
    }

    pub fn from_ab(a: [[f64; 2]; 2], b: [f64; 2]) -> Self {
        Self { a, b, mck: None }
    }

    pub fn preset(p: Preset) -> Self {
        match p {
            // (4.17) with erratum 1.
            Preset::Ch4 => Self::from_mck(1.5, 1.8, 8.1),
            // §5.5.1 and §5.5.2.
            Preset::Ch5 => Self::from_ab([[0.0, 1.0], [5.0, 7.0]], [0.0, 1.0]),
            // (7.14): unit mass after dividing (4.17) by 1.5.
            Preset::Ch7 => Self::from_mck(1.0, 1.8 / 1.5, 8.1 / 1.5),
        }
    }

    /// √(k/m) (rad/s) when A is a stable-stiffness companion matrix (a21 < 0).
    pub fn natural_frequency(&self) -> Option<f64> {
        (self.a[0] == [0.0, 1.0] && self.a[1][0] < 0.0).then(|| (-self.a[1][0]).sqrt())
    }

    /// c / (2√(km)) for a companion matrix with a21 < 0.
    pub fn damping_ratio(&self) -> Option<f64> {
        self.natural_frequency()
            .map(|wn| -self.a[1][1] / (2.0 * wn))
    }

    pub fn system(&self) -> LinearSystem {
        let a = DMatrix::from_row_slice(
            2,
            2,
            &[self.a[0][0], self.a[0][1], self.a[1][0], self.a[1][1]],
        );
        let b = DVector::from_column_slice(&self.b);
        let (mass, stiffness) = match self.mck {
            Some((m, _, k)) => (
                Some(DMatrix::from_element(1, 1, m)),
                Some(DMatrix::from_element(1, 1, k)),
            ),
            None => (None, None),
        };
        LinearSystem {
            a,
            load: b.clone(),
            input: b,
            position: 0,
            velocity: 1,
            mass,
            stiffness,
        }
    }
}
