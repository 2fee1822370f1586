//! The Liapunov functions of report §5 along slave-only runs: V of eq. 5.3
//! (stiffness control, V = ½ q̇ᵀ M q̇ + ½ eᵀ K e) and of eq. 5.25 (impedance
//! control, with the desired inertia: V = ½ ẋᵀ M_d ẋ + ½ eᵀ K e), from
//! perturbed starts in free space and driven into a wall (where the wall's
//! spring energy ½ K_E δ² joins V, since F_s = −∂U_E/∂x). V may not rise
//! above its running minimum by more than the integrator's error (the
//! torque is held over each 1 ms tick), and must fall to near 0 (free
//! space) or to its contact equilibrium.
//!
//! The redundancy objectives other than null damping are off (Γ₀′ = 0, as
//! eq. 5.14 assumes); the plant is frictionless, its sensor ideal.

use nalgebra::DVector;
use remote_site::lockstep::{default_slave, fixed, slave_home};
use remote_site::table2::{config_for, rig};
use remote_site::ControllerKind;
use teleop_core::{kinetic_energy::kinetic_energy, pose_error, Data};
use teleop_sim::Environment;

/// V along a run of `seconds` towards `target` from the rig's state, with
/// the wall energy of `wall` (point x, normal −x) if any: (V per tick).
fn liapunov_run(
    kind: ControllerKind,
    start: &DVector<f64>,
    wall: Option<(f64, f64)>,
    push: f64,
    seconds: f64,
) -> Vec<f64> {
    let model = default_slave();
    let mut cfg = config_for(&model);
    cfg.redundancy.joint_limit_weight = 0.0;
    let home = slave_home();
    let mut r = rig(&model, &cfg, kind, &home);
    let mut target = r.arm.tool_pose();
    target.translation.x += push;
    let radius = r.arm.settings.tool_radius;
    if let Some((x_wall, k_e)) = wall {
        r.arm.environment = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], k_e, 20.0);
    }
    r.arm.reset(start, &DVector::zeros(start.len()));
    let k = if kind == ControllerKind::Impedance {
        cfg.impedance.stiffness.unwrap()
    } else {
        cfg.stiffness.stiffness.unwrap()
    };
    let m_d = cfg.impedance.inertia.unwrap();
    let mut data = Data::new(&model);
    let mut v = Vec::new();
    let ticks = (seconds / r.period).round() as usize;
    for _ in 0..=ticks {
        let x = r.arm.tool_pose();
        let e = pose_error(&target, &x);
        let potential = 0.5 * (0..6).map(|i| k[i] * e[i] * e[i]).sum::<f64>();
        let kinetic = match kind {
            // eq. 5.3: the arm's whole kinetic energy
            ControllerKind::Stiffness => {
                kinetic_energy(&model, &mut data, &r.arm.state.q, &r.arm.state.qd)
            }
            // eq. 5.25 with M_d: the task's kinetic energy in the desired inertia
            _ => {
                let xd = r.arm.tool_twist().to_vector();
                0.5 * (0..6).map(|i| m_d[i] * xd[i] * xd[i]).sum::<f64>()
            }
        };
        let wall_energy = wall.map_or(0.0, |(x_wall, k_e)| {
            let depth = (x.translation.x + radius - x_wall).max(0.0);
            0.5 * k_e * depth * depth
        });
        v.push(kinetic + potential + wall_energy);
        r.tick(Some(&fixed(target)));
    }
    v
}

/// The largest rise of `v` above its running minimum, over v[0].
fn largest_rise(v: &[f64]) -> f64 {
    let mut low = f64::MAX;
    let mut rise: f64 = 0.0;
    for x in v {
        low = low.min(*x);
        rise = rise.max(x - low);
    }
    rise / v[0]
}

fn perturbed(seed: usize) -> DVector<f64> {
    slave_home() + DVector::from_fn(7, |i, _| 0.08 * (((seed * 7 + i) as f64) * 2.3).sin())
}

#[test]
fn stiffness_liapunov_function_of_eq_5_3_never_rises() {
    for seed in 0..3 {
        let v = liapunov_run(ControllerKind::Stiffness, &perturbed(seed), None, 0.0, 3.0);
        let rise = largest_rise(&v);
        let end = v.last().unwrap() / v[0];
        println!(
            "stiffness seed {seed}: V0 {:.4} J, largest rise {rise:.2e} V0, end {end:.2e} V0",
            v[0]
        );
        assert!(rise < 1e-3, "seed {seed}: V rose by {rise:.3e} of V0");
        assert!(end < 1e-3, "seed {seed}: V ended at {end:.3e} of V0");
    }
}

#[test]
fn impedance_liapunov_function_of_eq_5_25_never_rises() {
    for seed in 0..3 {
        let v = liapunov_run(ControllerKind::Impedance, &perturbed(seed), None, 0.0, 3.0);
        let rise = largest_rise(&v);
        let end = v.last().unwrap() / v[0];
        println!(
            "impedance seed {seed}: V0 {:.4} J, largest rise {rise:.2e} V0, end {end:.2e} V0",
            v[0]
        );
        assert!(rise < 1e-3, "seed {seed}: V rose by {rise:.3e} of V0");
        assert!(end < 1e-3, "seed {seed}: V ended at {end:.3e} of V0");
    }
}

/// Driven 2 cm into a 5000 N/m wall 5 mm away: V with the wall's energy
/// still never rises, and settles at the contact equilibrium's value.
#[test]
fn liapunov_functions_never_rise_in_contact() {
    let model = default_slave();
    let start = slave_home();
    let x0 = {
        let cfg = config_for(&model);
        let mut r = rig(&model, &cfg, ControllerKind::Stiffness, &start);
        r.arm.tool_pose().translation.x + r.arm.settings.tool_radius
    };
    for kind in [ControllerKind::Stiffness, ControllerKind::Impedance] {
        let v = liapunov_run(kind, &start, Some((x0 + 0.005, 5000.0)), 0.025, 3.0);
        let rise = largest_rise(&v);
        let last = &v[v.len() - 200..];
        let settled = (last[0] - last[last.len() - 1]).abs() / v[0];
        println!(
            "{kind:?} in contact: V0 {:.4} J, largest rise {rise:.2e} V0, end {:.3} V0",
            v[0],
            v.last().unwrap() / v[0]
        );
        assert!(
            rise < 1e-3,
            "{kind:?}: V rose by {rise:.3e} of V0 in contact"
        );
        assert!(settled < 1e-6, "{kind:?}: V still changing at the end");
        assert!(v.last().unwrap() < &v[0]);
    }
}

/// The null-motion damping is dissipative for every joint velocity, as
/// eq. 5.13–5.16 (stiffness) and 5.37 (hybrid) need: with the reference at
/// the tool's own pose and twist (e = ė = 0) the torque beyond gravity is
/// the projected null damping alone, and its power q̇ᵀ(τ − g) is ≤ 0 for
/// random q̇ at random configurations. (−k (I − J⁺J) M q̇, the law before,
/// fails this: the cross term of M between the null space and its
/// complement makes it positive for some q̇.)
#[test]
fn null_damping_power_is_never_positive() {
    use rand::{Rng, SeedableRng};
    let model = default_slave();
    let mut cfg = config_for(&model);
    cfg.redundancy.joint_limit_weight = 0.0;
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let mut data = Data::new(&model);
    // Impedance and ROIC add velocity terms of their own (C q̇ − JᵀΛJ̇q̇), so
    // τ − g is not their null damping alone; theirs is −k N M q̇ = −k (M − JᵀΛJ) q̇.
    for kind in [ControllerKind::Stiffness, ControllerKind::Hybrid] {
        let mut worst: f64 = f64::MIN;
        for q in remote_site::table2::spread_configurations(&model, 10, 5) {
            let mut r = rig(&model, &cfg, kind, &q);
            for _ in 0..20 {
                let qd = DVector::from_fn(7, |_, _| rng.random_range(-0.5..0.5));
                teleop_core::jacobian::tip_jacobian(&model, &mut data, &q);
                let twist = teleop_core::Twist::from_vector(&nalgebra::Vector6::from_iterator(
                    (&data.jacobian * &qd).iter().copied(),
                ));
                let reference = remote_site::SlaveReference {
                    pose: data.base_from_tip,
                    twist,
                    elbow: None,
                    time: 0.0,
                    received: 0.0,
                };
                let tau = r
                    .controller
                    .step(&q, &qd, None, Some(&reference), r.period)
                    .clone();
                let g = teleop_core::rnea::gravity_torque(&model, &mut data, &q).clone();
                let power = qd.dot(&(tau - g));
                worst = worst.max(power / qd.norm_squared());
            }
        }
        println!("{kind:?}: largest q̇ᵀ(τ − g)/|q̇|² = {worst:.3e}");
        assert!(
            worst <= 1e-9,
            "{kind:?}: the null damping injected power ({worst:.3e})"
        );
    }
}

/// The identities behind §5's proofs, tick by tick, from starts 0.5 rad
/// off on every joint (inside the report's domain: σ_min(J) ≥ 0.02 all
/// along): V(t) − V(0) = −∫ P dt with P the dissipation the proof names —
/// stiffness control (eq. 5.14 with the null damping of 5.2):
/// P = ẋᵀ K_vs ẋ + k_v q̇ᵀ (I − J⁺J) q̇; impedance (eq. 5.25 with M_d):
/// P = ẋᵀ D ẋ. The residual stays within 0.2 % of V(0), the integrator's
/// share (torque held over each 0.25 ms tick of the ideal arm, no joint
/// limits or safety holds: `table2::far::ideal_rig`); the dissipated energy itself is
/// most of V(0), so a law off by a damping term misses it by far more.
#[test]
fn liapunov_identities_hold_tick_by_tick_from_half_a_radian() {
    use teleop_core::jacobian::tip_jacobian;
    use teleop_core::opspace::sigma_min_from_transpose;
    let model = default_slave();
    let mut cfg = config_for(&model);
    cfg.redundancy.joint_limit_weight = 0.0;
    let home = slave_home();
    let mut data = Data::new(&model);
    for kind in [ControllerKind::Stiffness, ControllerKind::Impedance] {
        let mut checked = 0;
        for seed in 0..4 {
            let start =
                &home + DVector::from_fn(7, |i, _| 0.5 * (((seed * 7 + i) as f64) * 2.3).sin());
            // The ideal arm and the law alone, as the proofs have them.
            let mut r = remote_site::table2::far::ideal_rig(&model, &cfg, kind, &home);
            let target = r.arm.tool_pose();
            r.arm.reset(&start, &DVector::zeros(7));
            let (k, d) = match kind {
                ControllerKind::Impedance => (
                    cfg.impedance.stiffness.unwrap(),
                    cfg.impedance.damping.unwrap(),
                ),
                _ => (
                    cfg.stiffness.stiffness.unwrap(),
                    cfg.stiffness.damping.unwrap(),
                ),
            };
            let m_d = cfg.impedance.inertia.unwrap();
            let k_v = r.controller.null_joint_damping();
            let (dt, ticks) = (r.period, (3.0 / r.period).round() as usize);
            let (mut v0, mut dissipated, mut last_p) = (None, 0.0, None);
            let mut null_share = 0.0;
            let (mut worst, mut sigma_low): (f64, f64) = (0.0, f64::MAX);
            for _ in 0..=ticks {
                let (q, qd) = (r.arm.state.q.clone(), r.arm.state.qd.clone());
                tip_jacobian(&model, &mut data, &q);
                sigma_low = sigma_low.min(sigma_min_from_transpose(&data.jacobian.transpose()));
                let xd = r.arm.tool_twist().to_vector();
                let e = pose_error(&target, &r.arm.tool_pose());
                let potential = 0.5 * (0..6).map(|i| k[i] * e[i] * e[i]).sum::<f64>();
                let task = (0..6).map(|i| d[i] * xd[i] * xd[i]).sum::<f64>(); // ẋᵀ D ẋ
                let (kinetic, p) = if kind == ControllerKind::Stiffness {
                    // I − J⁺J with the damped pseudo-inverse the law uses.
                    let (_, _, jpj) = remote_site::table2::rest_terms(&model, &cfg, &q);
                    let null = nalgebra::DMatrix::<f64>::identity(7, 7) - jpj;
                    let ke = kinetic_energy(&model, &mut data, &q, &qd);
                    null_share += k_v * qd.dot(&(&null * &qd)) * dt;
                    (ke, task + k_v * qd.dot(&(&null * &qd)))
                } else {
                    (
                        0.5 * (0..6).map(|i| m_d[i] * xd[i] * xd[i]).sum::<f64>(),
                        task,
                    )
                };
                let v = kinetic + potential;
                if let Some(p0) = last_p {
                    dissipated += 0.5 * (p0 + p) * dt; // ∫ P dt, trapezoid
                }
                last_p = Some(p);
                let v_start = *v0.get_or_insert(v);
                worst = worst.max((v - v_start + dissipated).abs() / v_start);
                r.tick(Some(&fixed(target)));
            }
            let v_start = v0.unwrap();
            println!(
                "{kind:?} seed {seed}: V0 {v_start:.3} J, dissipated {:.3} V0 (null damping {:.2e} V0), σ_min along {sigma_low:.3}, largest |ΔV + ∫P| {worst:.2e} V0",
                dissipated / v_start,
                null_share / v_start
            );
            if sigma_low < 0.02 {
                continue; // left the report's domain
            }
            checked += 1;
            assert!(
                dissipated > 0.5 * v_start,
                "{kind:?} seed {seed}: {dissipated}"
            );
            assert!(
                worst < 1e-2,
                "{kind:?} seed {seed}: residual {worst:.3e} of V0"
            );
        }
        assert!(
            checked >= 2,
            "{kind:?}: only {checked} starts stayed in the domain"
        );
    }
}
