//! The five controllers in simulation: convergence, tip stiffness, contact
//! equilibrium, the impedance closed loop, and bad input.

use nalgebra::{DVector, IsometryMatrix3, Translation3, Vector3};
use remote_site::lockstep::{default_slave, fixed, slave_home, SlaveRig};
use remote_site::table2::spread_configurations;
use remote_site::{ControllerKind, Fault, RemoteConfig, SlaveReference};
use teleop_core::{Twist, Wrench};
use teleop_sim::Environment;

fn rig(kind: ControllerKind, env: Environment) -> SlaveRig {
    SlaveRig::new(
        default_slave(),
        RemoteConfig::default(),
        kind,
        &slave_home(),
        env,
    )
    .unwrap()
}

fn shifted(pose: &IsometryMatrix3<f64>, d: Vector3<f64>) -> IsometryMatrix3<f64> {
    IsometryMatrix3::from_parts(
        Translation3::from(pose.translation.vector + d),
        pose.rotation,
    )
}

#[test]
fn every_controller_converges_from_a_perturbed_state() {
    for kind in ControllerKind::ALL {
        let mut r = rig(kind, Environment::default());
        let target = r.arm.tool_pose();
        let q = slave_home() + DVector::from_vec(vec![0.08, -0.06, 0.05, 0.07, -0.05, 0.06, 0.08]);
        r.arm.reset(&q, &DVector::zeros(7));
        let trace = r.run(3.0, |_| Some(fixed(target)));
        let last = trace.last().unwrap();
        let e = teleop_core::pose_error(&target, &last.tool_pose);
        println!(
            "{kind:?}: final error {:.2e} m {:.2e} rad",
            e.fixed_rows::<3>(0).norm(),
            e.fixed_rows::<3>(3).norm()
        );
        assert!(e.fixed_rows::<3>(0).norm() < 1e-3, "{kind:?}: {e}");
        assert!(e.fixed_rows::<3>(3).norm() < 1e-2, "{kind:?}: {e}");
        assert!(last.qd.amax() < 0.02, "{kind:?} still moving: {}", last.qd);
    }
}

/// slave7's gains as derived at its home, written into the configuration
/// so that every configuration of a sweep runs the same K (left open, the
/// gains are derived anew at each start).
fn pinned_gains() -> RemoteConfig {
    let mut cfg = RemoteConfig::default();
    let s =
        remote_site::arm_setup::SlaveSetup::resolve(&default_slave(), &cfg, Some(&slave_home()))
            .unwrap();
    s.pin(&mut cfg);
    cfg.arm.start.clear();
    cfg
}

/// Steady-state tip stiffness along x, y, z under a 5 N probe force.
fn tip_stiffness(kind: ControllerKind, q0: &DVector<f64>) -> [f64; 3] {
    let mut out = [0.0; 3];
    for axis in 0..3 {
        let mut r = SlaveRig::new(
            default_slave(),
            pinned_gains(),
            kind,
            q0,
            Environment::default(),
        )
        .unwrap();
        let target = r.arm.tool_pose();
        let mut f = Vector3::zeros();
        f[axis] = 5.0;
        r.arm.external_wrench = Wrench::new(f, Vector3::zeros());
        let trace = r.run(2.5, |_| Some(fixed(target)));
        let dx = trace.last().unwrap().tool_pose.translation.vector - target.translation.vector;
        out[axis] = 5.0 / dx[axis];
    }
    out
}

#[test]
fn tip_stiffness_is_k_for_stiffness_impedance_and_roic() {
    for kind in [
        ControllerKind::Stiffness,
        ControllerKind::Impedance,
        ControllerKind::Roic,
    ] {
        let k = tip_stiffness(kind, &slave_home());
        println!("{kind:?}: {k:?}");
        for v in k {
            assert!((v - 1000.0).abs() < 20.0, "{kind:?}: {k:?}");
        }
    }
}

#[test]
fn joint_space_controllers_stiffness_varies_with_configuration() {
    // Report eq. 4.5 and 4.9: J̄ᵀ K_q J⁺ depends on q. Quantified over 6 configurations.
    let configs = spread_configurations(&default_slave(), 6, 11);
    for kind in [
        ControllerKind::PositionPosition,
        ControllerKind::Hybrid,
        ControllerKind::Impedance,
    ] {
        let values: Vec<f64> = configs
            .iter()
            .flat_map(|q| tip_stiffness(kind, q))
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let sd =
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt();
        let (lo, hi) = values
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        println!(
            "{kind:?}: stiffness {lo:.0}..{hi:.0} N/m, cv {:.3}",
            sd / mean
        );
        if kind == ControllerKind::Impedance {
            assert!(sd / mean < 1e-3);
        } else {
            // Hybrid can even show a negative directional stiffness: with a
            // non-uniform K_q, K_q J⁺ e cannot balance Jᵀ F and the arm drifts
            // in its null space (no static equilibrium, report §5.5: local only).
            assert!(
                sd / mean > 0.2,
                "{kind:?} stiffness should vary with the configuration"
            );
        }
    }
}

#[test]
fn stiffness_control_contact_equilibrium_matches_eq_5_23() {
    // A wall normal to x at x_E; the master commands 2 cm into it.
    // x'_m = (K_ps + K_E)⁻¹ (K_ps x_m + K_E x_E), per axis along the normal.
    let k_ps = 1000.0;
    for k_e in [2000.0, 10000.0] {
        let mut r = rig(ControllerKind::Stiffness, Environment::default());
        let home = r.arm.tool_pose();
        let radius = r.arm.settings.tool_radius;
        let x_wall = home.translation.x + 0.005; // tool surface 5 mm from the wall
        r.arm.environment = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], k_e, 20.0);
        let target = shifted(&home, Vector3::new(0.025, 0.0, 0.0));
        let trace = r.run(3.0, |_| Some(fixed(target)));
        let x = trace.last().unwrap().tool_pose.translation.x;
        // The wall acts on the sphere surface: x_E for the tool centre is x_wall − r.
        let x_e = x_wall - radius;
        let x_m = target.translation.x;
        let expected = (k_ps * x_m + k_e * x_e) / (k_ps + k_e);
        println!("K_E {k_e}: x {x:.6} expected {expected:.6}");
        assert!((x - expected).abs() < 2e-4, "K_E {k_e}: {x} vs {expected}");
    }
}

#[test]
fn impedance_closed_loop_in_contact_obeys_the_target_impedance() {
    // Tolerance: the residual stays within 5 % of the peak contact force
    // outside the 20 ms after impact, and its RMS within 1 %.
    // Drive into a stiff wall with a moving reference; check
    // M_d ë + D ė + K e = −F_s (e = x_m − x_s) along the wall normal, with ë by
    // central differences of the sampled motion and F_s the true contact force.
    let cfg = RemoteConfig::default();
    // The gains the controller derives for slave7 at its home.
    let g =
        remote_site::arm_setup::SlaveSetup::resolve(&default_slave(), &cfg, Some(&slave_home()))
            .unwrap()
            .gains
            .impedance;
    let (m, d, k) = (g.inertia[0], g.damping[0], g.stiffness[0]);
    // Ideal joints (no friction): the closed loop is a claim about the rigid-body model.
    let settings = teleop_sim::SimArmSettings {
        viscous_friction: vec![0.0; 7],
        sensor: Some(Default::default()),
        ..Default::default()
    };
    let mut r = SlaveRig::with_arm_settings(
        default_slave(),
        cfg.clone(),
        ControllerKind::Impedance,
        &slave_home(),
        Environment::default(),
        settings,
    )
    .unwrap();
    let home = r.arm.tool_pose();
    let x_wall = home.translation.x + 0.015 + 0.01;
    r.arm.environment = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], 5000.0, 10.0);
    let v = 0.05; // m/s towards the wall for 0.6 s, then hold
    let reference = |t: f64| {
        let s = t.min(0.6);
        let vel = if t < 0.6 { v } else { 0.0 };
        Some(SlaveReference {
            pose: shifted(&home, Vector3::new(v * s, 0.0, 0.0)),
            twist: Twist::new(Vector3::new(vel, 0.0, 0.0), Vector3::zeros()),
            elbow: None,
            time: 0.0,
            received: 0.0,
        })
    };
    let trace = r.run(1.5, reference);
    let dt = r.period;
    let mut worst: f64 = 0.0;
    let mut worst_estimate: f64 = 0.0;
    let mut worst_at = 0.0;
    let mut scale: f64 = 0.0;
    // The first 20 ms after impact are left out: there the contact force
    // jumps within one 1 ms control period and sampling, not the law, dominates.
    let onset = trace
        .iter()
        .find(|s| s.contact.force.x.abs() > 0.0)
        .map(|s| s.time)
        .unwrap_or(f64::MAX);
    let mut sum_sq = 0.0;
    let mut count = 0.0;
    for i in 2..trace.len() - 2 {
        let t = trace[i].time;
        if t >= onset - 0.003 && t < onset + 0.02 {
            continue;
        }
        let x_m = home.translation.x + v * t.min(0.6);
        let xd_m = if t < 0.6 { v } else { 0.0 };
        let e = x_m - trace[i].tool_pose.translation.x;
        let ed = xd_m - trace[i].tool_twist.linear.x;
        let xdd =
            (trace[i + 1].tool_twist.linear.x - trace[i - 1].tool_twist.linear.x) / (2.0 * dt);
        let edd = -xdd; // ẍ_m = 0 except at the kink at 0.6 s
        if (t - 0.6).abs() < 0.01 {
            continue;
        }
        let f_s = trace[i].contact.force.x;
        let residual = m * edd + d * ed + k * e + f_s;
        if residual.abs() > worst {
            worst_at = t;
        }
        sum_sq += residual * residual;
        count += 1.0;
        worst = worst.max(residual.abs());
        // With the wrench the controller fed back (the sensor reading minus the
        // tool's weight; it still contains the probe's 0.15 kg inertial force).
        let f_hat = trace[i - 1].wrench_estimate.force.x;
        worst_estimate = worst_estimate.max((m * edd + d * ed + k * e + f_hat).abs());
        scale = scale.max(f_s.abs());
    }
    println!(
        "peak contact force {scale:.2} N, worst residual {worst:.3} N at {worst_at:.3} s (true force), {worst_estimate:.3} N (fed-back estimate)"
    );
    assert!(scale > 10.0, "the run must reach the wall");
    let rms = (sum_sq / count).sqrt();
    println!("rms residual {rms:.4} N");
    assert!(
        worst < 0.05 * scale,
        "residual {worst} N vs force scale {scale} N"
    );
    assert!(rms < 0.01 * scale, "rms residual {rms} N");
}

#[test]
fn bad_references_and_readings_hold_with_finite_torques() {
    use teleop_core::arm_io::WristWrench;
    let mut r = rig(ControllerKind::Impedance, Environment::default());
    let home = r.arm.tool_pose();
    let q = slave_home();
    let qd = DVector::zeros(7);
    let mut bad_pose = home;
    bad_pose.translation.x = f64::NAN;
    let cases: Vec<(SlaveReference, Fault)> = vec![
        (fixed(bad_pose), Fault::NonFiniteReference),
        (
            fixed(shifted(&home, Vector3::new(5.0, 0.0, 0.0))),
            Fault::TargetOutsideWorkspace,
        ),
        (
            // Towards the shoulder: inside the sphere the slave follows in,
            // 0.35 m from the tool (more than `max_target_distance`).
            fixed(shifted(&home, Vector3::new(-0.35, 0.0, 0.0))),
            Fault::TargetTooFar,
        ),
        (
            SlaveReference {
                pose: home,
                twist: Twist::new(Vector3::new(50.0, 0.0, 0.0), Vector3::zeros()),
                elbow: None,
                time: 0.0,
                received: 0.0,
            },
            Fault::ReferenceTooFast,
        ),
        (
            SlaveReference {
                pose: home,
                twist: Twist::default(),
                elbow: Some(Vector3::new(f64::INFINITY, 0.0, 0.0)),
                time: 0.0,
                received: 0.0,
            },
            Fault::NonFiniteReference,
        ),
    ];
    for (reference, fault) in cases {
        let tau = r
            .controller
            .step(&q, &qd, None, Some(&reference), 0.001)
            .clone();
        assert_eq!(r.controller.status.fault, Some(fault));
        assert!(r.controller.status.holding);
        assert!(tau.iter().all(|t| t.is_finite()));
    }
    // A non-finite or absurd wrench reading is not used.
    for w in [f64::NAN, 1e6] {
        let reading = WristWrench {
            wrench_in_sensor: Wrench::new(Vector3::new(w, 0.0, 0.0), Vector3::zeros()),
        };
        let tau = r
            .controller
            .step(&q, &qd, Some(&reading), Some(&fixed(home)), 0.001)
            .clone();
        assert_eq!(r.controller.status.fault, Some(Fault::BadWrench));
        assert!(tau.iter().all(|t| t.is_finite()));
    }
    // A non-finite state: the last good gravity torque, not zero (zero drops the arm).
    r.controller.step(&q, &qd, None, None, 0.001);
    let g = r.controller.data.gravity_torque.clone();
    assert!(g.amax() > 1.0, "the slave's joints carry weight: {g}");
    let mut q_bad = q.clone();
    q_bad[2] = f64::NAN;
    let tau = r
        .controller
        .step(&q_bad, &qd, None, Some(&fixed(home)), 0.001)
        .clone();
    assert_eq!(r.controller.status.fault, Some(Fault::InvalidState));
    assert_eq!(tau, g, "held gravity compensation");
    assert!(!r.controller.status.stop, "within the grace");
    // After the faults, a good reference is followed again.
    r.controller.step(&q, &qd, None, Some(&fixed(home)), 0.001);
    assert!(!r.controller.status.holding);
}

#[test]
fn holding_keeps_the_pose_when_the_reference_stops() {
    for kind in ControllerKind::ALL {
        let mut r = rig(kind, Environment::default());
        let home = r.arm.tool_pose();
        r.run(0.3, |_| Some(fixed(home)));
        let trace = r.run(1.0, |_| None);
        let drift =
            (trace.last().unwrap().tool_pose.translation.vector - home.translation.vector).norm();
        assert!(trace.iter().all(|s| s.holding));
        assert!(drift < 1e-3, "{kind:?} drifted {drift} m while holding");
    }
}

/// A held arm keeps its pose against a load: 8 N on the tool during a hold
/// moves it by about F/K and then stops (a controller that re-captured its
/// target every hold tick — position-position's q_D did — is a pure damper
/// and keeps sliding at F/D). Hybrid control is the exception by its law:
/// with a non-uniform diagonal K_q, K_q J⁺ e spans only part of the row
/// space of J, so no error balances a general load Jᵀ F, and a held hybrid
/// arm creeps along its self-motion at the speed its null damping allows
/// (measured: 3.3 cm/s under 8 N; docs/COMPONENTS.md).
#[test]
fn holding_resists_a_load() {
    for kind in ControllerKind::ALL {
        let mut r = rig(kind, Environment::default());
        let home = r.arm.tool_pose();
        r.run(0.3, |_| Some(fixed(home)));
        r.arm.external_wrench = Wrench::new(Vector3::new(0.0, 8.0, 0.0), Vector3::zeros());
        let first = r.run(1.5, |_| None);
        let second = r.run(1.0, |_| None);
        let at = |s: &remote_site::lockstep::Sample| s.tool_pose.translation.vector;
        let moved = (at(first.last().unwrap()) - home.translation.vector).norm();
        let creep = (at(second.last().unwrap()) - at(first.last().unwrap())).norm();
        println!("{kind:?}: moved {moved:.4} m under 8 N, then {creep:.2e} m in 1 s");
        assert!(second.iter().all(|s| s.holding));
        if kind == ControllerKind::Hybrid {
            assert!(
                creep > 1e-3,
                "hybrid found an equilibrium under a general load"
            );
            continue;
        }
        assert!(moved < 0.05, "{kind:?} gave way {moved} m under 8 N");
        assert!(
            creep < 1e-3,
            "{kind:?} kept sliding: {creep} m in the last second"
        );
    }
}

/// The wrench the operator is sent is the environment's, not the tool's
/// swing: the tool shaken in free space (3 cm at 3 Hz along y, every law)
/// swings the sensor's reading by newtons, while the wrench reported
/// (reading less the tool's weight and I_t ẍ + b at its measured
/// acceleration) stays under 5 % of that swing; pushed 2 cm into a wall and
/// at rest, the wrench reported is the contact's to 1 %, so contact is
/// still felt whole.
#[test]
fn the_wrench_sent_is_the_environments_not_the_tools_swing() {
    use std::f64::consts::TAU;
    use teleop_core::arm_io::ArmIo;
    let (a, w) = (0.03, TAU * 3.0);
    for kind in ControllerKind::ALL {
        let mut r = rig(kind, Environment::default());
        let start = r.arm.tool_pose();
        let (mut first, mut swing, mut sent): (Option<Vector3<f64>>, f64, f64) = (None, 0.0, 0.0);
        for i in 0..2000 {
            let t = i as f64 * r.period;
            let mut reference = fixed(shifted(&start, Vector3::new(0.0, a * (w * t).sin(), 0.0)));
            reference.twist.linear = Vector3::new(0.0, a * w * (w * t).cos(), 0.0);
            r.tick(Some(&reference));
            if i >= 10 {
                sent = sent.max(r.controller.status.wrench.force.norm());
            }
            if let Some(f) = r.arm.read_wrist_wrench().map(|w| w.wrench_in_sensor.force) {
                swing = swing.max((f - *first.get_or_insert(f)).norm());
            }
        }
        println!("{kind:?}: the reading swings {swing:.2} N, the wrench sent at most {sent:.3} N");
        assert!(swing > 1.0, "{kind:?}: the tool did not swing ({swing} N)");
        assert!(
            sent < 0.05 * swing,
            "{kind:?}: {sent} N sent against a {swing} N swing"
        );
        // At rest against a wall.
        let mut r = rig(kind, Environment::default());
        let home = r.arm.tool_pose();
        let x_wall = home.translation.x + 0.005;
        r.arm.environment = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], 5000.0, 20.0);
        let target = shifted(&home, Vector3::new(0.025, 0.0, 0.0));
        let trace = r.run(3.0, |_| Some(fixed(target)));
        let last = trace.last().unwrap();
        let (felt, contact) = (last.wrench_estimate.force, last.contact.force);
        println!("{kind:?}: at the wall {felt:?} N sent, contact {contact:?} N");
        assert!(contact.norm() > 1.0, "{kind:?}: no contact");
        assert!(
            (felt - contact).norm() < 0.01 * contact.norm(),
            "{kind:?}: {felt} vs {contact}"
        );
    }
}
