//! The projection operator of Definition 5.15 on a box or a ball, and its discrete step.
//!
//! Def. 5.15 uses f(θ) = (θᵀθ − θ_max²)/(ε θ_max²) (erratum 7): Ω₀ = {f ≤ 0} is the ball of
//! radius θ_max and Ω₁ = {f ≤ 1} the ball of radius θ_max·√(1+ε). We let the configured set
//! be Ω₁ — the set the estimate must never leave — so θ_max = R/√(1+ε) with R the configured
//! radius (centred at `center`; the seed's ball is centred at 0). A box is the product of
//! one-dimensional sets, each with its own f_i on the interval [lower_i, upper_i].
//!
//! The continuous flow θ̇ = Γ Proj(θ, y) keeps Ω₁ invariant, a finite Euler step need not:
//! after the step the estimate is clamped onto Ω₁ (nearest point), which changes nothing
//! whenever the step is small enough for the continuous argument to hold.
//!
//! ```
//! use controllers::projection::Projection;
//! let p = Projection::<2>::new_box([0.0, 0.0], [20.0, 20.0], 0.1);
//! let mut theta = [19.99, 10.0];
//! p.step(&mut theta, &[1e9, 0.0], 1e-3); // a huge push outwards
//! assert!(p.contains(&theta));
//! ```

/// A convex compact parameter set with the Def. 5.15 projection.
#[derive(Clone, Debug, PartialEq)]
pub struct Projection<const N: usize> {
    shape: Shape<N>,
    tolerance: f64,
}

#[derive(Clone, Debug, PartialEq)]
enum Shape<const N: usize> {
    /// per component: centre c_i, Ω₀ half-width ρ_i (Ω₁ half-width ρ_i √(1+ε)), bounds.
    Box {
        center: [f64; N],
        inner_half: [f64; N],
        lower: [f64; N],
        upper: [f64; N],
    },
    Ball {
        center: [f64; N],
        inner_radius: f64,
        radius: f64,
    },
}

impl<const N: usize> Projection<N> {
    /// Box [lower, upper] (component-wise, lower < upper) as Ω₁; `tolerance` is ε_θ > 0.
    pub fn new_box(lower: [f64; N], upper: [f64; N], tolerance: f64) -> Self {
        let mut center = [0.0; N];
        let mut inner_half = [0.0; N];
        for i in 0..N {
            center[i] = 0.5 * (lower[i] + upper[i]);
            inner_half[i] = 0.5 * (upper[i] - lower[i]) / (1.0 + tolerance).sqrt();
        }
        Projection {
            shape: Shape::Box {
                center,
                inner_half,
                lower,
                upper,
            },
            tolerance,
        }
    }

    /// Ball ‖θ − center‖ ≤ radius as Ω₁.
    pub fn new_ball(center: [f64; N], radius: f64, tolerance: f64) -> Self {
        Projection {
            shape: Shape::Ball {
                center,
                inner_radius: radius / (1.0 + tolerance).sqrt(),
                radius,
            },
            tolerance,
        }
    }

    /// ε_θ of Def. 5.15.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// Whether θ lies in Ω₁ (with a relative slack of 1e-12 for rounding at the boundary).
    pub fn contains(&self, theta: &[f64; N]) -> bool {
        match &self.shape {
            Shape::Box { lower, upper, .. } => (0..N).all(|i| {
                let slack = 1e-12 * (upper[i] - lower[i]);
                theta[i] >= lower[i] - slack && theta[i] <= upper[i] + slack
            }),
            Shape::Ball { center, radius, .. } => {
                let d2: f64 = (0..N).map(|i| (theta[i] - center[i]).powi(2)).sum();
                d2.sqrt() <= radius * (1.0 + 1e-12)
            }
        }
    }

    /// L = max over the set of Σ|θ_i| (eq. 5.10). Box: Σ max(|lo_i|, |hi_i|); ball centred at
    /// c with radius R: ‖c‖₁ + R√N (the ℓ₁ norm is maximised along a sign vector).
    pub fn l1_bound(&self) -> f64 {
        match &self.shape {
            Shape::Box { lower, upper, .. } => {
                (0..N).map(|i| lower[i].abs().max(upper[i].abs())).sum()
            }
            Shape::Ball { center, radius, .. } => {
                center.iter().map(|c| c.abs()).sum::<f64>() + radius * (N as f64).sqrt()
            }
        }
    }

    /// Points that cover the set for design checks: the vertices, a grid on the faces and
    /// the interior (box, `n` per axis) or `n` rings (ball, only for N = 1 or 2 dense;
    /// higher N falls back to axis points).
    pub fn sample_points(&self, n: usize) -> Vec<[f64; N]> {
        let n = n.max(2);
        let mut out = Vec::new();
        match &self.shape {
            Shape::Box { lower, upper, .. } => {
                let total = n.pow(N as u32);
                for idx in 0..total {
                    let mut p = [0.0; N];
                    let mut r = idx;
                    for i in 0..N {
                        let j = r % n;
                        r /= n;
                        p[i] = lower[i] + (upper[i] - lower[i]) * j as f64 / (n - 1) as f64;
                    }
                    out.push(p);
                }
            }
            Shape::Ball { center, radius, .. } => {
                out.push(*center);
                if N == 2 {
                    for ring in 1..=n {
                        let rr = radius * ring as f64 / n as f64;
                        for a in 0..(8 * n) {
                            let ang = std::f64::consts::TAU * a as f64 / (8 * n) as f64;
                            let mut p = *center;
                            p[0] += rr * ang.cos();
                            p[1] += rr * ang.sin();
                            out.push(p);
                        }
                    }
                } else {
                    for i in 0..N {
                        for s in [-1.0, 1.0] {
                            let mut p = *center;
                            p[i] += s * radius;
                            out.push(p);
                        }
                    }
                }
            }
        }
        out
    }

    /// Proj(θ, y) of Def. 5.15, written into `out`.
    pub fn project(&self, theta: &[f64; N], y: &[f64; N], out: &mut [f64; N]) {
        let eps = self.tolerance;
        match &self.shape {
            Shape::Box {
                center, inner_half, ..
            } => {
                for i in 0..N {
                    let d = theta[i] - center[i];
                    let rho2 = inner_half[i] * inner_half[i];
                    let f = (d * d - rho2) / (eps * rho2);
                    let grad = 2.0 * d / (eps * rho2);
                    out[i] = if f > 0.0 && grad * y[i] > 0.0 {
                        // y − ∇f/‖∇f‖ ⟨∇f/‖∇f‖, y⟩ f, in one dimension: y (1 − f)
                        y[i] * (1.0 - f)
                    } else {
                        y[i]
                    };
                }
            }
            Shape::Ball {
                center,
                inner_radius,
                ..
            } => {
                let rho2 = inner_radius * inner_radius;
                let mut d2 = 0.0;
                let mut gy = 0.0;
                for i in 0..N {
                    let d = theta[i] - center[i];
                    d2 += d * d;
                    gy += d * y[i];
                }
                let f = (d2 - rho2) / (eps * rho2);
                // ∇f = 2(θ − c)/(ε ρ²) is parallel to θ − c; the unit vector is (θ − c)/‖θ − c‖.
                if f > 0.0 && gy > 0.0 && d2 > 0.0 {
                    for i in 0..N {
                        let d = theta[i] - center[i];
                        out[i] = y[i] - d * (gy / d2) * f;
                    }
                } else {
                    out.copy_from_slice(y);
                }
            }
        }
    }

    /// One Euler step θ ← θ + dt·Γ·Proj(θ, y) with `gain_dt` = Γ·dt, then the clamp onto Ω₁.
    /// A non-finite y leaves θ unchanged.
    pub fn step(&self, theta: &mut [f64; N], y: &[f64; N], gain_dt: f64) {
        if !y.iter().all(|v| v.is_finite()) {
            return;
        }
        let mut p = [0.0; N];
        self.project(theta, y, &mut p);
        for i in 0..N {
            theta[i] += gain_dt * p[i];
        }
        self.clamp(theta);
    }

    /// Nearest point of Ω₁.
    pub fn clamp(&self, theta: &mut [f64; N]) {
        match &self.shape {
            Shape::Box { lower, upper, .. } => {
                for i in 0..N {
                    // NaN would survive f64::clamp; a non-finite estimate goes to the centre.
                    theta[i] = if theta[i].is_finite() {
                        theta[i].clamp(lower[i], upper[i])
                    } else {
                        0.5 * (lower[i] + upper[i])
                    };
                }
            }
            Shape::Ball { center, radius, .. } => {
                if !theta.iter().all(|v| v.is_finite()) {
                    *theta = *center;
                    return;
                }
                let d2: f64 = (0..N).map(|i| (theta[i] - center[i]).powi(2)).sum();
                if d2 > radius * radius {
                    let s = radius / d2.sqrt();
                    for i in 0..N {
                        theta[i] = center[i] + (theta[i] - center[i]) * s;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_omega0_is_identity() {
        let p = Projection::<2>::new_box([0.0, 0.0], [20.0, 20.0], 0.1);
        let mut out = [0.0; 2];
        p.project(&[10.0, 10.0], &[3.0, -4.0], &mut out);
        assert_eq!(out, [3.0, -4.0]);
    }

    #[test]
    fn on_the_outer_boundary_outward_motion_stops() {
        // f = 1 on ∂Ω₁: the outward component is scaled by (1 − f) = 0.
        let p = Projection::<1>::new_box([-1.0], [1.0], 0.2);
        let mut out = [0.0];
        p.project(&[1.0], &[5.0], &mut out);
        assert!(out[0].abs() < 1e-12, "{out:?}");
        // inward motion is free
        p.project(&[1.0], &[-5.0], &mut out);
        assert_eq!(out[0], -5.0);
    }

    #[test]
    fn ball_projection_is_tangential_at_the_outer_boundary() {
        let p = Projection::<2>::new_ball([0.0, 0.0], 2.0, 0.5);
        let theta = [2.0, 0.0];
        let mut out = [0.0; 2];
        p.project(&theta, &[1.0, 1.0], &mut out);
        assert!(
            out[0].abs() < 1e-12 && (out[1] - 1.0).abs() < 1e-12,
            "{out:?}"
        );
    }

    #[test]
    fn l1_bounds() {
        assert_eq!(
            Projection::<2>::new_box([0.0, 0.0], [25.0, 25.0], 0.1).l1_bound(),
            50.0
        );
        assert_eq!(
            Projection::<2>::new_box([-3.0, 0.0], [1.0, 2.0], 0.1).l1_bound(),
            5.0
        );
        let b = Projection::<2>::new_ball([1.0, -1.0], 2.0, 0.1).l1_bound();
        assert!((b - (2.0 + 2.0 * 2f64.sqrt())).abs() < 1e-12);
    }
}
