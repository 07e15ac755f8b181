//! State: initial states, export/import (bit-exact continuation), bad inputs, bad parameters.

mod hem_common;

use hem_common::*;
use plant::*;

fn galerkin(kernel: KernelKind) -> ActuatorParams {
    let mut p = table(kernel, 6, 2);
    p.density = plant::hem::DensityParams::Galerkin {
        coercive_mean: 1.05e5,
        coercive_shape: 0.3018,
        interaction_variance: 2.1924e11,
        coercive_spread: 0.4,
        interaction_spread: 0.4,
        coercive_basis: 3,
        interaction_basis: 2,
        coefficients: Some(vec![0.1, 0.2, 0.05, 0.3, 0.25, 0.1]),
    };
    p
}

fn all_models() -> Vec<ActuatorParams> {
    vec![
        table(KernelKind::RelaxationFree, 8, 2),
        table(KernelKind::Boundary, 8, 3),
        thermal(6, 2, 2e-5, 1e-6),
        galerkin(KernelKind::RelaxationFree),
        galerkin(KernelKind::Boundary),
    ]
}

fn field_at(k: usize) -> f64 {
    1.5e6 * (k as f64 * 0.05).sin() * (0.5 + 0.5 * (k as f64 * 0.013).cos())
}

#[test]
fn export_import_mid_trajectory_continues_bit_identically() {
    for p in all_models() {
        let mut a = Hem::new(&p).unwrap();
        let method = InverseMethod::default_for(p.kernel);
        for k in 0..137 {
            // forward steps and runs of inversions (the thermal Newton warm start builds up)
            if k % 5 == 0 {
                a.forward(field_at(k), DT).unwrap();
            } else {
                a.inverse(0.03 * (k as f64 * 0.05).sin(), DT, method)
                    .unwrap();
            }
        }
        let mut s = vec![0.0; a.state_len()];
        a.export_state(&mut s);
        // a fresh model (other initial state) takes the exported state over
        let mut q = p.clone();
        q.initial_state = InitialState::Demagnetized;
        let mut b = Hem::new(&q).unwrap();
        b.import_state(&s).unwrap();
        assert_eq!(
            a.polarization().to_bits(),
            b.polarization().to_bits(),
            "{:?}",
            p.kernel
        );
        let method = InverseMethod::default_for(p.kernel);
        for k in 137..400 {
            let (pa, pb) = if k % 5 != 0 {
                let t = 0.6 * 0.048 * (k as f64 * 0.07).sin();
                let ia = a.inverse(t, DT, method).unwrap();
                let ib = b.inverse(t, DT, method).unwrap();
                assert_eq!(ia.field.to_bits(), ib.field.to_bits());
                (ia.polarization, ib.polarization)
            } else {
                (
                    a.forward(field_at(k), DT).unwrap(),
                    b.forward(field_at(k), DT).unwrap(),
                )
            };
            assert_eq!(
                pa.to_bits(),
                pb.to_bits(),
                "{:?} diverged at step {k}",
                p.kernel
            );
        }
        let mut sa = vec![0.0; a.state_len()];
        let mut sb = vec![0.0; b.state_len()];
        a.export_state(&mut sa);
        b.export_state(&mut sb);
        assert!(sa.iter().zip(&sb).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}

#[test]
fn state_sizes_are_cells_or_nodes_plus_the_field() {
    assert_eq!(
        Hem::new(&table(KernelKind::RelaxationFree, 8, 2))
            .unwrap()
            .state_len(),
        16 * 16 + 1
    );
    assert_eq!(
        Hem::new(&table(KernelKind::Boundary, 8, 2))
            .unwrap()
            .state_len(),
        16 + 1
    );
    // + the Newton warm start: derivative, history length, 3 polarizations, 3 fields
    assert_eq!(
        Hem::new(&thermal(4, 3, 1e-5, 1e-6)).unwrap().state_len(),
        12 * 12 + 9
    );
}

#[test]
fn invalid_states_are_rejected_and_the_state_kept() {
    for p in all_models() {
        let mut h = Hem::new(&p).unwrap();
        for k in 0..50 {
            h.forward(field_at(k), DT).unwrap();
        }
        let before = h.polarization();
        let n = h.state_len();
        let mut s = vec![0.0; n];
        h.export_state(&mut s);
        assert!(matches!(
            h.import_state(&s[..n - 1]),
            Err(HemError::StateLength { .. })
        ));
        let mut bad = s.clone();
        bad[n - 1] = f64::NAN;
        assert!(matches!(
            h.import_state(&bad),
            Err(HemError::InvalidState { .. })
        ));
        let mut bad = s.clone();
        bad[0] = if p.kernel == KernelKind::Boundary {
            f64::INFINITY
        } else {
            1.5
        };
        assert!(
            matches!(h.import_state(&bad), Err(HemError::InvalidState { .. })),
            "{:?}",
            p.kernel
        );
        assert_eq!(h.polarization(), before);
        h.import_state(&s).unwrap();
        assert_eq!(h.polarization(), before);
    }
    // Relaxation-free grid: a state no relay history can produce.
    let mut h = Hem::new(&table(KernelKind::RelaxationFree, 4, 2)).unwrap();
    let mut s = vec![0.0; h.state_len()];
    h.export_state(&mut s);
    let ni = 8;
    let mut bad = s.clone();
    bad[ni - 1] = 0.0; // top of row 0 down, below it up
    bad[ni - 2] = 1.0;
    assert!(h.import_state(&bad).is_err());
    let mut bad = s.clone();
    let n = bad.len();
    bad[n - 1] = 1.0e7; // every relay is beyond its up-switching field but the state is not
    assert!(h.import_state(&bad).is_err());
}

#[test]
fn non_finite_inputs_are_errors_and_leave_the_state_untouched() {
    for p in all_models() {
        let mut h = Hem::new(&p).unwrap();
        h.forward(3e5, DT).unwrap();
        let mut s0 = vec![0.0; h.state_len()];
        h.export_state(&mut s0);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(matches!(
                h.forward(bad, DT),
                Err(HemError::NonFinite { .. })
            ));
            assert!(matches!(
                h.evaluate(bad, DT),
                Err(HemError::NonFinite { .. })
            ));
            for m in [
                InverseMethod::Exact,
                InverseMethod::Newton,
                InverseMethod::Step { field_step: 1e3 },
            ] {
                assert!(matches!(
                    h.inverse(bad, DT, m),
                    Err(HemError::NonFinite { .. })
                ));
            }
        }
        if p.kernel == KernelKind::Thermal {
            for dt in [0.0, -1e-3, f64::NAN] {
                assert!(matches!(
                    h.forward(1e5, dt),
                    Err(HemError::InvalidTimeStep { .. })
                ));
                assert!(matches!(
                    h.inverse(0.0, dt, InverseMethod::Newton),
                    Err(HemError::InvalidTimeStep { .. })
                ));
            }
        }
        let mut s1 = vec![0.0; h.state_len()];
        h.export_state(&mut s1);
        assert_eq!(s0, s1);
    }
    let mut a = HysteresisActuator::new(&table(KernelKind::Boundary, 4, 2)).unwrap();
    assert!(a.inverse(f64::NAN, DT, InverseMethod::Exact).is_err());
    assert!(a.forward(f64::INFINITY, DT).is_err());
}

#[test]
fn initial_states_are_negative_poled_and_demagnetized() {
    for kernel in [KernelKind::RelaxationFree, KernelKind::Boundary] {
        let mut p = table(kernel, 16, 2);
        let neg = Hem::new(&p).unwrap();
        p.initial_state = InitialState::Demagnetized;
        let demag = Hem::new(&p).unwrap();
        p.initial_state = InitialState::Positive;
        let pos = Hem::new(&p).unwrap();
        assert!(
            demag.polarization().abs() < 1e-15,
            "{}",
            demag.polarization()
        );
        // negative remanence equals the major loop's descending remanence (mirrored)
        let mut m = Hem::new(&p).unwrap();
        let (_, desc) = major_loop(&mut m, 720);
        let rem = at(&desc, 0.0);
        assert!(
            (neg.polarization() + rem).abs() < 1e-4 * rem,
            "{} vs {rem}",
            neg.polarization()
        );
        // poling at 2Ē_c from the virgin state leaves less than the saturation remanence
        assert!(
            pos.polarization() > 0.0 && pos.polarization() < rem,
            "{}",
            pos.polarization()
        );
        // a larger poling field leaves more
        p.poling_field = Some(6.0 * 1.05e5);
        let pos6 = Hem::new(&p).unwrap();
        assert!(pos6.polarization() > pos.polarization());
    }
    // The thermal kernel starts from the same relay pattern.
    let mut p = thermal(6, 2, 2e-5, 1e-6);
    p.initial_state = InitialState::Demagnetized;
    assert!(Hem::new(&p).unwrap().polarization().abs() < 1e-15);
}

#[test]
fn bad_parameters_name_their_key_and_value() {
    let base = table(KernelKind::RelaxationFree, 4, 2);
    type Mutation = Box<dyn Fn(&mut ActuatorParams)>;
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|p| p.reciprocal_slope = 0.0), "reciprocal_slope"),
        (Box::new(|p| p.reciprocal_slope = -4e8), "reciprocal_slope"),
        (Box::new(|p| p.remanence = f64::NAN), "remanence"),
        (
            Box::new(|p| p.quadrature.coercive_intervals = 0),
            "quadrature.coercive_intervals",
        ),
        (
            Box::new(|p| p.quadrature.points_per_interval = 0),
            "quadrature.points_per_interval",
        ),
        (
            Box::new(|p| p.quadrature.interaction_max = Some(-1.0)),
            "quadrature.interaction_max",
        ),
        (
            Box::new(|p| p.quadrature.coercive_max = Some(-5.0)),
            "quadrature.coercive_max",
        ),
        (Box::new(|p| p.field_max = 0.0), "field_max"),
        (
            Box::new(|p| {
                p.density = plant::hem::DensityParams::LognormalNormal {
                    coercive_mean: 1.05e5,
                    coercive_shape: -0.3,
                    interaction_variance: 2.2e11,
                    scale: None,
                }
            }),
            "density.coercive_shape",
        ),
        (
            Box::new(|p| {
                p.density = plant::hem::DensityParams::LognormalNormal {
                    coercive_mean: 1.05e5,
                    coercive_shape: 0.3,
                    interaction_variance: -2.2e11,
                    scale: None,
                }
            }),
            "density.interaction_variance",
        ),
        (
            Box::new(|p| {
                p.quadrature.coercive_max = Some(5e5);
                p.quadrature.interaction_max = Some(2e6);
                p.density = plant::hem::DensityParams::General {
                    weights: Some(vec![1.0; 63]),
                    coercive_values: None,
                    interaction_values: None,
                }
            }),
            "density.weights",
        ),
        (Box::new(|p| p.kernel = KernelKind::Thermal), "thermal"),
    ];
    for (mutate, key) in cases {
        let mut p = base.clone();
        mutate(&mut p);
        let e = Hem::new(&p).unwrap_err();
        assert_eq!(e.key, key, "{e}");
        assert!(!e.fix.is_empty());
        let e = p.validate_at("plant.actuator").unwrap_err();
        assert_eq!(e.key, format!("plant.actuator.{key}"));
        assert!(e.to_string().contains(&e.value));
    }
}

#[test]
fn toml_tables_parse_with_the_documented_key_names_and_reject_unknown_keys() {
    let src = r#"
        kernel = "thermal"
        remanence = 0.045
        reciprocal_slope = 4.0e8
        initial_state = "demagnetized"
        field_max = 1.8e6
        output = { kind = "force", area = 1e-4, h1 = 1e8, h2 = 1e7, p_tau = 0.0 }
        [density]
        kind = "lognormal_normal"
        coercive_mean = 1.05e5
        coercive_shape = 0.3018
        interaction_variance = 2.1924e11
        scale = 6.8287e-12
        [quadrature]
        coercive_intervals = 8
        interaction_intervals = 6
        points_per_interval = 3
        coercive_max = 6e5
        interaction_max = 2e6
        [thermal]
        temperature = 300.0
        volume = 1e-19
        relaxation_time = 1e-6
        rate_beyond_coercive = "extended"
    "#;
    let p: ActuatorParams = toml::from_str(src).unwrap();
    p.validate().unwrap();
    let h = Hem::new(&p).unwrap();
    assert_eq!(h.state_len(), 24 * 18 + 9);
    // serde round trip
    let back: ActuatorParams = toml::from_str(&toml::to_string(&p).unwrap()).unwrap();
    assert_eq!(back, p);
    // unknown keys are errors, in the actuator table and in sub-tables
    assert!(toml::from_str::<ActuatorParams>(&format!("{src}\nbogus = 1")).is_err());
    let typo = src.replace("coercive_shape", "coercive_shap");
    assert!(toml::from_str::<ActuatorParams>(&typo).is_err());
    // inverse methods
    #[derive(serde::Deserialize)]
    struct M {
        a: InverseMethod,
        b: InverseMethod,
        c: InverseMethod,
    }
    let m: M = toml::from_str(
        "a = \"exact\"\nb = { method = \"step\", field_step = 500.0 }\nc = \"newton\"",
    )
    .unwrap();
    assert_eq!(m.a, InverseMethod::Exact);
    assert_eq!(m.b, InverseMethod::Step { field_step: 500.0 });
    assert_eq!(m.c, InverseMethod::Newton);
    assert!(toml::from_str::<M>("a = \"exakt\"\nb = \"step\"\nc = \"newton\"").is_err());
}

#[test]
fn general_density_reproduces_the_lognormal_one() {
    let p = table(KernelKind::RelaxationFree, 6, 2);
    let mut g = p.clone();
    let (lo, hi) = p.coercive_range();
    let m = p.interaction_half_width();
    g.quadrature.coercive_max = Some(hi);
    g.quadrature.interaction_max = Some(m);
    assert_eq!(lo, 0.0);
    let (ec, _) = plant::hem::quadrature::composite_gauss_legendre(0.0, hi, 6, 2);
    let (ei, _) = plant::hem::quadrature::symmetric_composite(m, 6, 2);
    use plant::hem::params::table_2_1 as t;
    let cv: Vec<f64> = ec
        .iter()
        .map(|e| {
            t::SCALE * (-((e / t::COERCIVE_MEAN).ln() / (2.0 * t::COERCIVE_SHAPE)).powi(2)).exp()
        })
        .collect();
    let iv: Vec<f64> = ei
        .iter()
        .map(|e| (-e * e / (2.0 * t::INTERACTION_VARIANCE)).exp())
        .collect();
    g.density = plant::hem::DensityParams::General {
        weights: None,
        coercive_values: Some(cv.clone()),
        interaction_values: Some(iv.clone()),
    };
    let mut a = Hem::new(&p).unwrap();
    let mut b = Hem::new(&g).unwrap();
    let joint: Vec<f64> = cv
        .iter()
        .flat_map(|c| iv.iter().map(move |i| c * i))
        .collect();
    g.density = plant::hem::DensityParams::General {
        weights: Some(joint),
        coercive_values: None,
        interaction_values: None,
    };
    let mut c = Hem::new(&g).unwrap();
    for k in 0..200 {
        let e = field_at(k);
        let (pa, pb, pc) = (
            a.forward(e, DT).unwrap(),
            b.forward(e, DT).unwrap(),
            c.forward(e, DT).unwrap(),
        );
        assert!(
            (pa - pb).abs() < 1e-14 && (pa - pc).abs() < 1e-14,
            "{pa} {pb} {pc}"
        );
    }
}
