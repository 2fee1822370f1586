//! Redundancy objectives (report §2, Table 1): no tip acceleration from any
//! null-space torque, analytic gradients against finite differences, and the
//! effect of each objective in simulation.

use nalgebra::{DVector, Vector3, Vector6};
use remote_site::config::{RedundancyConfig, Region};
use remote_site::lockstep::{default_slave, fixed, SlaveRig};
use remote_site::redundancy::{joint_limits, transmission, Redundancy};
use remote_site::table2::spread_configurations;
use remote_site::{ControllerKind, RemoteConfig, SlaveReference};
use teleop_core::{
    jacobian::tip_jacobian,
    manipulability::{force_transmission_ratio, velocity_transmission_ratio},
    opspace::{operational_space, OpSpaceSettings},
    Data, Twist,
};
use teleop_sim::Environment;

fn all_on() -> RedundancyConfig {
    RedundancyConfig {
        elbow_tracking_weight: 1.0,
        elbow_obstacle_weight: 1.0,
        elbow_obstacles: vec![Region {
            center: [0.2, 0.0, 0.6],
            radius: 0.1,
        }],
        elbow_obstacle_influence: 0.3,
        mechanical_advantage_weight: 1.0,
        velocity_ratio_weight: 1.0,
        joint_limit_threshold: 1.0,
        ..Default::default()
    }
}

#[test]
fn every_objective_causes_no_tip_acceleration() {
    let model = default_slave();
    let mut data = Data::new(&model);
    let settings = OpSpaceSettings::default();
    let configs = spread_configurations(&model, 20, 5);
    let single = |f: fn(&mut RedundancyConfig)| {
        let mut c = RedundancyConfig {
            null_damping: 0.0,
            joint_limit_weight: 0.0,
            ..all_on()
        };
        c.elbow_tracking_weight = 0.0;
        c.elbow_obstacle_weight = 0.0;
        c.mechanical_advantage_weight = 0.0;
        c.velocity_ratio_weight = 0.0;
        f(&mut c);
        c
    };
    let objectives: Vec<(&str, RedundancyConfig)> = vec![
        ("joint limits", single(|c| c.joint_limit_weight = 1.0)),
        ("elbow tracking", single(|c| c.elbow_tracking_weight = 1.0)),
        ("elbow obstacles", single(|c| c.elbow_obstacle_weight = 1.0)),
        (
            "mechanical advantage",
            single(|c| c.mechanical_advantage_weight = 1.0),
        ),
        ("velocity ratio", single(|c| c.velocity_ratio_weight = 1.0)),
        ("null damping", single(|c| c.null_damping = 5.0)),
        ("all", all_on()),
    ];
    for (name, cfg) in objectives {
        let mut red = Redundancy::new(&model, cfg, "slave_elbow").unwrap();
        let mut largest: f64 = 0.0;
        for q in &configs {
            let qd = DVector::from_fn(7, |i, _| 0.3 * ((i as f64) - 3.0));
            operational_space(&model, &mut data, q, &qd, &settings);
            let elbow = Vector3::new(0.1, 0.2, 0.5);
            red.evaluate(
                &model,
                &data,
                &data.mass_matrix.clone(),
                q,
                &qd,
                Some(&elbow),
                remote_site::redundancy::NullDamping::Inertial,
            );
            let minv = data.mass_matrix.clone().cholesky().unwrap().inverse();
            let acc = &data.jacobian * (&minv * (&data.nullspace * &red.gamma));
            let unprojected = &data.jacobian * (&minv * &red.gamma);
            largest = largest.max(red.gamma.amax());
            assert!(
                acc.amax() <= 1e-9 * (1.0 + unprojected.amax()),
                "{name}: ‖J M⁻¹ N Γ₀‖ = {} (unprojected {})",
                acc.amax(),
                unprojected.amax()
            );
        }
        assert!(largest > 0.0, "{name}: the objective never acted");
    }
}

#[test]
fn joint_limit_gradient_matches_finite_differences() {
    let model = default_slave();
    let (eta, t) = (0.05, 0.5);
    for q in spread_configurations(&model, 20, 9) {
        // Push some joints near their limits.
        let mut q = q;
        q[3] = model.joints[3].limits.upper - 0.1;
        q[5] = model.joints[5].limits.lower + 0.2;
        let mut grad = DVector::zeros(7);
        joint_limits::add_gradient(&model, &q, eta, t, 1.0, &mut grad);
        for i in 0..7 {
            let h = 1e-7;
            let mut qp = q.clone();
            qp[i] += h;
            let mut qm = q.clone();
            qm[i] -= h;
            let fd = (joint_limits::potential(&model, &qp, eta, t)
                - joint_limits::potential(&model, &qm, eta, t))
                / (2.0 * h);
            assert!(
                (grad[i] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "joint {i}: {} vs {fd}",
                grad[i]
            );
        }
    }
}

#[test]
fn transmission_gradients_match_finite_differences() {
    // Γ_MMA = −k ∇(½‖Jᵀu‖²), Γ_MVR = −k ∇(½ uᵀ(JJᵀ)⁻¹u), by central differences of the potentials.
    let model = default_slave();
    let mut data = Data::new(&model);
    let u = Vector6::new(0.0, 0.6, -0.8, 0.0, 0.0, 0.0);
    let u_m = |data: &mut Data, q: &DVector<f64>| {
        tip_jacobian(&model, data, q);
        0.5 * (data.jacobian.transpose() * u).norm_squared()
    };
    let u_v = |data: &mut Data, q: &DVector<f64>| {
        tip_jacobian(&model, data, q);
        let jjt = teleop_core::manipulability::jjt(&data.jacobian);
        0.5 * u.dot(&jjt.cholesky().unwrap().solve(&u))
    };
    // Both at once (one lane each) along different directions, with
    // different gains: the sum of both potentials' gradients.
    let u_both = Vector6::new(0.3, 0.0, 0.0, 0.0, 0.8, -0.52);
    let k_both = 0.7;
    let u_v_both = |data: &mut Data, q: &DVector<f64>| {
        tip_jacobian(&model, data, q);
        let jjt = teleop_core::manipulability::jjt(&data.jacobian);
        0.5 * u_both.dot(&jjt.cholesky().unwrap().solve(&u_both))
    };
    for q in spread_configurations(&model, 20, 3) {
        tip_jacobian(&model, &mut data, &q);
        let p = data.base_from_tip.translation.vector;
        let mut g_both = DVector::zeros(7);
        let (alpha, beta) = transmission::add_transmission(
            &data.motion_subspace,
            &data.jacobian,
            &p,
            Some((&u, 1.0)),
            Some((&u_both, k_both)),
            &mut g_both,
        );
        let alpha_ref = teleop_core::manipulability::force_transmission_ratio(&data.jacobian, &u);
        let beta_ref =
            teleop_core::manipulability::velocity_transmission_ratio(&data.jacobian, &u_both);
        assert!(
            (alpha - alpha_ref).abs() < 1e-12 * alpha_ref,
            "α {alpha} vs {alpha_ref}"
        );
        assert!(
            (beta - beta_ref).abs() < 1e-12 * beta_ref,
            "β {beta} vs {beta_ref}"
        );
        // Each alone (the other lane empty).
        let mut g_m = DVector::zeros(7);
        transmission::add_transmission(
            &data.motion_subspace,
            &data.jacobian,
            &p,
            Some((&u, 1.0)),
            None,
            &mut g_m,
        );
        let mut g_v = DVector::zeros(7);
        transmission::add_transmission(
            &data.motion_subspace,
            &data.jacobian,
            &p,
            None,
            Some((&u, 1.0)),
            &mut g_v,
        );
        for i in 0..7 {
            let h = 1e-6;
            let mut qp = q.clone();
            qp[i] += h;
            let mut qm = q.clone();
            qm[i] -= h;
            let fd_m = (u_m(&mut data, &qp) - u_m(&mut data, &qm)) / (2.0 * h);
            let fd_v = (u_v(&mut data, &qp) - u_v(&mut data, &qm)) / (2.0 * h);
            assert!(
                (g_m[i] + fd_m).abs() < 1e-6 * (1.0 + fd_m.abs()),
                "MMA {i}: {} vs {}",
                g_m[i],
                -fd_m
            );
            assert!(
                (g_v[i] + fd_v).abs() < 1e-6 * (1.0 + fd_v.abs()),
                "MVR {i}: {} vs {}",
                g_v[i],
                -fd_v
            );
            let fd_both =
                fd_m + k_both * (u_v_both(&mut data, &qp) - u_v_both(&mut data, &qm)) / (2.0 * h);
            assert!(
                (g_both[i] + fd_both).abs() < 1e-6 * (1.0 + fd_both.abs()),
                "MMA and MVR at once {i}: {} vs {}",
                g_both[i],
                -fd_both
            );
        }
    }
}

fn config_with(red: RedundancyConfig) -> RemoteConfig {
    RemoteConfig {
        redundancy: red,
        ..Default::default()
    }
}

/// A start away from the symmetric home (where some gradients are orthogonal to the null space).
fn asymmetric() -> DVector<f64> {
    DVector::from_vec(vec![0.3, -0.3, 0.4, -2.2, 0.2, 1.9, 0.785])
}

fn impedance_rig(red: RedundancyConfig) -> SlaveRig {
    impedance_rig_at(red, &asymmetric())
}

fn impedance_rig_at(red: RedundancyConfig, q0: &DVector<f64>) -> SlaveRig {
    SlaveRig::new(
        default_slave(),
        config_with(red),
        ControllerKind::Impedance,
        q0,
        Environment::default(),
    )
    .unwrap()
}

/// Distance of each joint to its nearest limit.
fn margin(q: &DVector<f64>) -> f64 {
    let model = default_slave();
    model
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| (q[i] - j.limits.lower).min(j.limits.upper - q[i]))
        .fold(f64::MAX, f64::min)
}

#[test]
fn joint_limit_avoidance_keeps_joints_off_their_limits_during_a_self_motion_sweep() {
    // Elbow tracking drags the elbow sideways (self-motion with the tool fixed);
    // without limit avoidance a joint reaches its limit. (The potential
    // alone: the limit hold, which acts within 0.1 rad whatever the
    // objectives, is off.)
    let run = |limit_weight: f64| {
        let mut config = config_with(RedundancyConfig {
            joint_limit_weight: limit_weight,
            joint_limit_threshold: 0.3,
            joint_limit_eta: 0.05,
            elbow_tracking_weight: 1.0,
            elbow_tracking_stiffness: 400.0,
            ..Default::default()
        });
        config.safety.limit_hold = false;
        let mut r = SlaveRig::new(
            default_slave(),
            config,
            ControllerKind::Impedance,
            &asymmetric(),
            Environment::default(),
        )
        .unwrap();
        let home = r.arm.tool_pose();
        // The elbow target moves from (0, 0, 0.5) to (0, 0.5, 0.2) in 3 s: joint 2 runs into its limit.
        let trace = r.run(4.0, |t| {
            let s = (t / 3.0).min(1.0);
            Some(SlaveReference {
                pose: home,
                twist: Twist::default(),
                elbow: Some(Vector3::new(0.0, 0.5 * s, 0.5 - 0.3 * s)),
                time: 0.0,
                received: 0.0,
            })
        });
        let min_margin = trace.iter().map(|s| margin(&s.q)).fold(f64::MAX, f64::min);
        let tool_drift = trace
            .iter()
            .map(|s| (s.tool_pose.translation.vector - home.translation.vector).norm())
            .fold(0.0, f64::max);
        (min_margin, tool_drift)
    };
    let (without, _) = run(0.0);
    let (with, drift) = run(1.0);
    println!("smallest distance to a limit: without {without:.4} rad, with {with:.4} rad; tool drift {drift:.2e} m");
    assert!(
        without < 0.02,
        "the sweep must reach a limit without avoidance ({without})"
    );
    assert!(
        with > 0.05,
        "avoidance must keep joints off their limits ({with})"
    );
}

#[test]
fn elbow_tracking_cuts_the_elbow_error_fivefold() {
    let target = Vector3::new(0.1, 0.25, 0.5);
    let run = |weight: f64| {
        let mut r = impedance_rig_at(
            RedundancyConfig {
                elbow_frame: Some("slave_elbow".into()),
                elbow_tracking_weight: weight,
                elbow_tracking_stiffness: 400.0,
                ..Default::default()
            },
            &remote_site::lockstep::slave_home(),
        );
        let home = r.arm.tool_pose();
        r.run(3.0, |_| {
            Some(SlaveReference {
                pose: home,
                twist: Twist::default(),
                elbow: Some(target),
                time: 0.0,
                received: 0.0,
            })
        });
        let elbow = r.controller.redundancy.elbow_frame;
        let mut data = Data::new(&r.controller.model);
        teleop_core::kinematics::forward_kinematics(&r.controller.model, &mut data, &r.arm.state.q);
        (teleop_core::kinematics::frame_pose(&r.controller.model, &data, elbow)
            .translation
            .vector
            - target)
            .norm()
    };
    let (off, on) = (run(0.0), run(1.0));
    println!("elbow error: off {off:.4} m, on {on:.4} m");
    assert!(on * 5.0 < off, "{off} → {on}");
}

#[test]
fn mechanical_advantage_and_velocity_ratio_raise_their_index() {
    let u = [0.0, 0.0, -1.0, 0.0, 0.0, 0.0];
    let index_along = |red: RedundancyConfig, force: bool, u: [f64; 6]| {
        let mut r = impedance_rig(red);
        let home = r.arm.tool_pose();
        r.run(3.0, |_| Some(fixed(home)));
        let mut data = Data::new(&r.controller.model);
        tip_jacobian(&r.controller.model, &mut data, &r.arm.state.q);
        let uv = Vector6::from_row_slice(&u);
        if force {
            force_transmission_ratio(&data.jacobian, &uv)
        } else {
            velocity_transmission_ratio(&data.jacobian, &uv)
        }
    };
    let index = |red: RedundancyConfig, force: bool| index_along(red, force, u);
    let base = RedundancyConfig::default();
    let a0 = index(base.clone(), true);
    let a1 = index(
        RedundancyConfig {
            mechanical_advantage_weight: 1.0,
            mechanical_advantage_gain: 20.0,
            mechanical_advantage_direction: u,
            ..base.clone()
        },
        true,
    );
    let uv = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    let b0 = index_along(base.clone(), false, uv);
    let b1 = index_along(
        RedundancyConfig {
            velocity_ratio_weight: 1.0,
            velocity_ratio_gain: 40.0,
            velocity_ratio_direction: uv,
            ..base
        },
        false,
        uv,
    );
    println!("force ratio {a0:.4} → {a1:.4}; velocity ratio {b0:.4} → {b1:.4}");
    assert!(a1 > a0 * 1.02);
    assert!(b1 > b0 * 1.02);
}

#[test]
fn null_motion_damping_brings_self_motion_to_rest() {
    let run = |k: f64| {
        // Ideal joints: no friction to hide undamped self-motion.
        let settings = teleop_sim::SimArmSettings {
            viscous_friction: vec![0.0; 7],
            sensor: Some(Default::default()),
            ..Default::default()
        };
        let mut r = SlaveRig::with_arm_settings(
            default_slave(),
            config_with(RedundancyConfig {
                null_damping: k,
                joint_limit_weight: 0.0,
                ..Default::default()
            }),
            ControllerKind::Impedance,
            &asymmetric(),
            Environment::default(),
            settings,
        )
        .unwrap();
        let home = r.arm.tool_pose();
        // Start with a pure self-motion velocity (null space of J).
        let mut data = Data::new(&r.controller.model);
        let q0 = asymmetric();
        tip_jacobian(&r.controller.model, &mut data, &q0);
        let j = nalgebra::DMatrix::from_iterator(6, 7, data.jacobian.iter().copied());
        let pinv = j.clone().pseudo_inverse(1e-12).unwrap();
        let projector = nalgebra::DMatrix::identity(7, 7) - &pinv * &j;
        let null = &projector * DVector::from_element(7, 1.0);
        let null = &null * (0.5 / null.norm());
        r.arm.reset(&q0, &null);
        let trace = r.run(3.0, |_| Some(fixed(home)));
        trace.last().unwrap().qd.norm()
    };
    let (without, with) = (run(0.0), run(5.0));
    println!("self-motion speed after 3 s: without damping {without:.4}, with {with:.2e} rad/s");
    assert!(with < 1e-3);
    assert!(without > 10.0 * with);
}
