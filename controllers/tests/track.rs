//! Tracking mode (bumpless transfer, `ControlLaw::track`): MRAC drives the ch. 4 plant of
//! `configs/l1_vs_mrac.toml`, L1 runs beside it for the warm-up of a cross-kind live swap,
//! then L1 takes over. With tracking L1's predictor, filter and inverse-filter model have
//! run on the applied command; without it (the old shadow: `step` with the command dropped)
//! they ran on L1's own commands, which never reached the plant.

mod common;

use common::{load, Scenario};
use controllers::{build, Applied, ControllerKind, Observation};
use plant::simulator::PlantSimulator;

/// What one MRAC → L1 handover gave.
#[derive(Debug)]
struct Handover {
    /// |v_L1 − v_MRAC| at the switch sample (V/m)
    field_jump: f64,
    /// |u_d,L1 − u_d,MRAC| at the switch sample
    ud_jump: f64,
    /// RMS of y − ym over the first 250 periods after the switch and over the last second
    first_rms: f64,
    last_rms: f64,
}

#[derive(Clone, Copy, PartialEq)]
enum Shadow {
    /// the old shadow: L1 steps on the samples, its commands are dropped
    Step,
    /// tracking with the driving law's u_d
    TrackWithUd,
    /// tracking with the applied field only (what a sensor sample carries)
    TrackFieldOnly,
}

fn rms(e: &[f64]) -> f64 {
    (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
}

/// MRAC drives `drive` periods, L1 shadows the last `shadow` of them, then drives `after`.
fn handover(s: &Scenario, drive: usize, shadow: usize, after: usize, mode: Shadow) -> Handover {
    let dt = 1.0 / s.rate_hz;
    let mut mrac_cfg = s.controller.clone();
    mrac_cfg.kind = ControllerKind::Mrac;
    let mut mrac = build(&mrac_cfg, dt, &s.reference).unwrap();
    let mut l1 = build(&s.controller, dt, &s.reference).unwrap();
    let mut sim = PlantSimulator::new(&s.plant, dt).unwrap();
    let mut m = sim.measurement();
    let obs = |k: usize, m: &plant::simulator::Measurement| Observation {
        seq: k as u64,
        t: m.t,
        r: s.reference.value(m.t),
        y: m.y,
        ydot: m.ydot,
        u_measured: m.u_measured,
    };
    for k in 0..drive {
        let o = obs(k, &m);
        let c = mrac.step(&o);
        if k + shadow >= drive {
            match mode {
                Shadow::Step => {
                    let _ = l1.step(&o);
                }
                Shadow::TrackWithUd => l1.track(&o, &Applied { v: c.v, u_d: c.u_d }),
                Shadow::TrackFieldOnly => l1.track(
                    &o,
                    &Applied {
                        v: c.v,
                        u_d: f64::NAN,
                    },
                ),
            }
        }
        m = sim.step(Some(c.v));
    }
    let o = obs(drive, &m);
    let old = mrac.step(&o);
    let new = l1.step(&o);
    m = sim.step(Some(new.v));
    let mut err = vec![m.y - new.ym];
    for k in drive + 1..drive + after {
        let c = l1.step(&obs(k, &m));
        err.push(m.y - c.ym);
        m = sim.step(Some(c.v));
    }
    let last = (s.rate_hz as usize).min(err.len());
    Handover {
        field_jump: (new.v - old.v).abs(),
        ud_jump: (new.u_d - old.u_d).abs(),
        first_rms: rms(&err[..250]),
        last_rms: rms(&err[err.len() - last..]),
    }
}

/// Plain L1 from t = 0, the same error measure over the same windows.
fn plain_l1(s: &Scenario, drive: usize, after: usize) -> (f64, f64) {
    let dt = 1.0 / s.rate_hz;
    let mut l1 = build(&s.controller, dt, &s.reference).unwrap();
    let mut sim = PlantSimulator::new(&s.plant, dt).unwrap();
    let mut m = sim.measurement();
    let mut err = Vec::new();
    for k in 0..drive + after {
        let c = l1.step(&Observation {
            seq: k as u64,
            t: m.t,
            r: s.reference.value(m.t),
            y: m.y,
            ydot: m.ydot,
            u_measured: m.u_measured,
        });
        m = sim.step(Some(c.v));
        if k >= drive {
            err.push(m.y - c.ym);
        }
    }
    let last = (s.rate_hz as usize).min(err.len());
    (rms(&err[..250]), rms(&err[err.len() - last..]))
}

#[test]
fn tracking_makes_the_mrac_to_l1_switch_bumpless() {
    let s = load("l1_vs_mrac");
    // the runtime test's schedule: MRAC alone 1.5 s, 1000 shadow periods, then L1 for 3 s
    let (drive, shadow, after) = (2500, 1000, 3000);
    let plain = plain_l1(&s, drive, after);
    let no = handover(&s, drive, shadow, after, Shadow::Step);
    let ud = handover(&s, drive, shadow, after, Shadow::TrackWithUd);
    let field = handover(&s, drive, shadow, after, Shadow::TrackFieldOnly);
    eprintln!(
        "plain L1: first 250 {:.5}, last second {:.5}",
        plain.0, plain.1
    );
    eprintln!("no tracking:       {no:?}");
    eprintln!("tracking, u_d:     {ud:?}");
    eprintln!("tracking, field:   {field:?}");
    for (t, what) in [(&ud, "with u_d"), (&field, "field only")] {
        assert!(
            t.field_jump < 0.01 * no.field_jump,
            "{what}: jump {t:?} vs {no:?}"
        );
        assert!(t.ud_jump < 0.01 * no.ud_jump, "{what}: {t:?} vs {no:?}");
        // as good as L1 that drove from t = 0, within a few times
        assert!(
            t.first_rms < 3.0 * plain.0 && t.last_rms < 3.0 * plain.1,
            "{what}: {t:?}, plain L1 {plain:?}"
        );
        assert!(t.last_rms < 0.1 * no.last_rms, "{what}: {t:?} vs {no:?}");
    }
}

/// The first command of `new` after `shadow` periods beside `driver` (which drove from t = 0):
/// |Δu_d| and |Δv| against the driver's command at the switch sample, with tracking and with
/// the old shadow (`step`, commands dropped); and the driver's own |Δu_d| over that period
/// (a tracking law learns the applied command one period late, so that is its floor).
fn first_command_jump(
    s: &Scenario,
    driver: ControllerKind,
    new: ControllerKind,
    tracking: bool,
) -> (f64, f64, f64) {
    let dt = 1.0 / s.rate_hz;
    let mut dc = s.controller.clone();
    dc.kind = driver;
    let mut nc = s.controller.clone();
    nc.kind = new;
    let mut a = build(&dc, dt, &s.reference).unwrap();
    let mut b = build(&nc, dt, &s.reference).unwrap();
    let mut sim = PlantSimulator::new(&s.plant, dt).unwrap();
    let mut m = sim.measurement();
    let mut prev_ud = f64::NAN;
    for k in 0..=2500usize {
        let o = Observation {
            seq: k as u64,
            t: m.t,
            r: s.reference.value(m.t),
            y: m.y,
            ydot: m.ydot,
            u_measured: m.u_measured,
        };
        let c = a.step(&o);
        if k == 2500 {
            let n = b.step(&o);
            return (
                (n.u_d - c.u_d).abs(),
                (n.v - c.v).abs(),
                (c.u_d - prev_ud).abs(),
            );
        }
        prev_ud = c.u_d;
        if k >= 1500 {
            if tracking {
                b.track(&o, &Applied { v: c.v, u_d: c.u_d });
            } else {
                let _ = b.step(&o);
            }
        }
        m = sim.step(Some(c.v));
    }
    unreachable!()
}

#[test]
fn pi_and_mrac_take_over_from_l1_without_a_bump() {
    let mut s = load("l1_vs_mrac");
    s.controller.pi.proportional_gain = 5.0;
    s.controller.pi.integral_gain = 20.0;
    for new in [ControllerKind::Pi, ControllerKind::Mrac] {
        let with = first_command_jump(&s, ControllerKind::L1, new, true);
        let without = first_command_jump(&s, ControllerKind::L1, new, false);
        eprintln!("L1 -> {new}: |du_d|, |dv| with tracking {with:?}, without {without:?}");
        // back-calculated integrator / bias: the first own u_d is the applied one of the
        // period before plus one period of the law's own action
        assert!(with.0 < 0.5 * without.0, "{new}: {with:?} vs {without:?}");
        assert!(
            with.0 < 1.5 * with.2 + 0.05,
            "{new}: {with:?}, the driver's own step {}",
            with.2
        );
    }
}
