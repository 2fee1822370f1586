//! What is chosen from an arm: each choice against an independent
//! computation or the invariant it promises.

mod support;

use nalgebra::{DVector, Vector3};
use support::*;
use teleop_core::aba::aba;
use teleop_core::arm_defaults::*;
use teleop_core::jacobian::tip_jacobian;
use teleop_core::kinematics::forward_kinematics;
use teleop_core::model::finite_range;
use teleop_core::{Data, Model};

const TARGETS: GainTargets = GainTargets {
    bandwidth: [18.0, 8.0],
    damping_ratio: 1.0,
    inertia_ratio: [0.6, 14.0],
    design_error: [0.02, 0.1],
    torque_fraction: 0.8,
};

#[test]
fn the_start_is_inside_the_margins_and_better_than_the_middle_of_the_ranges() {
    for model in [slave(), master()] {
        let s = start_configuration(&model);
        for (i, j) in model.joints.iter().enumerate() {
            let (lo, hi) = finite_range(&j.limits, std::f64::consts::PI);
            let m = start_margin(lo, hi);
            assert!(
                s.q[i] >= lo + m - 1e-12 && s.q[i] <= hi - m + 1e-12,
                "{} joint {i}: {} outside [{}, {}]",
                model.name,
                s.q[i],
                lo + m,
                hi - m
            );
        }
        assert!(s.limit_margin >= 0.3, "{}: {}", model.name, s.limit_margin);
        // Better conditioned than the middle of the ranges (which the search starts from).
        let mut data = Data::new(&model);
        tip_jacobian(&model, &mut data, &model.neutral_configuration());
        let mid = teleop_core::manipulability::yoshikawa(&data.jacobian);
        assert!(
            s.manipulability > mid,
            "{}: {} vs mid {mid}",
            model.name,
            s.manipulability
        );
        // Deterministic.
        assert_eq!(start_configuration(&model).q, s.q);
    }
}

#[test]
fn apparent_inertia_is_what_a_force_at_the_tip_accelerates() {
    // Independent: with q̇ = 0 and no gravity, τ = J_vᵀ F gives a tip
    // acceleration J M⁻¹ Jᵀ [F; 0] by the articulated-body algorithm; its
    // linear part must be Λ_v⁻¹ F. The same for a moment and Λ_ω.
    let mut model: Model = slave();
    model.gravity = Vector3::zeros();
    let q = start_configuration(&model).q;
    let n = model.nv();
    let mut data = Data::new(&model);
    let (lv, lw) = apparent_inertia(&model, &mut data, &q).unwrap();
    tip_jacobian(&model, &mut data, &q);
    let j = data.jacobian.clone();
    let zero = DVector::zeros(n);
    for (block, lambda) in [(0usize, lv), (3, lw)] {
        for axis in 0..3 {
            let mut f = nalgebra::Vector6::zeros();
            f[block + axis] = 1.0;
            let tau = j.transpose() * f;
            let qdd = aba(&model, &mut data, &q, &zero, &tau).clone();
            let a = &j * qdd;
            let want = lambda.try_inverse().unwrap().column(axis).into_owned();
            let got = Vector3::new(a[block], a[block + 1], a[block + 2]);
            assert!(
                (got - want).norm() < 1e-9 * want.norm().max(1.0),
                "block {block} axis {axis}: {got:?} vs {want:?}"
            );
        }
    }
}

#[test]
fn derived_gains_have_the_target_bandwidth_damping_and_torque_margin() {
    for model in [slave(), master()] {
        let q = start_configuration(&model).q;
        let g = task_gains(&model, &q, &TARGETS).unwrap();
        for a in 0..6 {
            let m = g.inertia[a];
            let k = g.stiffness[a];
            let zeta = g.damping[a] / (2.0 * (k * m).sqrt());
            assert!((zeta - 1.0).abs() < 1e-12);
            let omega = (k / m).sqrt();
            let want = TARGETS.bandwidth[a / 3] * g.scale.sqrt();
            assert!((omega - want).abs() < 1e-9 * want, "{omega} vs {want}");
            let ratio = m / g.apparent_inertia[a / 3];
            assert!((ratio - TARGETS.inertia_ratio[a / 3]).abs() < 1e-12);
        }
        assert!(g.scale > 0.0 && g.scale <= 1.0);
        // Every joint within the fraction of its limit at the design error,
        // and the limiting joint exactly at it (the scale is the largest).
        let mut data = Data::new(&model);
        let gravity = teleop_core::rnea::gravity_torque(&model, &mut data, &q).clone();
        tip_jacobian(&model, &mut data, &q);
        let mut tightest: f64 = 0.0;
        for i in 0..model.nv() {
            let col = data.jacobian.column(i);
            let need = gravity[i].abs()
                + g.stiffness[0] * TARGETS.design_error[0] * col.rows(0, 3).amax()
                + g.stiffness[3] * TARGETS.design_error[1] * col.rows(3, 3).amax();
            let limit = TARGETS.torque_fraction * model.joints[i].limits.effort;
            assert!(need <= limit * (1.0 + 1e-9), "{} joint {i}", model.name);
            tightest = tightest.max(need / limit);
        }
        if g.scale < 1.0 {
            assert!((tightest - 1.0).abs() < 1e-9, "{}: {tightest}", model.name);
        }
    }
}

#[test]
fn the_elbow_is_the_body_farthest_from_the_base_tip_line() {
    let model = slave();
    let q = start_configuration(&model).q;
    let (name, d) = elbow_link(&model, &q).unwrap();
    // By brute force over every body frame but the first and the last.
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q);
    let tip = data.base_from_tip.translation.vector.normalize();
    let mut best = (String::new(), 0.0);
    for b in 1..model.nv() - 1 {
        let p = data.base_from_body[b].translation.vector;
        let dist = p.cross(&tip).norm();
        if dist > best.1 {
            best = (model.joints[b].child_link.clone(), dist);
        }
    }
    assert_eq!(name, best.0);
    assert!((d - best.1).abs() < 1e-12);
    assert!(
        d > 0.2,
        "the shipped slave's elbow stands out of the line: {d}"
    );
}

#[test]
fn the_reach_is_the_chain_length_from_the_shoulder() {
    // The shipped slave, whose joint origins are in its URDF.
    let model = slave();
    let mut data = Data::new(&model);
    let a = workspace(&model, &mut data, &model.neutral_configuration());
    let b = workspace(&model, &mut data, &start_configuration(&model).q);
    assert!(
        (a.reach - b.reach).abs() < 1e-12,
        "independent of the configuration"
    );
    assert!((a.shoulder - Vector3::new(0.0, 0.0, 0.333)).norm() < 1e-12);
    // Joint origins 2→7, then the flange, sensor and tool offsets (robots/slave7.urdf).
    let segments = [
        0.316,
        0.0825,
        (0.0825f64.powi(2) + 0.384f64.powi(2)).sqrt(),
        0.0,
        0.088,
        0.107 + 0.035 + 0.1,
    ];
    let want: f64 = segments.iter().sum();
    assert!((a.reach - want).abs() < 1e-9, "{} vs {want}", a.reach);
}
