//! After `Data::new`, none of the algorithms allocates: each runs 1000 times
//! under a counting global allocator (allocation-counter) and must make zero
//! allocations.

mod support;

use nalgebra::Vector3;
use support::*;
use teleop_core::{
    aba::{aba, forward_dynamics_cholesky},
    bias_acceleration::bias_acceleration,
    coriolis::coriolis_matrix,
    crba::crba,
    jacobian::{frame_jacobian, tip_jacobian},
    kinematics::{forward_kinematics, frame_pose},
    opspace::{operational_space, OpSpaceSettings},
    rnea::{coriolis_torque, gravity_torque, nonlinear_effects, rnea},
    Data,
};

#[test]
fn algorithms_do_not_allocate() {
    for model in [slave(), master()] {
        let mut data = Data::new(&model);
        let n = model.nv();
        let mut r = rng(1);
        let qs: Vec<_> = (0..16)
            .map(|_| model.random_configuration(&mut r))
            .collect();
        let vs: Vec<_> = (0..16).map(|_| random_vector(&mut r, n, 1.0)).collect();
        let elbow = model.frame_index(&model.joints[3].child_link).unwrap();
        let mut jac = nalgebra::Matrix6xX::zeros(n);
        let settings = OpSpaceSettings::default();
        let mut run = |name: &str, f: &mut dyn FnMut(usize, &mut Data)| {
            f(0, &mut data); // warm-up outside the measurement
            let info = allocation_counter::measure(|| {
                for k in 0..1000 {
                    f(k % 16, &mut data);
                }
            });
            assert_eq!(
                info.count_total, 0,
                "{} {name}: {} allocations",
                model.name, info.count_total
            );
        };
        run("forward_kinematics", &mut |k, d| {
            forward_kinematics(&model, d, &qs[k])
        });
        run("frame_pose", &mut |_, d| {
            std::hint::black_box(frame_pose(&model, d, elbow));
        });
        run("tip_jacobian", &mut |k, d| tip_jacobian(&model, d, &qs[k]));
        run("frame_jacobian", &mut |_, d| {
            frame_jacobian(&model, d, elbow, &Vector3::new(0.0, 0.01, 0.0), &mut jac)
        });
        run("bias_acceleration", &mut |k, d| {
            bias_acceleration(&model, d, &qs[k], &vs[k]);
        });
        run("rnea", &mut |k, d| {
            rnea(&model, d, &qs[k], &vs[k], &vs[(k + 1) % 16]);
        });
        run("gravity_torque", &mut |k, d| {
            gravity_torque(&model, d, &qs[k]);
        });
        run("coriolis_torque", &mut |k, d| {
            coriolis_torque(&model, d, &qs[k], &vs[k]);
        });
        run("nonlinear_effects", &mut |k, d| {
            nonlinear_effects(&model, d, &qs[k], &vs[k]);
        });
        run("crba", &mut |k, d| {
            crba(&model, d, &qs[k]);
        });
        run("coriolis_matrix", &mut |k, d| {
            coriolis_matrix(&model, d, &qs[k], &vs[k]);
        });
        run("aba", &mut |k, d| {
            aba(&model, d, &qs[k], &vs[k], &vs[(k + 1) % 16]);
        });
        run("forward_dynamics_cholesky", &mut |k, d| {
            forward_dynamics_cholesky(&model, d, &qs[k], &vs[k], &vs[(k + 1) % 16]);
        });
        run("operational_space", &mut |k, d| {
            operational_space(&model, d, &qs[k], &vs[k], &settings)
        });
        // Including the singular configuration, where the eigen path runs.
        let zero = nalgebra::DVector::zeros(n);
        run("operational_space at a singularity", &mut |_, d| {
            operational_space(&model, d, &zero, &zero, &settings)
        });
    }
}
