//! The projection operator of Def. 5.15 under adversarial inputs.

use controllers::projection::Projection;
use proptest::prelude::*;

fn big() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e3..1e3f64,
        -1e12..1e12f64,
        Just(0.0),
        Just(1e300),
        Just(-1e300),
    ]
}

#[derive(Debug, Clone)]
enum SetSpec {
    Box([f64; 2], [f64; 2]),
    Ball([f64; 2], f64),
}

fn set() -> impl Strategy<Value = (SetSpec, f64)> {
    let bx = (-50.0..50.0f64, -50.0..50.0f64, 0.01..60.0f64, 0.01..60.0f64)
        .prop_map(|(a, b, w, h)| SetSpec::Box([a, b], [a + w, b + h]));
    let ball = (-50.0..50.0f64, -50.0..50.0f64, 0.01..60.0f64)
        .prop_map(|(a, b, r)| SetSpec::Ball([a, b], r));
    (prop_oneof![bx, ball], 0.01..2.0f64)
}

fn make(spec: &SetSpec, eps: f64) -> Projection<2> {
    match spec {
        SetSpec::Box(lo, hi) => Projection::new_box(*lo, *hi, eps),
        SetSpec::Ball(c, r) => Projection::new_ball(*c, *r, eps),
    }
}

/// A point of the set from two numbers in [0, 1].
fn point_in(spec: &SetSpec, u: f64, v: f64) -> [f64; 2] {
    match spec {
        SetSpec::Box(lo, hi) => [lo[0] + u * (hi[0] - lo[0]), lo[1] + v * (hi[1] - lo[1])],
        SetSpec::Ball(c, r) => {
            let rr = r * u.sqrt();
            let a = std::f64::consts::TAU * v;
            [c[0] + rr * a.cos(), c[1] + rr * a.sin()]
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Whatever the pushes and step sizes, θ̂ never leaves Ω₁ (the configured set).
    #[test]
    fn estimate_stays_in_the_set(
        (spec, eps) in set(),
        start in (0.0..=1.0f64, 0.0..=1.0f64),
        pushes in prop::collection::vec((big(), big(), prop_oneof![0.0..1.0f64, 0.0..1e6f64]), 1..60),
    ) {
        let p = make(&spec, eps);
        let mut theta = point_in(&spec, start.0, start.1);
        prop_assert!(p.contains(&theta));
        for (y0, y1, g) in pushes {
            p.step(&mut theta, &[y0, y1], g);
            prop_assert!(theta.iter().all(|t| t.is_finite()));
            prop_assert!(p.contains(&theta), "left the set: {theta:?} after push ({y0}, {y1}) gain {g}");
        }
    }

    /// Def. 5.15's key property: for θ* in Ω₀ (f ≤ 0), (θ − θ*)ᵀ(Proj(θ, y) − y) ≤ 0, which is
    /// what makes the projection harmless in the Lyapunov argument (5.20).
    #[test]
    fn projection_never_points_away_from_the_inner_set(
        (spec, eps) in set(),
        at in (0.0..=1.0f64, 0.0..=1.0f64),
        star in (0.0..=1.0f64, 0.0..=1.0f64),
        y in (-1e3..1e3f64, -1e3..1e3f64),
    ) {
        let p = make(&spec, eps);
        let theta = point_in(&spec, at.0, at.1);
        // θ* in Ω₀: shrink the sample towards the centre by 1/√(1+ε)
        let outer = point_in(&spec, star.0, star.1);
        let centre = point_in(&spec, 0.5, 0.5);
        let centre = match &spec { SetSpec::Ball(c, _) => *c, _ => centre };
        let s = 1.0 / (1.0 + eps).sqrt();
        let theta_star = [centre[0] + s * (outer[0] - centre[0]), centre[1] + s * (outer[1] - centre[1])];
        let mut out = [0.0; 2];
        p.project(&theta, &[y.0, y.1], &mut out);
        let d = (theta[0] - theta_star[0]) * (out[0] - y.0) + (theta[1] - theta_star[1]) * (out[1] - y.1);
        let scale = 1e-9 * (1.0 + y.0.abs() + y.1.abs()) * (1.0 + theta[0].abs() + theta[1].abs() + theta_star[0].abs() + theta_star[1].abs());
        prop_assert!(d <= scale, "(θ−θ*)ᵀ(Proj−y) = {d}");
    }

    /// Inside Ω₀ the operator is the identity.
    #[test]
    fn identity_inside(
        (spec, eps) in set(),
        at in (0.0..=1.0f64, 0.0..=1.0f64),
        y in (-1e6..1e6f64, -1e6..1e6f64),
    ) {
        let p = make(&spec, eps);
        let outer = point_in(&spec, at.0, at.1);
        let centre = match &spec { SetSpec::Ball(c, _) => *c, _ => point_in(&spec, 0.5, 0.5) };
        let s = 0.999 / (1.0 + eps).sqrt();
        let theta = [centre[0] + s * (outer[0] - centre[0]), centre[1] + s * (outer[1] - centre[1])];
        let mut out = [0.0; 2];
        p.project(&theta, &[y.0, y.1], &mut out);
        prop_assert_eq!(out, [y.0, y.1]);
    }
}

#[test]
fn non_finite_push_changes_nothing() {
    let p = Projection::<2>::new_box([0.0, 0.0], [25.0, 25.0], 0.1);
    let mut theta = [3.0, 4.0];
    p.step(&mut theta, &[f64::NAN, 1.0], 1.0);
    p.step(&mut theta, &[f64::INFINITY, 1.0], 1.0);
    assert_eq!(theta, [3.0, 4.0]);
}
