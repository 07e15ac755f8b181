//! The true density drifts slowly (as with temperature, Figure 6.2): a second HEM whose
//! Galerkin coefficients we move along a smooth path while the estimator runs. The estimate
//! must follow with a bounded lag and a bounded error.
mod common;
use common::*;
use estimator::gradient::parameter_error_sq;
use estimator::{Estimator, EstimatorConfig, TenthsRms};
use plant::actuator::HysteresisActuator;

const FROM: [f64; 3] = [0.6, 0.1, 0.3];
const TO: [f64; 3] = [0.2, 0.3, 0.5];
const DT: f64 = 1e-3;

#[test]
fn the_estimate_follows_a_drifting_density_with_bounded_lag() {
    let drift = Drift {
        from: FROM.to_vec(),
        to: TO.to_vec(),
        time: 60.0,
    };
    let n = 70_000usize; // 60 s of drift, then 10 s at the new density
    let mut truth = HysteresisActuator::new(&galerkin("relaxation_free", &FROM, 3, 1, 8)).unwrap();
    let cfg = EstimatorConfig {
        gain: 1.0,
        model: Some(galerkin("relaxation_free", &FROM, 3, 1, 8)),
        ..Default::default()
    };
    let mut est = Estimator::new(&cfg, None).unwrap();
    let mut frozen = HysteresisActuator::new(&galerkin("relaxation_free", &FROM, 3, 1, 8)).unwrap();
    let mut input = TurningPoints::new(5, 1.8e6);
    let mut theta = [0.0; 3];
    let mut est_hist = Vec::with_capacity(n);
    let mut truth_hist = Vec::with_capacity(n);
    let mut tracked = TenthsRms::new(n as u64);
    let mut stale = TenthsRms::new(n as u64);
    for k in 0..n {
        drift.at(k as f64 * DT, &mut theta);
        truth.hem_mut().set_galerkin_coefficients(&theta).unwrap();
        let v = input.next_field();
        let u = truth.forward(v, DT).unwrap();
        est.update(v, u, DT);
        tracked.push(est.last_prediction_error());
        stale.push(frozen.forward(v, DT).unwrap() - u);
        est_hist.push(est.coefficients().to_vec());
        truth_hist.push(theta.to_vec());
    }
    // after a 6 s start, the parameter error stays bounded
    let start = 6_000;
    let worst = (start..n)
        .map(|k| parameter_error_sq(&est_hist[k], &truth_hist[k]).sqrt())
        .fold(0.0, f64::max);
    // the lag: the shift L (samples) that best aligns the estimate with the past truth
    let window = start..60_000;
    let misfit = |lag: usize| -> f64 {
        window
            .clone()
            .map(|k| parameter_error_sq(&est_hist[k], &truth_hist[k - lag]))
            .sum()
    };
    let best_lag = (0..=6_000)
        .step_by(10)
        .min_by(|a, b| misfit(*a).total_cmp(&misfit(*b)))
        .unwrap();
    let at_rest = parameter_error_sq(&est_hist[n - 1], &TO).sqrt();
    println!(
        "drift: max |Θ̂ − Θ*| after 6 s = {worst:.3e} (drift amplitude {:.3}); best lag {} ms; \
         |Θ̂ − Θ*| 10 s after the drift stopped = {at_rest:.3e}; prediction error RMS last tenth \
         {:.3e} (frozen model {:.3e})",
        parameter_error_sq(&FROM, &TO).sqrt(),
        best_lag,
        tracked.last_tenth_rms().unwrap(),
        stale.last_tenth_rms().unwrap()
    );
    // bounded: the error peaks where the drift is fastest (π/(2T)·|Θ_b − Θ_a| ≈ 0.013 /s)
    // and stays below a tenth of the drift; the lag is a few seconds against T = 60 s
    assert!(worst < 0.1 * parameter_error_sq(&FROM, &TO).sqrt());
    assert!(best_lag <= 3_000, "lag {best_lag} samples");
    assert!(at_rest < 1e-3);
    assert!(tracked.last_tenth_rms().unwrap() < 1e-2 * stale.last_tenth_rms().unwrap());
}
