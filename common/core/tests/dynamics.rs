//! Rigid-body algorithms checked against each other, finite differences and
//! invariants, on both shipped arms at 100 random configurations each.

mod support;

use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use support::*;
use teleop_core::{
    aba::{aba, forward_dynamics_cholesky},
    bias_acceleration::bias_acceleration,
    coriolis::coriolis_matrix,
    crba::crba,
    jacobian::tip_jacobian,
    kinematics::{forward_kinematics, update_body_inertias},
    kinetic_energy::kinetic_energy,
    opspace::{nullspace_times, operational_space, OpSpaceSettings},
    rnea::{coriolis_torque, gravity_torque, nonlinear_effects, rnea},
    Data, Model,
};

const CONFIGS: usize = 100;

fn arms() -> Vec<(&'static str, Model)> {
    vec![
        ("slave7", slave()),
        ("master6", master()),
        ("planar2", planar()),
        ("mixed5", mixed()),
    ]
}

fn for_each_state(
    mut f: impl FnMut(&str, &Model, &mut Data, &DVector<f64>, &DVector<f64>, &DVector<f64>),
) {
    for (name, model) in arms() {
        let mut data = Data::new(&model);
        let mut r = rng(7);
        for _ in 0..CONFIGS {
            let q = model.random_configuration(&mut r);
            let qd = random_vector(&mut r, model.nv(), 2.0);
            let qdd = random_vector(&mut r, model.nv(), 5.0);
            f(name, &model, &mut data, &q, &qd, &qdd);
        }
    }
}

/// Table 6.2 in body coordinates (`crba`) against the base-coordinate sum
/// (`crba_pass`) and against RNEA's columns: M e_k = τ(q, 0, e_k) − τ(q, 0, 0).
#[test]
fn mass_matrix_matches_rnea_columns_and_the_base_frame_sum() {
    for_each_state(|name, model, data, q, _, _| {
        let n = model.nv();
        let m = crba(model, data, q).clone();
        forward_kinematics(model, data, q);
        update_body_inertias(model, data);
        teleop_core::crba::crba_pass(model, data);
        assert!(
            (&m - &data.mass_matrix).amax() < 1e-12,
            "{name}: body- and base-coordinate CRBA differ"
        );
        let zero = DVector::zeros(n);
        let tau0 = rnea(model, data, q, &zero, &zero).clone();
        for k in 0..n {
            let mut e = DVector::zeros(n);
            e[k] = 1.0;
            let col = rnea(model, data, q, &zero, &e) - &tau0;
            assert!(
                (m.column(k) - col).amax() < 1e-12,
                "{name}: column {k} of M differs from RNEA's"
            );
        }
    });
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    for_each_state(|name, model, data, q, _, _| {
        let m = crba(model, data, q).clone();
        assert!(
            (&m - m.transpose()).amax() < 1e-12,
            "{name}: M not symmetric"
        );
        let eig = m.symmetric_eigenvalues();
        assert!(eig.min() > 0.0, "{name}: M not positive definite: {eig}");
    });
}

#[test]
fn rnea_equals_m_qdd_plus_c_qd_plus_g() {
    for_each_state(|name, model, data, q, qd, qdd| {
        let tau = rnea(model, data, q, qd, qdd).clone();
        let m = crba(model, data, q).clone();
        let g = gravity_torque(model, data, q).clone();
        let c = coriolis_matrix(model, data, q, qd).clone();
        let rebuilt = &m * qdd + &c * qd + &g;
        assert!(
            (&tau - &rebuilt).amax() < 1e-10 * (1.0 + tau.amax()),
            "{name}: {tau} vs {rebuilt}"
        );
        // C q̇ from the matrix equals the RNEA's velocity terms, and h = C q̇ + g.
        let cqd = coriolis_torque(model, data, q, qd).clone();
        assert!(
            (&c * qd - &cqd).amax() < 1e-10 * (1.0 + cqd.amax()),
            "{name}"
        );
        let h = nonlinear_effects(model, data, q, qd).clone();
        assert!(
            (&h - (&cqd + &g)).amax() < 1e-10 * (1.0 + h.amax()),
            "{name}"
        );
    });
}

#[test]
fn forward_dynamics_inverts_rnea() {
    for_each_state(|name, model, data, q, qd, qdd| {
        let tau = rnea(model, data, q, qd, qdd).clone();
        let by_aba = aba(model, data, q, qd, &tau).clone();
        assert!(
            (&by_aba - qdd).amax() < 1e-10 * (1.0 + qdd.amax()),
            "{name}: ABA {by_aba} vs {qdd}"
        );
        let by_chol = forward_dynamics_cholesky(model, data, q, qd, &tau).clone();
        assert!(
            (&by_chol - qdd).amax() < 1e-10 * (1.0 + qdd.amax()),
            "{name}: Cholesky"
        );
    });
}

fn mass_matrix_at(model: &Model, q: &DVector<f64>) -> DMatrix<f64> {
    let mut data = Data::new(model);
    crba(model, &mut data, q).clone()
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let h = 1e-6;
    for_each_state(|name, model, data, q, qd, _| {
        let mdot = (mass_matrix_at(model, &(q + qd * h)) - mass_matrix_at(model, &(q - qd * h)))
            / (2.0 * h);
        let c = coriolis_matrix(model, data, q, qd).clone();
        let s = &mdot - &c * 2.0;
        let asym = (&s + s.transpose()).amax();
        assert!(
            asym < 1e-6 * (1.0 + mdot.amax()),
            "{name}: Ṁ − 2C not skew: {asym}"
        );
    });
}

#[test]
fn jacobian_matches_finite_differences_of_forward_kinematics() {
    for_each_state(|name, model, data, q, _, _| {
        tip_jacobian(model, data, q);
        let fd = tip_jacobian_fd(model, q, 1e-6);
        let err = (&data.jacobian - &fd).amax();
        assert!(err < 1e-8, "{name}: Jacobian error {err}");
    });
}

#[test]
fn bias_acceleration_matches_finite_differences() {
    // J̇ q̇ = d/dt (J q̇) along q(t) = q + t q̇ with q̇ constant.
    let h = 1e-6;
    for_each_state(|name, model, data, q, qd, _| {
        let jdqd = *bias_acceleration(model, data, q, qd);
        tip_jacobian(model, data, &(q + qd * h));
        let plus: Vector6<f64> = &data.jacobian * qd;
        tip_jacobian(model, data, &(q - qd * h));
        let minus: Vector6<f64> = &data.jacobian * qd;
        let fd = (plus - minus) / (2.0 * h);
        assert!(
            (jdqd - fd).amax() < 1e-6 * (1.0 + fd.amax()),
            "{name}: {jdqd} vs {fd}"
        );
    });
}

fn potential_energy(model: &Model, data: &mut Data, q: &DVector<f64>) -> f64 {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    // U = −Σ m_i gᵀ c_i, with h_i = m_i c_i in base coordinates.
    data.body_inertia
        .iter()
        .map(|b| -model.gravity.dot(&b.first_moment))
        .sum()
}

#[test]
fn gravity_is_gradient_of_potential_energy() {
    let h = 1e-6;
    for_each_state(|name, model, data, q, _, _| {
        let g = gravity_torque(model, data, q).clone();
        for k in 0..model.nv() {
            let mut qp = q.clone();
            qp[k] += h;
            let mut qm = q.clone();
            qm[k] -= h;
            let fd = (potential_energy(model, data, &qp) - potential_energy(model, data, &qm))
                / (2.0 * h);
            assert_close(g[k], fd, 1e-7, &format!("{name} g[{k}]"));
        }
    });
}

#[test]
fn operational_space_identities() {
    let settings = OpSpaceSettings::default();
    for_each_state(|name, model, data, q, qd, _| {
        if model.nv() < 6 {
            return;
        }
        operational_space(model, data, q, qd, &settings);
        if data.lambda_regularised {
            return; // J J̄ = I holds only away from singularities.
        }
        let n = model.nv();
        let j = data.jacobian.clone();
        let jjbar: Matrix6<f64> = &j * &data.jbar;
        assert!(
            (jjbar - Matrix6::identity()).amax() < 1e-8,
            "{name}: J J̄ ≠ I: {jjbar}"
        );
        // J M⁻¹ N = 0: null-space torques cause no tip acceleration.
        let m = data.mass_matrix.clone();
        let minv = m.clone().cholesky().unwrap().inverse();
        let jminv = &j * &minv;
        let jmn = &jminv * &data.nullspace;
        let scale = jminv.amax();
        assert!(
            jmn.amax() < 1e-10 * scale,
            "{name}: J M⁻¹ N = {} (scale {scale})",
            jmn.amax()
        );
        // N v without N, and the bundle without N, J̄, μ, p: against N v.
        // The bound is the forward error of the products that cancel in it,
        // n ε |Jᵀ| |Λ| |M⁻¹Jᵀ| |v| (∞-norms as 6 n × the largest entry), and
        // a factor 10.
        let v = random_vector(&mut rng(5), n, 3.0);
        let mut nv = DVector::zeros(n);
        let direct = &data.nullspace * &v;
        let size = |a: f64| a * 6.0 * n as f64;
        let tol = 10.0
            * n as f64
            * f64::EPSILON
            * size(data.jacobian.amax())
            * size(data.lambda.amax())
            * size(data.minv_jt.amax())
            * v.amax();
        nullspace_times(data, &v, &mut nv);
        assert!(
            (&nv - &direct).amax() < tol,
            "{name}: N v {}",
            (&nv - &direct).amax()
        );
        let mut d2 = Data::new(model);
        for task_dynamics in [true, false] {
            let without = OpSpaceSettings {
                nullspace: false,
                task_dynamics,
                ..settings
            };
            operational_space(model, &mut d2, q, qd, &without);
            assert!(
                d2.nullspace.iter().all(|x| x.is_nan()),
                "{name}: N left stale"
            );
            let formed = d2.jbar.iter().all(|x| x.is_finite()) && d2.opspace_gravity[0].is_finite();
            assert_eq!(formed, task_dynamics, "{name}: J̄, μ, p formed: {formed}");
            assert_eq!(d2.lambda, data.lambda, "{name}: Λ");
            nullspace_times(&d2, &v, &mut nv);
            assert!((&nv - &direct).amax() < tol, "{name}: N v, no N");
        }
        // Λ Λ⁻¹ = I and Λ against a direct inverse of J M⁻¹ Jᵀ.
        let direct = (&j * &minv * j.transpose()).try_inverse().unwrap();
        let dmat = DMatrix::from_iterator(6, 6, data.lambda.iter().copied());
        let scale = direct.amax();
        assert!((dmat - direct).amax() < 1e-6 * scale, "{name}: Λ");
        // Task-space dynamics: Λ ẍ + μ + p = J̄ᵀ τ for a random τ.
        let mut r = rng(3);
        let tau = random_vector(&mut r, n, 5.0);
        let mut d2 = Data::new(model);
        let qdd = aba(model, &mut d2, q, qd, &tau).clone();
        let xdd: Vector6<f64> = &j * &qdd + data.bias_acceleration;
        let lhs = data.lambda * xdd + data.opspace_coriolis + data.opspace_gravity;
        let rhs: Vector6<f64> = data.jbar.tr_mul(&tau);
        assert!(
            (lhs - rhs).amax() < 1e-7 * (1.0 + rhs.amax()),
            "{name}: {lhs} vs {rhs}"
        );
    });
}

/// The bundle's g(q) comes from CRBA's composite inertias, its C q̇ from
/// one RNEA pass: both against the RNEA alone.
#[test]
fn operational_space_gravity_and_coriolis_match_rnea() {
    let settings = OpSpaceSettings::default();
    for_each_state(|name, model, data, q, qd, _| {
        operational_space(model, data, q, qd, &settings);
        let (g, c) = (data.gravity_torque.clone(), data.coriolis_torque.clone());
        let mut d2 = Data::new(model);
        let g_rnea = gravity_torque(model, &mut d2, q).clone();
        let c_rnea = coriolis_torque(model, &mut d2, q, qd).clone();
        let scale = 1.0 + g_rnea.amax();
        assert!(
            (&g - &g_rnea).amax() < 1e-12 * scale,
            "{name}: g {g} vs {g_rnea}"
        );
        let scale = 1.0 + c_rnea.amax();
        assert!(
            (&c - &c_rnea).amax() < 1e-12 * scale,
            "{name}: C q̇ {c} vs {c_rnea}"
        );
    });
}

#[test]
fn sigma_min_matches_svd() {
    let settings = OpSpaceSettings::default();
    for_each_state(|name, model, data, q, qd, _| {
        operational_space(model, data, q, qd, &settings);
        let j = DMatrix::from_iterator(6, model.nv(), data.jacobian.iter().copied());
        let svd = j.svd(false, false);
        let expected = if model.nv() < 6 {
            0.0
        } else {
            svd.singular_values.min()
        };
        assert!(
            (data.jacobian_sigma_min - expected).abs() < 1e-7,
            "{name}: {} vs {expected} ({})",
            data.jacobian_sigma_min,
            svd.singular_values
        );
    });
}

#[test]
fn regularised_lambda_is_bounded_at_a_singularity() {
    // slave7 at q = 0 is singular (joints 1, 3, 5, 7 aligned, arm stretched).
    let model = slave();
    let mut data = Data::new(&model);
    let settings = OpSpaceSettings::default();
    let q = DVector::zeros(model.nv());
    let qd = DVector::zeros(model.nv());
    operational_space(&model, &mut data, &q, &qd, &settings);
    assert!(data.lambda_regularised);
    assert!(data.jacobian_sigma_min < 1e-9);
    let bound = 1.0 / settings.lambda_threshold;
    let norm = data.lambda.symmetric_eigenvalues().amax();
    assert!(norm <= bound * (1.0 + 1e-9), "‖Λ‖ = {norm} > {bound}");
    assert!(data.lambda.iter().all(|x| x.is_finite()));
}

fn kinetic_energy_at(model: &Model, q: &DVector<f64>, qd: &DVector<f64>) -> f64 {
    kinetic_energy(model, &mut Data::new(model), q, qd)
}

#[test]
fn kinetic_energy_is_conserved_in_free_motion() {
    // RK4 at 0.1 ms for 1 s, no torque, no gravity: energy drift is the integrator's O(dt⁴).
    for (name, mut model) in arms() {
        model.gravity = nalgebra::Vector3::zeros();
        let mut data = Data::new(&model);
        let n = model.nv();
        let mut r = rng(11);
        let mut q = model.neutral_configuration();
        let mut qd = random_vector(&mut r, n, 1.0);
        let tau = DVector::zeros(n);
        let e0 = kinetic_energy_at(&model, &q, &qd);
        let dt = 1e-4;
        let mut acc =
            |q: &DVector<f64>, qd: &DVector<f64>| aba(&model, &mut data, q, qd, &tau).clone();
        for _ in 0..10_000 {
            let k1v = acc(&q, &qd);
            let k1q = qd.clone();
            let k2v = acc(&(&q + &k1q * (dt / 2.0)), &(&qd + &k1v * (dt / 2.0)));
            let k2q = &qd + &k1v * (dt / 2.0);
            let k3v = acc(&(&q + &k2q * (dt / 2.0)), &(&qd + &k2v * (dt / 2.0)));
            let k3q = &qd + &k2v * (dt / 2.0);
            let k4v = acc(&(&q + &k3q * dt), &(&qd + &k3v * dt));
            let k4q = &qd + &k3v * dt;
            q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
            qd += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
        }
        let e1 = kinetic_energy_at(&model, &q, &qd);
        assert!(((e1 - e0) / e0).abs() < 1e-9, "{name}: energy {e0} → {e1}");
    }
}

#[test]
fn jacobian_partials_match_finite_differences() {
    use teleop_core::jacobian_derivative::point_jacobian_partial;
    let h = 1e-6;
    for_each_state(|name, model, data, q, _, _| {
        let n = model.nv();
        tip_jacobian(model, data, q);
        let j = data.jacobian.clone();
        let p = data.base_from_tip.translation.vector;
        let mut out = nalgebra::Matrix6xX::zeros(n);
        for i in 0..n {
            point_jacobian_partial(&data.motion_subspace, &j, &p, i, &mut out);
            let mut qp = q.clone();
            qp[i] += h;
            let mut qm = q.clone();
            qm[i] -= h;
            let mut d2 = Data::new(model);
            tip_jacobian(model, &mut d2, &qp);
            let jp = d2.jacobian.clone();
            tip_jacobian(model, &mut d2, &qm);
            let fd = (jp - &d2.jacobian) / (2.0 * h);
            assert!(
                (&out - &fd).amax() < 1e-7,
                "{name}: ∂J/∂q{i} error {}",
                (&out - &fd).amax()
            );
        }
    });
}

#[test]
fn frame_jacobian_of_a_point_matches_finite_differences() {
    use teleop_core::jacobian::frame_jacobian;
    use teleop_core::kinematics::frame_pose;
    let h = 1e-6;
    let point = nalgebra::Vector3::new(0.03, -0.02, 0.05);
    for_each_state(|name, model, data, q, _, _| {
        let n = model.nv();
        // A link in the middle of the chain (the elbow on slave7).
        let frame = model.frame_index(&model.joints[n / 2].child_link).unwrap();
        forward_kinematics(model, data, q);
        let mut jac = nalgebra::Matrix6xX::zeros(n);
        frame_jacobian(model, data, frame, &point, &mut jac);
        let mut d2 = Data::new(model);
        let pos = |d2: &mut Data, q: &DVector<f64>| {
            forward_kinematics(model, d2, q);
            let x = frame_pose(model, d2, frame);
            (x * nalgebra::Point3::from(point)).coords
        };
        for k in 0..n {
            let mut qp = q.clone();
            qp[k] += h;
            let mut qm = q.clone();
            qm[k] -= h;
            let fd = (pos(&mut d2, &qp) - pos(&mut d2, &qm)) / (2.0 * h);
            for r in 0..3 {
                assert!((jac[(r, k)] - fd[r]).abs() < 1e-8, "{name}: J[{r},{k}]");
            }
            if k > n / 2 {
                assert!(
                    jac.column(k).amax() == 0.0,
                    "{name}: joints after the link do not move it"
                );
            }
        }
    });
}

#[test]
fn manipulability_measures_match_the_svd() {
    use teleop_core::manipulability::{
        force_transmission_ratio, velocity_transmission_ratio, yoshikawa,
    };
    let mut r = rng(9);
    for_each_state(|name, model, data, q, _, _| {
        if model.nv() < 6 {
            return;
        }
        tip_jacobian(model, data, q);
        let j = DMatrix::from_iterator(6, model.nv(), data.jacobian.iter().copied());
        let svd = j.clone().svd(true, false);
        let w: f64 = svd.singular_values.iter().product();
        assert_close(yoshikawa(&data.jacobian), w, 1e-8, &format!("{name} w"));
        // Along a random unit direction u: α = 1/‖Jᵀu‖, β = 1/‖Σ⁻¹Uᵀu‖.
        let u = random_vector(&mut r, 6, 1.0);
        let u = Vector6::from_iterator(u.iter().copied()).normalize();
        let alpha = 1.0 / (j.transpose() * DVector::from_iterator(6, u.iter().copied())).norm();
        assert_close(
            force_transmission_ratio(&data.jacobian, &u),
            alpha,
            1e-9,
            &format!("{name} α"),
        );
        let uu = svd.u.unwrap();
        let proj = uu.transpose() * DVector::from_iterator(6, u.iter().copied());
        let s: f64 = (0..6)
            .map(|i| (proj[i] / svd.singular_values[i]).powi(2))
            .sum();
        assert_close(
            velocity_transmission_ratio(&data.jacobian, &u),
            1.0 / s.sqrt(),
            1e-7,
            &format!("{name} β"),
        );
    });
}

#[test]
fn kinetic_energy_equals_the_task_space_form_for_the_square_master() {
    // ½ q̇ᵀ M q̇ against ½ ẋᵀ Λ ẋ, ẋ = J q̇, Λ = (J M⁻¹ Jᵀ)⁻¹: equal when J is
    // square and invertible (master6), whatever the configuration.
    let model = master();
    let mut data = Data::new(&model);
    let mut r = rng(11);
    let mut compared = 0;
    for _ in 0..CONFIGS {
        let q = model.random_configuration(&mut r);
        let qd = random_vector(&mut r, model.nv(), 2.0);
        let t = kinetic_energy(&model, &mut data, &q, &qd);
        operational_space(&model, &mut data, &q, &qd, &OpSpaceSettings::default());
        if data.lambda_regularised || data.jacobian_sigma_min < 0.01 {
            continue; // near a singularity Λ is regularised on purpose
        }
        let xd: Vector6<f64> = &data.jacobian * &qd;
        let t_task = 0.5 * xd.dot(&(data.lambda * xd));
        assert!(
            (t - t_task).abs() <= 1e-8 * t.max(1e-3),
            "T = {t} joint space, {t_task} task space"
        );
        assert!(t > 0.0);
        compared += 1;
    }
    assert!(
        compared >= CONFIGS / 4,
        "only {compared} configurations compared"
    );
    println!("{compared} of {CONFIGS} configurations away from singularities");
}
