//! Relaxation-free grid kernel: one relay (2.3) per quadrature cell of (2.10), switching up
//! when the effective field E + E_I reaches E_c and down when it reaches −E_c.
//!
//! Cell (i, j) switches up at a_ij = E_ci − E_Ij and down at d_ij = −E_ci − E_Ij. Both fall
//! as E_Ij grows, so along each coercive row the relays switch up from the top of the
//! interaction axis and down from the bottom: the dipole fractions of a row are always
//! non-decreasing in E_I ("up above one boundary, down below it"). Two pointers per row
//! (first cell that is not fully down, one past the last cell that is not fully up) make
//! `forward` cost O(rows + switching cells), and the exact inverse walks the switching
//! events in field order with a heap of rows, O(rows + switches·log rows).
//!
//! Along a monotone path P(E) is piecewise linear with slope Σw/η and jumps 2P_R·w·(1 − x) at
//! the switching fields, so the exact inverse is exact to rounding between the jumps; a target
//! inside a jump returns the switching field and the residual (the "jump floor").
//!
//! ```
//! use plant::{ActuatorParams, Hem, InverseMethod};
//! let mut hem = Hem::new(&ActuatorParams::table_2_1()).unwrap(); // 8 × 8 relays
//! let inv = hem.inverse(0.01, 1e-3, InverseMethod::Exact).unwrap();
//! // exact between jumps; inside a jump the residual is at most the largest jump
//! assert!(inv.residual.abs() <= hem.jump_floor());
//! assert_eq!(hem.state_len(), 8 * 8 + 1);
//! ```

use super::error::HemError;
use super::params::{ActuatorParams, InitialState};
use super::state::{initial_fraction, next_above, next_below, poling_field, sum4, Grid, Sum4};

#[derive(Clone, Debug)]
pub struct GridKernel {
    pub grid: Grid,
    remanence: f64,
    inv_eta: f64,
    /// a_ij = E_ci − E_Ij, decreasing in j.
    up_field: Vec<f64>,
    /// d_ij = −E_ci − E_Ij, decreasing in j.
    down_field: Vec<f64>,
    /// x₊ per cell, non-decreasing in j within a row.
    x: Vec<f64>,
    /// Cells j ≥ upper[i] of row i are fully up.
    upper: Vec<u32>,
    /// Cells j < lower[i] of row i are fully down.
    lower: Vec<u32>,
    /// P_R Σ_j w_ij (2x_ij − 1) of each row, a function of (lower, upper, x) alone so that an
    /// imported state continues bit-identically: with the prefix sums Σ_{j<l} w and suffix
    /// sums Σ_{j≥u} w it is P_R(suffix(u) − prefix(l) + Σ_{l≤j<u} w(2x − 1)), O(1) for the
    /// binary rows every relay history produces.
    row: Vec<f64>,
    prefix: Vec<f64>,
    suffix: Vec<f64>,
    slope: f64,
    offset: f64,
    field: f64,
    pol: f64,
    heap: Vec<(f64, u32)>,
    ptr: Vec<u32>,
    /// Next up-switching field of each row (+∞ if the row is all up) and next down-switching
    /// field (−∞ if all down), cached contiguously so `forward` and the inverse scan them.
    next_up: Vec<f64>,
    next_down: Vec<f64>,
    scan: Vec<f64>,
}

/// The exact inverse scans the rows' next switching fields for the smallest, event by event;
/// a control-rate step crosses a few. Beyond this many events the heap walk takes over.
const SCAN_EVENTS: usize = 8;

impl GridKernel {
    pub fn new(p: &ActuatorParams) -> GridKernel {
        let grid = Grid::new(p);
        let (nc, ni) = (grid.nc(), grid.ni());
        let mut up_field = vec![0.0; nc * ni];
        let mut down_field = vec![0.0; nc * ni];
        for i in 0..nc {
            for j in 0..ni {
                up_field[i * ni + j] = grid.ec[i] - grid.ei[j];
                down_field[i * ni + j] = -grid.ec[i] - grid.ei[j];
            }
        }
        let mut k = GridKernel {
            grid,
            remanence: p.remanence,
            inv_eta: 1.0 / p.reciprocal_slope,
            up_field,
            down_field,
            x: vec![0.0; nc * ni],
            upper: vec![0; nc],
            lower: vec![0; nc],
            row: vec![0.0; nc],
            prefix: vec![0.0; nc * (ni + 1)],
            suffix: vec![0.0; nc * (ni + 1)],
            slope: 0.0,
            offset: 0.0,
            field: 0.0,
            pol: 0.0,
            heap: Vec::with_capacity(nc),
            ptr: vec![0; nc],
            next_up: vec![0.0; nc],
            next_down: vec![0.0; nc],
            scan: vec![0.0; nc],
        };
        let row_w: Vec<f64> = (0..nc)
            .map(|i| k.grid.w[i * ni..(i + 1) * ni].iter().sum())
            .collect();
        let poling = poling_field(p, &k.grid.ec, &row_w);
        k.set_initial(p.initial_state, poling);
        k
    }

    pub fn set_initial(&mut self, state: InitialState, poling: f64) {
        let ni = self.grid.ni();
        for i in 0..self.grid.nc() {
            for j in 0..ni {
                self.x[i * ni + j] =
                    initial_fraction(state, self.grid.ec[i], self.grid.ei[j], poling);
            }
        }
        self.field = 0.0;
        self.refresh();
    }

    /// Recomputes everything derived from (weights, x, field).
    pub fn refresh(&mut self) {
        let ni = self.grid.ni();
        self.slope = self.grid.w.iter().sum::<f64>() * self.inv_eta;
        self.offset = self
            .grid
            .w
            .chunks(ni)
            .map(|r| r.iter().zip(&self.grid.ei).map(|(w, e)| w * e).sum::<f64>())
            .sum::<f64>()
            * self.inv_eta;
        for i in 0..self.grid.nc() {
            let w = &self.grid.w[i * ni..(i + 1) * ni];
            let b = i * (ni + 1);
            self.prefix[b] = 0.0;
            for (j, &wj) in w.iter().enumerate() {
                self.prefix[b + j + 1] = self.prefix[b + j] + wj;
            }
            self.suffix[b + ni] = 0.0;
            for (j, &wj) in w.iter().enumerate().rev() {
                self.suffix[b + j] = self.suffix[b + j + 1] + wj;
            }
            let r = &self.x[i * ni..(i + 1) * ni];
            self.upper[i] = r.iter().rposition(|&x| x < 1.0).map_or(0, |j| j as u32 + 1);
            self.lower[i] = r
                .iter()
                .position(|&x| x > 0.0)
                .map_or(ni as u32, |j| j as u32);
            self.recompute_row(i);
            self.update_next(i);
        }
        self.pol = self.total(self.field);
    }

    #[inline]
    fn recompute_row(&mut self, i: usize) {
        let ni = self.grid.ni();
        let (l, u) = (self.lower[i] as usize, self.upper[i] as usize);
        let b = i * (ni + 1);
        let mut s = self.suffix[b + u] - self.prefix[b + l];
        for j in l..u {
            s += self.grid.w[i * ni + j] * (2.0 * self.x[i * ni + j] - 1.0);
        }
        self.row[i] = self.remanence * s;
    }

    /// (2.10) with (2.3): P = Σ w_ij [(E + E_Ij)/η + P_R(2x_ij − 1)].
    #[inline]
    fn total(&self, e: f64) -> f64 {
        (self.slope * e + self.offset) + sum4(&self.row)
    }

    pub fn polarization(&self) -> f64 {
        self.pol
    }

    pub fn field(&self) -> f64 {
        self.field
    }

    pub fn slope(&self) -> f64 {
        self.slope
    }

    /// Largest jump of P(E): 2·P_R·max w_ij. No inverse can do better on this grid.
    pub fn jump_floor(&self) -> f64 {
        2.0 * self.remanence * self.grid.w.iter().fold(0.0f64, |m, &w| m.max(w))
    }

    #[inline]
    fn update_next(&mut self, i: usize) {
        let ni = self.grid.ni();
        let (u, l) = (self.upper[i] as usize, self.lower[i] as usize);
        self.next_up[i] = if u > 0 {
            self.up_field[i * ni + u - 1]
        } else {
            f64::INFINITY
        };
        self.next_down[i] = if l < ni {
            self.down_field[i * ni + l]
        } else {
            f64::NEG_INFINITY
        };
    }

    pub fn forward(&mut self, e: f64) -> f64 {
        for i in 0..self.grid.nc() {
            if self.next_up[i] <= e || self.next_down[i] >= e {
                self.switch_row(i, e);
            }
        }
        self.field = e;
        self.pol = self.total(e);
        self.pol
    }

    /// Applies the relay rule at field e to row i (some relay of it switches).
    fn switch_row(&mut self, i: usize, e: f64) {
        let ni = self.grid.ni();
        let base = i * ni;
        let mut u = self.upper[i] as usize;
        let mut l = self.lower[i] as usize;
        let mut up = false;
        while u > 0 && self.up_field[base + u - 1] <= e {
            u -= 1;
            self.x[base + u] = 1.0;
            up = true;
        }
        if up {
            l = l.min(u);
        }
        let mut down = false;
        while l < ni && self.down_field[base + l] >= e {
            self.x[base + l] = 0.0;
            l += 1;
            down = true;
        }
        if down {
            u = u.max(l);
        }
        self.upper[i] = u as u32;
        self.lower[i] = l as u32;
        self.recompute_row(i);
        self.update_next(i);
    }

    /// P after `forward(e)` without changing the state: the full cell-by-cell evaluation of
    /// (2.10) that the seed's step inverse repeats at every trial field (O(N_c·N_I)). Each
    /// row's sum is formed as in `recompute_row`, so the result equals `forward(e)` bit for bit.
    pub fn evaluate(&self, e: f64) -> f64 {
        let ni = self.grid.ni();
        let mut p = Sum4::default();
        for i in 0..self.grid.nc() {
            let b = i * ni;
            let (mut l, mut u) = (ni, 0);
            for j in 0..ni {
                let x = self.switched(b + j, e);
                if x > 0.0 && l == ni {
                    l = j;
                }
                if x < 1.0 {
                    u = j + 1;
                }
            }
            let pb = i * (ni + 1);
            let mut s = self.suffix[pb + u] - self.prefix[pb + l];
            for j in l..u {
                s += self.grid.w[b + j] * (2.0 * self.switched(b + j, e) - 1.0);
            }
            p.add(self.remanence * s);
        }
        (self.slope * e + self.offset) + p.total()
    }

    /// x₊ of cell k after the relay rule (2.3) at field e.
    #[inline(always)]
    fn switched(&self, k: usize, e: f64) -> f64 {
        if self.up_field[k] <= e {
            1.0
        } else if self.down_field[k] >= e {
            0.0
        } else {
            self.x[k]
        }
    }

    /// The field that takes P to `target` along the monotone path from the current field,
    /// clamped to ±e_max; `true` when clamped. Does not change the state.
    pub fn solve_exact(&mut self, target: f64, e_max: f64) -> (f64, bool) {
        if target > self.pol {
            self.scan_solve(target, e_max, true)
                .unwrap_or_else(|| self.solve_up(target, e_max))
        } else if target < self.pol {
            self.scan_solve(target, e_max, false)
                .unwrap_or_else(|| self.solve_down(target, e_max))
        } else {
            (self.field.clamp(-e_max, e_max), self.field.abs() > e_max)
        }
    }

    /// The exact solve when few relays switch: P is linear with slope s between jumps; find
    /// the next switching field by scanning the rows' cached next fields, jump, repeat.
    /// `None` after SCAN_EVENTS events (the heap walk then takes over).
    fn scan_solve(&mut self, target: f64, e_max: f64, up: bool) -> Option<(f64, bool)> {
        let ni = self.grid.ni();
        let s = self.slope;
        let sign = if up { 1.0 } else { -1.0 };
        // ξ = sign·E and q = sign·P increase along the path
        if up {
            self.scan.copy_from_slice(&self.next_up);
            self.ptr.copy_from_slice(&self.upper);
        } else {
            for (d, n) in self.scan.iter_mut().zip(&self.next_down) {
                *d = -n;
            }
            self.ptr.copy_from_slice(&self.lower);
        }
        let mut xi = sign * self.field;
        let mut q = sign * self.pol;
        let qt = sign * target;
        for _ in 0..SCAN_EVENTS {
            let (next, i) = argmin(&self.scan);
            if next > xi {
                // all relays at xi have switched: the target lay inside that jump?
                if q >= qt {
                    return Some((sign * xi, false));
                }
                let stop = next.min(e_max);
                let q_stop = q + s * (stop - xi);
                if q_stop >= qt {
                    let mut sol = xi + (qt - q) / s;
                    if sol >= next {
                        sol = next_below(next);
                    }
                    return Some((sign * sol.clamp(xi.min(stop), stop), false));
                }
                if next > e_max {
                    return Some((sign * e_max, true));
                }
                xi = next;
                q = q_stop;
            }
            let p = self.ptr[i] as usize;
            if up {
                let k = i * ni + p - 1;
                q += 2.0 * self.remanence * self.grid.w[k] * (1.0 - self.x[k]);
                self.ptr[i] = (p - 1) as u32;
                self.scan[i] = if p > 1 {
                    self.up_field[k - 1]
                } else {
                    f64::INFINITY
                };
            } else {
                let k = i * ni + p;
                q += 2.0 * self.remanence * self.grid.w[k] * self.x[k];
                self.ptr[i] = (p + 1) as u32;
                self.scan[i] = if p + 1 < ni {
                    -self.down_field[k + 1]
                } else {
                    f64::INFINITY
                };
            }
        }
        None
    }

    fn solve_up(&mut self, target: f64, e_max: f64) -> (f64, bool) {
        let ni = self.grid.ni();
        let s = self.slope;
        self.heap.clear();
        for i in 0..self.grid.nc() {
            let u = self.upper[i];
            self.ptr[i] = u;
            if u > 0 {
                self.heap
                    .push((self.up_field[i * ni + u as usize - 1], i as u32));
            }
        }
        heapify(&mut self.heap);
        let mut e = self.field;
        let mut p = self.pol;
        loop {
            let next = self.heap.first().map_or(f64::INFINITY, |h| h.0);
            let stop = next.min(e_max);
            let p_stop = p + s * (stop - e);
            if p_stop >= target {
                // Between jumps P is linear: solve it, staying short of the next switch.
                let mut sol = e + (target - p) / s;
                if sol >= next {
                    sol = next_below(next);
                }
                return (sol.clamp(e.min(stop), stop), false);
            }
            if next > e_max {
                return (e_max, true);
            }
            e = next;
            p = p_stop;
            while let Some(&(key, row)) = self.heap.first() {
                if key != next {
                    break;
                }
                let i = row as usize;
                let j = self.ptr[i] as usize - 1;
                p += 2.0 * self.remanence * self.grid.w[i * ni + j] * (1.0 - self.x[i * ni + j]);
                self.ptr[i] = j as u32;
                if j > 0 {
                    replace_top(&mut self.heap, (self.up_field[i * ni + j - 1], row));
                } else {
                    pop_top(&mut self.heap);
                }
            }
            if p >= target {
                return (next, false);
            }
        }
    }

    fn solve_down(&mut self, target: f64, e_max: f64) -> (f64, bool) {
        let ni = self.grid.ni();
        let s = self.slope;
        self.heap.clear();
        for i in 0..self.grid.nc() {
            let l = self.lower[i];
            self.ptr[i] = l;
            if (l as usize) < ni {
                // min-heap on −d: the largest down-switching field first.
                self.heap
                    .push((-self.down_field[i * ni + l as usize], i as u32));
            }
        }
        heapify(&mut self.heap);
        let mut e = self.field;
        let mut p = self.pol;
        loop {
            let next = self.heap.first().map_or(f64::NEG_INFINITY, |h| -h.0);
            let stop = next.max(-e_max);
            let p_stop = p + s * (stop - e);
            if p_stop <= target {
                let mut sol = e + (target - p) / s;
                if sol <= next {
                    sol = next_above(next);
                }
                return (sol.clamp(stop, e.max(stop)), false);
            }
            if next < -e_max {
                return (-e_max, true);
            }
            e = next;
            p = p_stop;
            while let Some(&(key, row)) = self.heap.first() {
                if -key != next {
                    break;
                }
                let i = row as usize;
                let j = self.ptr[i] as usize;
                p -= 2.0 * self.remanence * self.grid.w[i * ni + j] * self.x[i * ni + j];
                self.ptr[i] = j as u32 + 1;
                if j + 1 < ni {
                    replace_top(&mut self.heap, (-self.down_field[i * ni + j + 1], row));
                } else {
                    pop_top(&mut self.heap);
                }
            }
            if p <= target {
                return (next, false);
            }
        }
    }

    pub fn state_len(&self) -> usize {
        self.x.len() + 1
    }

    pub fn export_state(&self, out: &mut [f64]) {
        let n = self.x.len();
        out[..n].copy_from_slice(&self.x);
        out[n] = self.field;
    }

    /// Accepts only states a relay history can produce: fractions in [0, 1], non-decreasing
    /// along the interaction axis, relays beyond their switching field switched.
    pub fn import_state(&mut self, s: &[f64]) -> Result<(), HemError> {
        let n = self.x.len();
        let ni = self.grid.ni();
        let e = s[n];
        if !e.is_finite() {
            return Err(HemError::InvalidState {
                index: n,
                value: e,
                reason: "the field must be finite",
            });
        }
        for (k, &x) in s[..n].iter().enumerate() {
            if !(0.0..=1.0).contains(&x) {
                return Err(HemError::InvalidState {
                    index: k,
                    value: x,
                    reason: "a dipole fraction must be in [0, 1]",
                });
            }
            if k % ni > 0 && x < s[k - 1] {
                return Err(HemError::InvalidState {
                    index: k,
                    value: x,
                    reason: "fractions must not decrease along the interaction axis (boundary property of the relay)",
                });
            }
            if self.up_field[k] <= e && x != 1.0 {
                return Err(HemError::InvalidState {
                    index: k,
                    value: x,
                    reason: "this relay is beyond its up-switching field and must be up",
                });
            }
            if self.down_field[k] >= e && x != 0.0 {
                return Err(HemError::InvalidState {
                    index: k,
                    value: x,
                    reason: "this relay is beyond its down-switching field and must be down",
                });
            }
        }
        self.x.copy_from_slice(&s[..n]);
        self.field = e;
        self.refresh();
        Ok(())
    }

    /// The relay polarization of every cell at the current state (for the Galerkin regressor).
    #[inline]
    pub fn cell_kernel(&self, i: usize, j: usize) -> f64 {
        let ni = self.grid.ni();
        (self.field + self.grid.ei[j]) * self.inv_eta
            + self.remanence * (2.0 * self.x[i * ni + j] - 1.0)
    }
}

// A small allocation-free binary min-heap on (key, row) in a preallocated Vec.

fn heapify(h: &mut [(f64, u32)]) {
    let n = h.len();
    for i in (0..n / 2).rev() {
        sift_down(h, i);
    }
}

fn sift_down(h: &mut [(f64, u32)], mut i: usize) {
    let n = h.len();
    loop {
        let l = 2 * i + 1;
        if l >= n {
            return;
        }
        let r = l + 1;
        let c = if r < n && h[r].0 < h[l].0 { r } else { l };
        if h[c].0 < h[i].0 {
            h.swap(c, i);
            i = c;
        } else {
            return;
        }
    }
}

fn replace_top(h: &mut [(f64, u32)], v: (f64, u32)) {
    h[0] = v;
    sift_down(h, 0);
}

fn pop_top(h: &mut Vec<(f64, u32)>) {
    let last = h.pop().expect("non-empty heap");
    if !h.is_empty() {
        h[0] = last;
        sift_down(h, 0);
    }
}

/// (smallest value, its first index): four independent min chains, then the index.
#[inline]
fn argmin(v: &[f64]) -> (f64, usize) {
    let mut m = [f64::INFINITY; 4];
    let chunks = v.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..4 {
            m[l] = if c[l] < m[l] { c[l] } else { m[l] };
        }
    }
    for (l, &r) in rest.iter().enumerate() {
        m[l] = if r < m[l] { r } else { m[l] };
    }
    let min = m[0].min(m[1]).min(m[2].min(m[3]));
    (min, v.iter().position(|&x| x == min).unwrap_or(0))
}
