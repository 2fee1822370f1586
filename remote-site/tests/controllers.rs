//! The five controllers in simulation: convergence, tip stiffness, contact
//! equilibrium, the impedance closed loop, and bad input.

use nalgebra::{DVector, IsometryMatrix3, Translation3, Vector3};
use remote_site::lockstep::{default_slave, fixed, slave_home, SlaveRig};
use remote_site::{ControllerKind, Fault, RemoteConfig, SlaveReference};
use teleop_common::{Twist, Wrench};
use teleop_sim::{Environment, Obstacle, Shape};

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
        let e = teleop_common::pose_error(&target, &last.tool_pose);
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

/// Steady-state tip stiffness along x, y, z under a 5 N probe force.
fn tip_stiffness(kind: ControllerKind, q0: &DVector<f64>) -> [f64; 3] {
    let mut out = [0.0; 3];
    for axis in 0..3 {
        let mut r = SlaveRig::new(
            default_slave(),
            RemoteConfig::default(),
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
