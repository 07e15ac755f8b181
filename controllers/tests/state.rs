//! export_state → import_state into a fresh controller continues bit-identically, for every
//! kind; malformed states are refused.

mod common;

use common::{load, Scenario};
use controllers::{build, ControllerKind, Observation, OpenLoopInput, StateError};
use plant::simulator::PlantSimulator;

/// Drives the plant with `a` for `n1` periods, hands its state to a fresh `b`, then feeds both
/// the same samples for `n2` periods and compares every command bit for bit.
fn handover(s: &Scenario, n1: usize, n2: usize) {
    let dt = 1.0 / s.rate_hz;
    let mut a = build(&s.controller, dt, &s.reference).unwrap();
    let mut b = build(&s.controller, dt, &s.reference).unwrap();
    let mut sim = PlantSimulator::new(&s.plant, dt).unwrap();
    let mut m = sim.measurement();
    let obs = |seq: usize, m: &plant::simulator::Measurement| Observation {
        seq: seq as u64,
        t: m.t,
        r: s.reference.value(m.t),
        y: m.y,
        ydot: m.ydot,
        u_measured: m.u_measured,
    };
    for k in 0..n1 {
        let c = a.step(&obs(k, &m));
        m = sim.step(Some(c.v));
    }
    let mut state = vec![0.0; a.state_len()];
    a.export_state(&mut state);
    b.import_state(&state).unwrap();
    let mut again = vec![0.0; b.state_len()];
    b.export_state(&mut again);
    assert_eq!(
        state.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        again.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        "{}: re-export differs",
        s.name
    );
    for k in n1..n1 + n2 {
        let o = obs(k, &m);
        let ca = a.step(&o);
        let cb = b.step(&o);
        for (x, y, what) in [
            (ca.v, cb.v, "v"),
            (ca.u_d, cb.u_d, "u_d"),
            (ca.ym, cb.ym, "ym"),
        ] {
            assert_eq!(
                x.to_bits(),
                y.to_bits(),
                "{} {:?} step {k}: {what} {x} vs {y}",
                s.name,
                s.controller.kind
            );
        }
        assert!(
            ca.sigma.to_bits() == cb.sigma.to_bits() || (ca.sigma.is_nan() && cb.sigma.is_nan())
        );
        m = sim.step(Some(ca.v));
    }
}

#[test]
fn every_kind_continues_bit_identically() {
    for name in ["mrac_sine", "l1_cos", "l1_third_order", "backstepping"] {
        handover(&load(name), 1500, 500);
    }
    let mut s = load("mrac_sine");
    s.controller.kind = ControllerKind::Pi;
    s.controller.pi.proportional_gain = 5.0;
    s.controller.pi.integral_gain = 20.0;
    handover(&s, 1500, 500);
    let mut s = load("mrac_sine");
    s.controller.kind = ControllerKind::OpenLoop;
    s.controller.open_loop.input = OpenLoopInput::Inverse;
    handover(&s, 500, 500);
    s.controller.open_loop.input = OpenLoopInput::Field;
    s.controller.inverse = None;
    s.reference = plant::signal::Signal::Constant { value: 1.0e5 };
    handover(&s, 100, 100);
}

#[test]
fn malformed_states_are_refused() {
    let s = load("l1_cos");
    let dt = 1e-3;
    let mut l1 = build(&s.controller, dt, &s.reference).unwrap();
    let mut st = vec![0.0; l1.state_len()];
    l1.export_state(&mut st);
    assert!(matches!(
        l1.import_state(&st[1..]),
        Err(StateError::Length { .. })
    ));
    let mut bad = st.clone();
    bad[3] = f64::NAN;
    assert!(matches!(
        l1.import_state(&bad),
        Err(StateError::NonFinite { index: 3, .. })
    ));
    // an MRAC state into an L1 controller
    let m = load("mrac_sine");
    let mrac = build(&m.controller, dt, &m.reference).unwrap();
    let mut ms = vec![0.0; mrac.state_len()];
    mrac.export_state(&mut ms);
    let mut padded = ms.clone();
    padded.resize(l1.state_len(), 0.0);
    assert!(matches!(
        l1.import_state(&padded),
        Err(StateError::Kind { .. })
    ));
    // a refused import leaves the controller usable and unchanged
    let mut after = vec![0.0; l1.state_len()];
    l1.export_state(&mut after);
    assert_eq!(st, after);
}

#[test]
fn reset_returns_to_the_built_state() {
    let s = load("l1_cos");
    let dt = 1e-3;
    let mut law = build(&s.controller, dt, &s.reference).unwrap();
    let mut fresh = vec![0.0; law.state_len()];
    law.export_state(&mut fresh);
    for k in 0..200 {
        law.step(&Observation {
            seq: k,
            t: k as f64 * dt,
            r: 1.0,
            y: 0.01 * k as f64,
            ydot: 0.1,
            u_measured: f64::NAN,
        });
    }
    law.reset();
    let mut again = vec![0.0; law.state_len()];
    law.export_state(&mut again);
    assert_eq!(fresh, again);
}

/// A sample with NaN changes nothing and repeats the last command.
#[test]
fn non_finite_sample_holds_the_command() {
    for name in ["mrac_sine", "l1_cos", "backstepping"] {
        let s = load(name);
        let mut law = build(&s.controller, 1e-3, &s.reference).unwrap();
        let o = Observation {
            seq: 0,
            t: 0.0,
            r: s.reference.value(0.0),
            y: 0.01,
            ydot: 0.0,
            u_measured: f64::NAN,
        };
        let c = law.step(&o);
        let mut before = vec![0.0; law.state_len()];
        law.export_state(&mut before);
        let c2 = law.step(&Observation {
            y: f64::NAN,
            seq: 1,
            t: 1e-3,
            ..o
        });
        let mut after = vec![0.0; law.state_len()];
        law.export_state(&mut after);
        assert_eq!(c.v, c2.v, "{name}");
        assert_eq!(before, after, "{name}");
    }
}
