//! Table 2 by measurement (shortened to 4 configurations), the linearised
//! closed loop against the report's local matrices and mean-eigenvalue
//! closed forms, and the command's JSON.

use remote_site::lockstep::default_slave;
use remote_site::table2::{
    config_for, linearisation, local_analysis, mean_eigenvalue_closed_form, report_local_matrix,
    run, spectrum, spread_configurations, Options,
};
use remote_site::ControllerKind;

#[test]
fn table2_reproduces_the_reports_ranking() {
    let rows = run(
        &default_slave(),
        &Options {
            configurations: 4,
            seed: 2,
            large_perturbations: 2,
            mujoco: None,
            model_errors: Vec::new(),
            wrench_feedback: true,
        },
        |_| {},
    )
    .unwrap();
    let get = |k: ControllerKind| rows.iter().find(|(kind, _)| *kind == k).unwrap().1.clone();
    let (pp, hy, st, im, ro) = (
        get(ControllerKind::PositionPosition),
        get(ControllerKind::Hybrid),
        get(ControllerKind::Stiffness),
        get(ControllerKind::Impedance),
        get(ControllerKind::Roic),
    );
    // Constant stiffness (stiffness, impedance, ROIC yes; the joint-space
    // two no) and a decoupled transient (only impedance).
    let measured: Vec<_> = rows
        .iter()
        .map(|(k, r)| (*k, r.stiffness_cv, r.coupling))
        .collect();
    let broken = remote_site::table2::broken_verdicts(&measured);
    assert!(broken.is_empty(), "{broken:?}");
    // Mean eigenvalue constant only for impedance.
    assert!(im.mean_eigenvalue_spread < 1e-3);
    assert!(st.mean_eigenvalue_spread > 0.05 && pp.mean_eigenvalue_spread > 0.05);
    // Local stability, by the eigenvalues of the linearised loop and by
    // runs from small perturbations: all five, on this arm, with one gain set.
    for r in [&pp, &hy, &st, &im, &ro] {
        assert!(r.local_stable && r.max_eigenvalue_real < -0.5, "{r:?}");
        assert!(r.converged, "{r:?}");
        let far = r.large_perturbation_converged_fraction;
        assert!((0.0..=1.0).contains(&far), "{r:?}");
        let failed = r.large_perturbation_speed_guard
            + r.large_perturbation_singular_stalls
            + r.large_perturbation_other_failures
            + r.large_perturbation_left_domain;
        assert_eq!(((1.0 - far) * 8.0).round() as usize, failed, "{r:?}");
    }
    // The impedance law's slowest mode is the null damping k = 5 1/s of the
    // redundant joint (the task modes are at ζ = 1, ω ≥ 7.7 rad/s).
    assert!((im.max_eigenvalue_real + 5.0).abs() < 1e-3, "{im:?}");
}

/// The finite-difference linearisation A of the whole loop equals the
/// report's local matrices built from M, J⁺ and the joint gains: eq. 5.32
/// (position-position) and 5.37 (hybrid, with δq̇ in the damping term of
/// 5.35 and the null damping of 5.33), entry by entry and in eigenvalues;
/// its mean eigenvalue equals −tr(M⁻¹ K_v)/2n (eq. 4.6; hybrid: the trace
/// of 5.37's matrix); the stiffness law's equals eq. 4.13's
/// −tr(M⁻¹ Jᵀ K_vs J)/2n plus its null damping's −k_v tr(M⁻¹ P)/2n; and the
/// impedance law's is the closed form −(Σ D_i/M_d,i + k (n − 6))/2n,
/// constant over configurations.
#[test]
fn linearised_loop_matches_the_reports_local_matrices_and_closed_forms() {
    let model = default_slave();
    let cfg = config_for(&model);
    let n = model.nv();
    for q in spread_configurations(&model, 3, 7) {
        for kind in [ControllerKind::PositionPosition, ControllerKind::Hybrid] {
            let fd = linearisation(&model, &cfg, kind, &q);
            let form = report_local_matrix(&model, &cfg, kind, &q);
            let scale = form.amax();
            let diff = (&fd - &form).amax();
            assert!(
                diff < 1e-5 * scale,
                "{kind:?}: |A_fd − A| = {diff:.3e} of {scale:.3e}"
            );
            let zeros = if kind == ControllerKind::Hybrid {
                n - 6
            } else {
                0
            };
            let (ev_fd, z_fd) = spectrum(&fd, zeros);
            let (ev_form, z_form) = spectrum(&form, zeros);
            assert_eq!(
                (z_fd, z_form),
                (zeros, zeros),
                "{kind:?}: self-motion zeros"
            );
            for e in &ev_fd {
                let nearest = ev_form
                    .iter()
                    .map(|f| (f - e).norm())
                    .fold(f64::MAX, f64::min);
                assert!(
                    nearest < 1e-4 * (1.0 + e.norm()),
                    "{kind:?}: eigenvalue {e} unmatched"
                );
            }
            let (_, _, sigma) = local_analysis(&model, &cfg, kind, &q);
            let closed = mean_eigenvalue_closed_form(&model, &cfg, kind, &q);
            assert!(
                (sigma - closed).abs() < 1e-6 * closed.abs(),
                "{kind:?}: σ = {sigma} against −tr(M⁻¹K_v)/2n = {closed}"
            );
        }
        // Eq. 4.13 (stiffness control) leaves out the null damping the law
        // runs; with it the closed form is the linearised loop's σ.
        let (_, _, sigma) = local_analysis(&model, &cfg, ControllerKind::Stiffness, &q);
        let (printed, with_null) = remote_site::table2::stiffness_mean_eigenvalue(&model, &cfg, &q);
        println!("stiffness σ {sigma}: eq. 4.13 {printed}, with the null damping {with_null}");
        assert!(
            (sigma - with_null).abs() < 1e-6 * with_null.abs(),
            "stiffness σ {sigma} vs {with_null}"
        );
        assert!(
            (sigma - printed).abs() > 1e-3 * printed.abs(),
            "{sigma} {printed}"
        );
        let (_, zeros, sigma) = local_analysis(&model, &cfg, ControllerKind::Impedance, &q);
        let g = cfg.impedance.clone();
        let (d, m) = (g.damping.unwrap(), g.inertia.unwrap());
        let closed = -((0..6).map(|i| d[i] / m[i]).sum::<f64>()
            + cfg.redundancy.null_damping * (n - 6) as f64)
            / (2.0 * n as f64);
        assert!(
            (sigma - closed).abs() < 1e-6 * closed.abs(),
            "impedance σ {sigma} vs {closed}"
        );
        assert_eq!(zeros, n - 6);
    }
}

#[test]
fn table2_command_writes_json_with_exactly_the_fields() {
    let path = std::env::temp_dir().join(format!("table2-{}.json", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_remote-site"))
        .args([
            "table2",
            "--configs",
            "2",
            "--large-perturbations",
            "1",
            "--json",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("stiffness_cv:") && stdout.contains("tick_ns:"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let obj = v.as_object().unwrap();
    let mut keys: Vec<_> = obj.keys().cloned().collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "hybrid",
            "impedance",
            "position_position",
            "roic",
            "stiffness"
        ]
    );
    for (name, row) in obj {
        let mut fields: Vec<_> = row.as_object().unwrap().keys().cloned().collect();
        fields.sort();
        let mut want = vec![
            "converged",
            "coupling",
            "large_perturbation_converged_fraction",
            "large_perturbation_left_domain",
            "large_perturbation_other_failures",
            "large_perturbation_singular_stalls",
            "large_perturbation_speed_guard",
            "local_stable",
            "max_eigenvalue_real",
            "mean_eigenvalue_spread",
            "sampled_max_rate",
            "settle_s",
            "stiffness_cv",
            "tick_ns",
            "unbalanced_load",
        ];
        if name == "position_position" {
            // The printed law's runs beside the project's, counted alike.
            want.insert(3, "large_perturbation_fixed_joint_target");
            let f = row["large_perturbation_fixed_joint_target"]
                .as_object()
                .unwrap();
            let mut counted: Vec<_> = f.keys().cloned().collect();
            counted.sort();
            assert_eq!(
                counted,
                [
                    "converged",
                    "left_domain",
                    "other",
                    "runs",
                    "singular_stalls",
                    "speed_guard"
                ]
            );
        }
        assert_eq!(fields, want, "{name}");
    }
    let _ = std::fs::remove_file(path);
}

/// The sampled loop's linearisation (state q, q̇ and the sensor reading,
/// which the arm gives a tick late) predicts the run: from 1e-4 rad off
/// rest, 300 ticks of the rig with the wrench fed back follow Φᵏ δz to
/// 1 % of the start's size (so no state of the loop is left out, and the
/// delay is where the arm has it); without the feedback the sampled rates
/// are the continuous loop's to 0.15 1/s (sampling at 1 kHz); and the
/// ROIC and impedance loops with their feedback are stable at every
/// configuration the table uses.
#[test]
fn sampled_loop_with_the_sensors_delay_predicts_the_run() {
    use remote_site::table2::{rig, sampled_linearisation, sampled_local_analysis};
    let model = default_slave();
    let cfg = config_for(&model);
    assert!(
        cfg.impedance.wrench_feedback,
        "the shipped slave has a sensor link"
    );
    let configs = spread_configurations(&model, 4, 2);
    // The configuration where the ROIC's feedback moves its slowest rate
    // most (−2.37 → −3.21 1/s): the prediction without the delayed
    // feedback's columns misses the run there.
    let q = &configs[1];
    let mut plain = cfg.clone();
    plain.impedance.wrench_feedback = false;
    for kind in [ControllerKind::Roic, ControllerKind::Impedance] {
        let phi = sampled_linearisation(&model, &cfg, kind, q);
        let mut phi_plain = sampled_linearisation(&model, &plain, kind, q);
        phi_plain
            .view_mut((0, 0), (14, 14))
            .copy_from(&phi.view((0, 0), (14, 14)));
        phi_plain.view_mut((0, 14), (20, 6)).fill(0.0); // the reading ignored
        let mut r = rig(&model, &cfg, kind, q);
        r.tick(None); // the hold begins; the sensor reads the rest
        let rest = r.sample();
        let mut start = q.clone();
        for (i, v) in start.iter_mut().enumerate() {
            *v += 1e-4 * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        r.arm.reset(&start, &nalgebra::DVector::zeros(7));
        let mut dz = nalgebra::DVector::zeros(20);
        dz.rows_mut(0, 7).copy_from(&(&start - &rest.q));
        let size = dz.norm();
        let mut dz_plain = dz.clone();
        let (mut worst, mut worst_plain): (f64, f64) = (0.0, 0.0);
        for _ in 0..300 {
            r.tick(None);
            dz = &phi * dz;
            dz_plain = &phi_plain * dz_plain;
            let s = r.sample();
            let actual = nalgebra::DVector::from_iterator(
                14,
                (&s.q - &rest.q).iter().chain(s.qd.iter()).copied(),
            );
            worst = worst.max((&actual - dz.rows(0, 14)).norm());
            worst_plain = worst_plain.max((&actual - dz_plain.rows(0, 14)).norm());
        }
        println!(
            "{kind:?}: the run off Φᵏ δz by at most {:.2e} of the start ({:.2e} with the reading's columns left out)",
            worst / size,
            worst_plain / size
        );
        assert!(worst < 0.01 * size, "{kind:?}: {worst} against {size}");
        assert!(
            worst_plain > 0.05 * size,
            "{kind:?}: {worst_plain} against {size}"
        );
    }
    for q in &configs {
        for kind in ControllerKind::ALL {
            let (cont, _, _) = local_analysis(&model, &plain, kind, q);
            let sampled = sampled_local_analysis(&model, &plain, kind, q);
            let fed = sampled_local_analysis(&model, &cfg, kind, q);
            println!("{kind:?}: continuous {cont:.3}, sampled {sampled:.3}, sampled with the feedback {fed:.3} 1/s");
            assert!(
                (cont - sampled).abs() < 0.15,
                "{kind:?}: {cont} vs {sampled}"
            );
            assert!(fed < 0.0, "{kind:?}: {fed}");
        }
    }
}

/// Erratum 16: hybrid's τ = K_q J⁺ e at rest balances only loads in the
/// range of K_q Jᵀ, which for a non-uniform diagonal K_q is not J's row
/// space, so a general tip load has no rest. The finite-difference measure
/// ([`unbalanced_load`]: the loop's static stiffness −M ∂q̈/∂q) equals that
/// closed form for hybrid at every configuration, is 0 for the other four
/// laws (their static torque spans Jᵀ), and is 0 for hybrid too when the
/// joint stiffness is uniform (k I maps range(Jᵀ) onto itself).
#[test]
fn hybrid_alone_leaves_a_general_tip_load_unbalanced() {
    use remote_site::table2::{rest_terms, unbalanced_load};
    let model = default_slave();
    let cfg = config_for(&model);
    let configs = spread_configurations(&model, 4, 2);
    for q in &configs {
        let hybrid = unbalanced_load(&model, &cfg, ControllerKind::Hybrid, q);
        // Closed form: the part of Jᵀ e_axis outside range(K_q Jᵀ).
        let (_, j, _) = rest_terms(&model, &cfg, q);
        let k = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(
            cfg.joint.stiffness.clone(),
        ));
        let basis = (&k * j.transpose()).qr().q(); // orthonormal, n × 6
        let closed = (0..6)
            .map(|axis| {
                let tau = j.row(axis).transpose();
                (&tau - &basis * (basis.transpose() * &tau)).norm() / tau.norm()
            })
            .fold(0.0, f64::max);
        println!("hybrid: {hybrid:.4} of a tip load unbalanced (closed form {closed:.4})");
        assert!(hybrid > 0.05, "{hybrid}");
        assert!((hybrid - closed).abs() < 1e-4, "{hybrid} vs {closed}");
        for kind in [
            ControllerKind::PositionPosition,
            ControllerKind::Stiffness,
            ControllerKind::Impedance,
            ControllerKind::Roic,
        ] {
            let u = unbalanced_load(&model, &cfg, kind, q);
            assert!(u < 1e-5, "{kind:?}: {u}");
        }
        let mut uniform = cfg.clone();
        uniform.joint.stiffness = vec![200.0; 7];
        let u = unbalanced_load(&model, &uniform, ControllerKind::Hybrid, q);
        assert!(u < 1e-5, "uniform K_q: {u}");
    }
}

/// Report §5.5 claims hybrid control is locally stable for every positive
/// definite K_ps, K_vs. Its step to eq. 5.37 treats K_ps J⁺J as symmetric,
/// which it is not for a non-uniform diagonal K_ps. A counterexample on the
/// shipped slave: at this configuration, with the joint gains that
/// diag(Jᵀ K J) gives there (all positive, found by the table's sweep with
/// per-configuration gains), the report's own local matrix has an
/// eigenvalue at +2.67 ± 7.11i 1/s, and the finite-difference linearisation
/// of the implemented law agrees.
#[test]
fn hybrid_local_stability_fails_for_some_positive_gains() {
    let model = default_slave();
    let mut cfg = config_for(&model);
    cfg.joint.stiffness = vec![
        445.0228, 529.2550, 86.6522, 170.0498, 84.5772, 96.9496, 30.9027,
    ];
    cfg.joint.damping = vec![15.1838, 17.8102, 4.0095, 6.6099, 3.9448, 4.3306, 2.2712];
    cfg.redundancy.null_joint_damping = Some(0.1755);
    let q = nalgebra::DVector::from_vec(vec![
        -0.361154, 0.817101, -0.187103, -1.015259, 2.413410, 0.774413, -1.562790,
    ]);
    let form = report_local_matrix(&model, &cfg, ControllerKind::Hybrid, &q);
    let (ev, _) = spectrum(&form, 1);
    println!("eq. 5.37 at the counterexample: {}", ev[0]);
    assert!(ev[0].re > 2.0, "{}", ev[0]);
    let (re_fd, _, _) = local_analysis(&model, &cfg, ControllerKind::Hybrid, &q);
    assert!((re_fd - ev[0].re).abs() < 1e-3, "{re_fd} vs {}", ev[0].re);
    // The damping half of 5.37 fails too: δq̇ᵀ(K_vs J⁺J + k_v P)δq̇ is not
    // positive for this non-uniform K_vs (the symmetric part has a
    // negative eigenvalue), so the step needs uniform gains on both sides.
    let (_, _, projector) = remote_site::table2::rest_terms(&model, &cfg, &q); // J⁺J
    let p = nalgebra::DMatrix::<f64>::identity(7, 7) - &projector;
    let kv =
        nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(cfg.joint.damping.clone()));
    let damping = &kv * &projector + p * 0.1755;
    let sym = (&damping + damping.transpose()) * 0.5;
    let lowest = sym.symmetric_eigenvalues().min();
    println!("min eigenvalue of sym(K_vs J⁺J + k_v P): {lowest}");
    assert!(lowest < -0.05, "{lowest}");
    // The same configuration with the one gain set of the table is stable.
    let (re, _, _) = local_analysis(&model, &config_for(&model), ControllerKind::Hybrid, &q);
    assert!(re < 0.0, "{re}");
}

#[test]
fn broken_verdicts_names_each_verdict_the_numbers_break() {
    use remote_site::table2::broken_verdicts;
    use ControllerKind::*;
    let good = vec![
        (PositionPosition, 0.73, 0.74),
        (Hybrid, 0.99, 1.30),
        (Stiffness, 0.005, 0.30),
        (Impedance, 0.0, 0.005),
        (Roic, 0.015, 0.73),
    ];
    assert!(broken_verdicts(&good).is_empty());
    let mut rows = good.clone();
    rows[0].1 = 0.01; // position-position with constant stiffness
    let b = broken_verdicts(&rows);
    assert!(
        b.len() == 1 && b[0].starts_with("position_position"),
        "{b:?}"
    );
    let mut rows = good.clone();
    rows[3].2 = 0.1; // impedance coupled: its own verdict and stiffness's 4 × margin
    let b = broken_verdicts(&rows);
    assert!(b.iter().any(|m| m.starts_with("impedance")), "{b:?}");
    assert!(b.iter().any(|m| m.starts_with("stiffness")), "{b:?}");
    let mut rows = good;
    rows[4].1 = 0.1; // ROIC's stiffness not constant
    assert_eq!(broken_verdicts(&rows).len(), 1);
}

/// The global proxy's far runs against the report's domain, on the first
/// start of each of the table's 20 configurations (the seeds
/// `remote-site table2` uses): the printed position-position law (q_D held
/// at the configuration; Takegaki–Arimoto) converges from every start; the
/// stiffness law fails only where the run passed a singular configuration
/// or started near a half turn; every impedance failure that stayed inside
/// the domain was stopped by the speed guard (none stalled or still moving).
#[test]
fn far_runs_fail_only_outside_the_reports_domain_where_the_report_says_global() {
    use remote_site::table2::far::{converges_from_far, FarCounts, JointTarget};
    let model = default_slave();
    let cfg = config_for(&model);
    let configs = spread_configurations(&model, 20, 2);
    let count = |kind, law| {
        let mut c = FarCounts::default();
        for (i, q) in configs.iter().enumerate() {
            c.add(&converges_from_far(
                &model,
                &cfg,
                kind,
                q,
                2000 + 4 * i as u64,
                law,
            ));
        }
        println!("{kind:?} {law:?}: {c:?}");
        c
    };
    let printed = count(ControllerKind::PositionPosition, JointTarget::Fixed);
    assert_eq!(printed.converged, printed.runs, "{printed:?}");
    let stiffness = count(ControllerKind::Stiffness, JointTarget::FollowsTask);
    assert_eq!(stiffness.failed_inside_domain(), 0, "{stiffness:?}");
    assert!(
        stiffness.converged >= stiffness.runs * 3 / 4,
        "{stiffness:?}"
    );
    let impedance = count(ControllerKind::Impedance, JointTarget::FollowsTask);
    assert_eq!(
        impedance.singular_stalls + impedance.other,
        0,
        "{impedance:?}"
    );
}

/// Table 2 under model error (`--model-error`): the plants are what they
/// say (the payload adds 0.5 kg to the moving mass, the inertia error
/// scales every body by 1.2 or 0.8, the tilt turns gravity by 2°), and the
/// stiffness law on the payload plant sags by m g / K_s (its task
/// stiffness holds an unmodelled weight as it holds a probe), to 1 %; so
/// does the impedance law, which weighs it at the wrist sensor; impedance
/// loses its decoupling to the inertia error; position-position rests
/// under every error.
#[test]
fn model_errors_are_the_plants_they_say_and_a_payload_sags_by_mg_over_k() {
    use remote_site::table2::model_error::{error_row, ModelError};
    let model = default_slave();
    let payload = ModelError::Payload.plant(&model);
    assert!((payload.moving_mass() - model.moving_mass() - 0.5).abs() < 1e-9);
    let inertia = ModelError::Inertia.plant(&model);
    for (i, (b, b0)) in inertia.bodies.iter().zip(&model.bodies).enumerate() {
        let f = if i.is_multiple_of(2) { 1.2 } else { 0.8 };
        assert!((b.inertia.mass - f * b0.inertia.mass).abs() < 1e-12);
        assert!((b.com - b0.com).norm() < 1e-12);
    }
    let tilt = ModelError::Tilt.plant(&model);
    let angle = tilt.gravity.angle(&model.gravity);
    assert!((angle - 2f64.to_radians()).abs() < 1e-12, "{angle}");

    let cfg = config_for(&model);
    let configs = spread_configurations(&model, 2, 2);
    let row = |kind, error| error_row(&model, &cfg, kind, &configs, error, 2);
    // A payload of m held by the task stiffness K sags by m g / K, with no
    // run failing; the stiffness law's K is its own, the impedance law's
    // (which weighs the payload at its wrist sensor, as a real sensor
    // beyond which it hangs would, and holds it as a load) the impedance K.
    let pinned = |k: Option<[f64; 6]>| k.expect("config_for pins the gains")[2];
    for (kind, k) in [
        (
            ControllerKind::Stiffness,
            pinned(cfg.stiffness.stiffness.or(cfg.impedance.stiffness)),
        ),
        (ControllerKind::Impedance, pinned(cfg.impedance.stiffness)),
    ] {
        let r = row(kind, ModelError::Payload);
        let sag = 0.5 * 9.81 / k;
        println!("{kind:?} on the payload plant: {r:?}; m g / K = {sag}");
        assert_eq!(r.failed_runs, 0, "{kind:?}: {r:?}");
        assert!(
            (r.static_error_m - sag).abs() < 0.01 * sag,
            "{kind:?}: {r:?} against {sag}"
        );
        assert!(r.rests(), "{kind:?}: {r:?}");
    }
    // The README's reading: impedance's decoupling (< 0.05 on the exact
    // model, the ranking test) does not survive a ±20 % inertia error, and
    // position-position comes to rest under every error.
    let r = row(ControllerKind::Impedance, ModelError::Inertia);
    println!("impedance on the inertia plant: {r:?}");
    assert!(r.coupling > 0.1, "{r:?}");
    for e in ModelError::ALL {
        let r = row(ControllerKind::PositionPosition, e);
        println!("position-position, {}: {r:?}", e.name());
        assert!(r.rests() && r.failed_runs == 0, "{}: {r:?}", e.name());
    }
}
