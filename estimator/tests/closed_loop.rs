//! The online-estimation scenarios (`l1_estimator`, `pi_estimator`, `drift`) in one process: the
//! plant, the controller built from the scenario's `[controller]` (controllers::build) and this
//! estimator, run by the runtime's own period state machines in its lockstep order (see
//! common::run_loop). Figures are printed with `--nocapture`.
mod common;
use common::*;
use estimator::gradient::parameter_error_sq;

fn opts(estimator: bool) -> LoopOptions {
    LoopOptions {
        estimator,
        kill_estimator_at: None,
        drift: None,
    }
}

fn first_last(t: &estimator::TenthsRms) -> (f64, f64) {
    (t.first_tenth_rms().unwrap(), t.last_tenth_rms().unwrap())
}

#[test]
fn l1_estimator_inversion_error_drops_tenfold() {
    let s = Scenario::load("l1_estimator.toml");
    let with = run_loop(&s, &opts(true));
    let without = run_loop(&s, &opts(false));
    let (first, last) = first_last(&with.inversion);
    let (pe_first, pe_last) = first_last(&with.prediction);
    let (wo_first, wo_last) = first_last(&without.inversion);
    println!(
        "l1_estimator: inversion error RMS first tenth {first:.3e}, last tenth {last:.3e} (ratio \
         {:.1e}); prediction error RMS first {pe_first:.3e}, last {pe_last:.3e}; {} versions \
         applied; final Θ̂ {:?}; without the estimator: {wo_first:.3e} → {wo_last:.3e}",
        first / last,
        with.versions_applied,
        with.final_coefficients
    );
    assert!(
        first >= 10.0 * last,
        "inversion error first {first:e}, last {last:e}"
    );
    assert!(pe_last < 1e-3 * pe_first);
    assert!(last < 1e-3 * wo_last);
    assert_eq!(with.commands, s.cycles());
}

#[test]
fn killing_the_estimator_leaves_the_loop_on_its_last_parameters() {
    let s = Scenario::load("l1_estimator.toml");
    let kill = s.cycles() / 4;
    let killed = run_loop(
        &s,
        &LoopOptions {
            estimator: true,
            kill_estimator_at: Some(kill),
            drift: None,
        },
    );
    let full = run_loop(&s, &opts(true));
    let without = run_loop(&s, &opts(false));
    // every period was answered, with finite commands (the inversion error is finite throughout)
    assert_eq!(killed.commands, s.cycles());
    assert_eq!(killed.inversion.non_finite(), 0);
    // the coefficients stop changing once the last version is applied
    let after: Vec<_> = killed
        .history
        .iter()
        .filter(|(t, _, _)| *t > (kill + 10) as f64 * s.period())
        .collect();
    assert!(after.windows(2).all(|w| w[0].1 == w[1].1));
    let (_, last) = first_last(&killed.inversion);
    println!(
        "estimator killed at sample {kill}: inversion error RMS last tenth {last:.3e} (estimator \
         alive: {:.3e}, never ran: {:.3e}); Θ̂ kept {:?}",
        full.inversion.last_tenth_rms().unwrap(),
        without.inversion.last_tenth_rms().unwrap(),
        killed.final_coefficients
    );
    assert!(last < 0.01 * without.inversion.last_tenth_rms().unwrap());
}

#[test]
fn pi_estimator_peak_error_at_the_discontinuity() {
    let s = Scenario::load("pi_estimator.toml");
    let with = run_loop(&s, &opts(true));
    let without = run_loop(&s, &opts(false));
    let (first, last) = first_last(&with.inversion);
    let (pe_first, pe_last) = first_last(&with.prediction);
    println!(
        "pi_estimator: peak |y − r| {:.3} µm; tracking RMS last tenth {:.3e} µm; inversion error \
         RMS first tenth {first:.3e}, last tenth {last:.3e} (without the estimator {:.3e} → \
         {:.3e}); prediction error RMS first {pe_first:.3e}, last {pe_last:.3e}",
        with.max_abs_tracking,
        with.tracking.last_tenth_rms().unwrap(),
        without.inversion.first_tenth_rms().unwrap(),
        without.inversion.last_tenth_rms().unwrap()
    );
    // the seed: about 5 µm at the jump; away from it the PI tracks to a fraction of a µm
    assert!((4.0..6.0).contains(&with.max_abs_tracking));
    assert!(with.tracking.last_tenth_rms().unwrap() < 0.05);
    assert!(last < 0.1 * without.inversion.last_tenth_rms().unwrap());
    assert!(pe_last < 0.5 * pe_first);
}

#[test]
fn drift_the_estimate_follows_the_moving_truth_in_closed_loop() {
    let s = Scenario::load("drift.toml");
    // the drift of the [plant.drift] block of configs/drift.toml
    let d = Drift {
        from: vec![0.6, 0.1, 0.3],
        to: vec![0.2, 0.3, 0.5],
        time: 60.0,
    };
    let amplitude = parameter_error_sq(&d.from, &d.to).sqrt();
    let run = |est: bool| {
        run_loop(
            &s,
            &LoopOptions {
                estimator: est,
                kill_estimator_at: None,
                drift: Some(d.clone()),
            },
        )
    };
    let with = run(true);
    let without = run(false);
    let worst = with
        .history
        .iter()
        .map(|(_, c, th)| parameter_error_sq(c, th).sqrt())
        .fold(0.0, f64::max);
    let (first, last) = first_last(&with.inversion);
    let (_, wo_last) = first_last(&without.inversion);
    let (pe_first, pe_last) = first_last(&with.prediction);
    println!(
        "drift: max |Θ̂ − Θ*| = {worst:.3e} (drift {amplitude:.3}); inversion error RMS first \
         tenth {first:.3e}, last tenth {last:.3e} (frozen inverse: last tenth {wo_last:.3e}); \
         prediction error RMS first {pe_first:.3e}, last {pe_last:.3e}; final Θ̂ {:?}",
        with.final_coefficients
    );
    assert!(worst < 0.15 * amplitude);
    assert!(last < 0.02 * wo_last);
    assert!(parameter_error_sq(&with.final_coefficients, &d.to).sqrt() < 0.05 * amplitude);
}

#[test]
fn a_model_coarser_than_the_actuator_does_not_throw_the_loop_away() {
    // the plant's true actuator on 8×2, the controller's and estimator's model on 4×2: the
    // truth is not representable, |e|/|φ| gets large near the field where φ is small, and
    // without the step cap one sample threw every coefficient onto a bound and the L1 loop
    // saturated for good
    let mut s = Scenario::load("l1_estimator.toml");
    s.plant
        .actuator
        .as_mut()
        .unwrap()
        .quadrature
        .coercive_intervals = 8;
    let with = run_loop(&s, &opts(true));
    let without = run_loop(&s, &opts(false));
    let mut uncapped = s.estimator.clone().unwrap();
    uncapped.max_step = 1e9;
    s.estimator = Some(uncapped);
    let raw = run_loop(&s, &opts(true));
    println!(
        "coarse model: inversion error RMS last tenth {:.3e} (no estimator {:.3e}, step cap off \
         {:.3e}); final Θ̂ {:?}",
        with.inversion.last_tenth_rms().unwrap(),
        without.inversion.last_tenth_rms().unwrap(),
        raw.inversion.last_tenth_rms().unwrap(),
        with.final_coefficients
    );
    assert!(
        with.inversion.last_tenth_rms().unwrap()
            < 0.5 * without.inversion.last_tenth_rms().unwrap()
    );
    assert!(with.final_coefficients.iter().any(|c| *c > 0.0));
}
