//! Quadrature geometry shared by the kernels and the initial states of §2.1 / §3.
//!
//! Every initial state is reached by the relay rule along a field history that ends at
//! E = 0, so the state is consistent with the field 0 (a relay with E_c − E_I ≤ 0 is up, one
//! with −E_c − E_I ≥ 0 is down):
//! - `negative`: E → −∞, then back to 0;
//! - `positive`: from demagnetized to the poling field (default 2Ē_c, §3), then back to 0;
//! - `demagnetized`: a decaying alternating field leaves, per coercive node, the relays with
//!   E_I > 0 up and those with E_I < 0 down (a node at E_I = 0 exactly is half up).
//!
//! In the boundary picture (one boundary β per coercive node, up above, down below) these are
//! β = E_c, β = max(min(0, E_c − E_p), −E_c) and β = 0.
//!
//! ```
//! use plant::{ActuatorParams, Hem, InitialState, KernelKind};
//! let mut p = ActuatorParams::table_2_1();
//! p.kernel = KernelKind::Boundary;
//! p.initial_state = InitialState::Demagnetized;
//! assert!(Hem::new(&p).unwrap().polarization().abs() < 1e-15);
//! p.initial_state = InitialState::Positive; // poled at 2Ē_c
//! assert!(Hem::new(&p).unwrap().polarization() > 0.0);
//! ```

use super::density::{cell_weights, GalerkinBasis, GalerkinTables};
use super::params::{ActuatorParams, DensityParams, InitialState};
use super::quadrature::{composite_gauss_legendre, symmetric_composite};

/// The tensor quadrature grid of (2.10) with per-cell weights (density × quadrature weights).
#[derive(Clone, Debug)]
pub struct Grid {
    /// Coercive nodes E_ci (ascending) and weights w_ci.
    pub ec: Vec<f64>,
    pub wc: Vec<f64>,
    /// Interaction nodes E_Ij (ascending, mirrored) and weights w_Ij.
    pub ei: Vec<f64>,
    pub wi: Vec<f64>,
    /// w_ij, coercive node major.
    pub w: Vec<f64>,
    pub galerkin: Option<GalerkinTables>,
}

impl Grid {
    pub fn new(p: &ActuatorParams) -> Grid {
        let q = &p.quadrature;
        let (lo, hi) = p.coercive_range();
        let (ec, wc) =
            composite_gauss_legendre(lo, hi, q.coercive_intervals, q.points_per_interval);
        let (ei, wi) = symmetric_composite(
            p.interaction_half_width(),
            q.interaction_intervals,
            q.points_per_interval,
        );
        let galerkin = GalerkinBasis::from_params(&p.density)
            .map(|b| GalerkinTables::new(b, &ec, &wc, &ei, &wi));
        let w = cell_weights(&p.density, &ec, &wc, &ei, &wi);
        Grid {
            ec,
            wc,
            ei,
            wi,
            w,
            galerkin,
        }
    }

    pub fn nc(&self) -> usize {
        self.ec.len()
    }

    pub fn ni(&self) -> usize {
        self.ei.len()
    }

    /// Σ w_ij: the density's mass on the truncated grid.
    pub fn mass(&self) -> f64 {
        self.w.iter().sum()
    }
}

/// Field of the `positive` initial state: `poling_field`, else 2Ē_c (§3); for a general
/// density Ē_c is the density-weighted mean coercive node.
pub fn poling_field(p: &ActuatorParams, grid_ec: &[f64], grid_w_row: &[f64]) -> f64 {
    if let Some(e) = p.poling_field {
        return e;
    }
    match &p.density {
        DensityParams::LognormalNormal { coercive_mean, .. }
        | DensityParams::Galerkin { coercive_mean, .. } => 2.0 * coercive_mean,
        DensityParams::General { .. } => {
            let m: f64 = grid_w_row.iter().sum();
            let s: f64 = grid_ec.iter().zip(grid_w_row).map(|(e, w)| e * w).sum();
            2.0 * s / m
        }
    }
}

/// Boundary β of a coercive node in an initial state (see the module docs).
pub fn initial_boundary(state: InitialState, ec: f64, poling: f64) -> f64 {
    match state {
        InitialState::Negative => ec,
        InitialState::Positive => (0.0f64).min(ec - poling).max(-ec),
        InitialState::Demagnetized => 0.0,
    }
}

/// Dipole fraction x₊ of the cell (E_c, E_I) in an initial state, by the relay rule (2.3).
pub fn initial_fraction(state: InitialState, ec: f64, ei: f64, poling: f64) -> f64 {
    let demag = if ei > 0.0 {
        1.0
    } else if ei < 0.0 {
        0.0
    } else {
        0.5
    };
    let relay = |x: f64, e: f64| {
        if ec - ei <= e {
            1.0
        } else if -ec - ei >= e {
            0.0
        } else {
            x
        }
    };
    match state {
        InitialState::Negative => relay(0.0, 0.0),
        InitialState::Positive => relay(relay(demag, poling), 0.0),
        InitialState::Demagnetized => demag,
    }
}

/// The float just below `x` (for a field that must stay short of a switching field).
pub fn next_below(x: f64) -> f64 {
    if x.is_nan() || x == f64::NEG_INFINITY {
        return x;
    }
    if x == 0.0 {
        return -f64::from_bits(1);
    }
    let b = x.to_bits();
    f64::from_bits(if x > 0.0 { b - 1 } else { b + 1 })
}

/// The float just above `x`.
pub fn next_above(x: f64) -> f64 {
    -next_below(-x)
}

/// Four-lane sum: lane k % 4 accumulates v[k] in order, then (l0 + l1) + (l2 + l3). A fixed
/// order, so the total is a function of the values alone (bit-exact continuation after an
/// import), with a quarter of the latency of one dependent chain.
#[derive(Clone, Copy, Default)]
pub struct Sum4 {
    lanes: [f64; 4],
    n: usize,
}

impl Sum4 {
    #[inline(always)]
    pub fn add(&mut self, v: f64) {
        self.lanes[self.n & 3] += v;
        self.n += 1;
    }

    #[inline(always)]
    pub fn total(&self) -> f64 {
        (self.lanes[0] + self.lanes[1]) + (self.lanes[2] + self.lanes[3])
    }
}

/// [`Sum4`] of a slice.
#[inline]
pub fn sum4(v: &[f64]) -> f64 {
    let mut l = [0.0f64; 4];
    let chunks = v.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        l[0] += c[0];
        l[1] += c[1];
        l[2] += c[2];
        l[3] += c[3];
    }
    for (k, r) in rest.iter().enumerate() {
        l[k] += r;
    }
    (l[0] + l[1]) + (l[2] + l[3])
}
