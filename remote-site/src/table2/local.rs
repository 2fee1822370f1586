//! Table 2's local columns: the whole closed loop linearised at rest, its
//! spectrum, and the report's own local matrices and mean-eigenvalue
//! closed forms it is checked against (eq. 4.6, 4.13, 5.32, 5.37), and
//! the settling runs from small perturbations.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Complex, DMatrix, DVector};
use rand::{Rng, SeedableRng};
use teleop_core::{aba::aba, jacobian::tip_jacobian, pose_error, Data, Model};

use super::rig;
use crate::config::{ControllerKind, RemoteConfig};
use crate::lockstep::fixed;

/// The closed loop linearised at rest at `q` (reference: the tool's pose
/// there, held): A = [[0, I], [∂q̈/∂q, ∂q̈/∂q̇]] (2n × 2n) by central
/// differences (step 1e-6) of controller + forward dynamics (ABA). The
/// controller first enters its hold at `q` (so position-position's q_D and
/// every law's target are x(q)), then sees the perturbed state. In free
/// space the impedance law's wrench estimate F̂_s is zero in closed loop
/// (the sensor sees −(I_t ẍ + b), removed exactly); with no sensor reading
/// here the feedback is switched off to match. Continuous time: the
/// sampling at the control period is not in A (the runs have it).
pub fn linearisation(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> DMatrix<f64> {
    let n = model.nv();
    let mut data = Data::new(model);
    let h = 1e-6;
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    for i in 0..n {
        a[(i, n + i)] = 1.0;
    }
    let mut cfg = cfg.clone();
    cfg.impedance.wrench_feedback = false;
    let mut rest = rig(model, &cfg, kind, q);
    let zero = DVector::zeros(n);
    rest.controller.step(q, &zero, None, None, rest.period);
    for col in 0..2 * n {
        let mut acc = [DVector::zeros(n), DVector::zeros(n)];
        for (slot, sign) in [(0, 1.0), (1, -1.0)] {
            let mut c = rest.controller.clone();
            let (mut qp, mut qdp) = (q.clone(), zero.clone());
            if col < n {
                qp[col] += sign * h;
            } else {
                qdp[col - n] += sign * h;
            }
            let tau = c.step(&qp, &qdp, None, None, rest.period).clone();
            acc[slot] = aba(model, &mut data, &qp, &qdp, &tau).clone();
        }
        for r in 0..n {
            a[(n + r, col)] = (acc[0][r] - acc[1][r]) / (2.0 * h);
        }
    }
    a
}

/// The sampled loop linearised at rest at `q`, as the runs have it: one
/// controller tick (the period of `cfg`) and one period of the simulator's
/// physics, with the wrist wrench fed back where the law takes it
/// (impedance, ROIC) and read, as on the arm, from the previous tick's
/// physics (the one-tick delay). State z = (q, q̇, w), w the sensor reading
/// (6); Φ = ∂z_{k+1}/∂z_k ((2n + 6)², central differences, steps 1e-6).
/// Locally stable when every eigenvalue but the self-motion ones at 1 is
/// inside the unit circle.
pub fn sampled_linearisation(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> DMatrix<f64> {
    use teleop_core::arm_io::{ArmIo, WristWrench};
    let n = model.nv();
    let dim = 2 * n + 6;
    let zero = DVector::zeros(n);
    let mut rest = rig(model, cfg, kind, q);
    let period = rest.period;
    // One tick at rest: the hold begins and the sensor reads the rest.
    rest.controller.step(q, &zero, None, None, period);
    let _ = rest.arm.write_torques(&rest.controller.tau.clone());
    rest.arm.finish_tick(period);
    let reading_of = |arm: &mut teleop_sim::SimArm| {
        arm.read_wrist_wrench()
            .map_or(nalgebra::Vector6::zeros(), |w| {
                w.wrench_in_sensor.to_vector()
            })
    };
    let w0 = reading_of(&mut rest.arm);
    let h = 1e-6;
    let mut phi = DMatrix::zeros(dim, dim);
    let mut out = [DVector::zeros(dim), DVector::zeros(dim)];
    for col in 0..dim {
        for (slot, sign) in [(0, 1.0), (1, -1.0)] {
            let (mut qp, mut qdp, mut w) = (q.clone(), zero.clone(), w0);
            match col {
                c if c < n => qp[c] += sign * h,
                c if c < 2 * n => qdp[c - n] += sign * h,
                c => w[c - 2 * n] += sign * h,
            }
            let mut c = rest.controller.clone();
            let reading = WristWrench {
                wrench_in_sensor: teleop_core::Wrench::from_vector(&w),
            };
            let tau = c.step(&qp, &qdp, Some(&reading), None, period).clone();
            rest.arm.reset(&qp, &qdp);
            let _ = rest.arm.write_torques(&tau);
            rest.arm.finish_tick(period);
            let next = reading_of(&mut rest.arm);
            let z = &mut out[slot];
            z.rows_mut(0, n).copy_from(&rest.arm.state.q);
            z.rows_mut(n, n).copy_from(&rest.arm.state.qd);
            z.rows_mut(2 * n, 6).copy_from(&next);
        }
        phi.set_column(col, &((&out[0] - &out[1]) / (2.0 * h)));
    }
    phi
}

/// The sampled loop's verdict at `q` ([`sampled_linearisation`]): the
/// largest ln|λ|/T over its eigenvalues (1/s, comparable with the
/// continuous real parts), the self-motion ones at 1 aside (at most
/// n − 6, each within 1e-6 of 1).
pub fn sampled_local_analysis(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> f64 {
    let n = model.nv();
    let phi = sampled_linearisation(model, cfg, kind, q);
    let mut ev: Vec<Complex<f64>> = phi.complex_eigenvalues().iter().copied().collect();
    ev.sort_by(|x, y| (x - 1.0).norm().total_cmp(&(y - 1.0).norm()));
    let allowed = self_motion_modes(kind, n);
    let ones = ev
        .iter()
        .take(allowed)
        .take_while(|e| (*e - 1.0).norm() < 1e-6)
        .count();
    ev[ones..]
        .iter()
        .map(|e| e.norm().max(f64::MIN_POSITIVE).ln() / cfg.controller.period)
        .fold(f64::MIN, f64::max)
}

/// How many of a linearised loop's modes may be the self-motion's (a
/// manifold of equilibria, left undriven): n − 6 of a redundant arm, none
/// for position-position, whose joint PD holds every joint.
fn self_motion_modes(kind: ControllerKind, n: usize) -> usize {
    match kind {
        ControllerKind::PositionPosition => 0,
        _ => n.saturating_sub(6),
    }
}

/// The eigenvalues of `a` sorted by real part, largest first, and how many
/// of them are the self-motion zeros (at most `zeros_allowed`, each of
/// modulus below 1e-6 of the largest).
pub fn spectrum(a: &DMatrix<f64>, zeros_allowed: usize) -> (Vec<Complex<f64>>, usize) {
    let mut ev: Vec<Complex<f64>> = a.complex_eigenvalues().iter().copied().collect();
    let scale = ev.iter().map(|e| e.norm()).fold(0.0, f64::max);
    ev.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
    let zeros = ev
        .iter()
        .take(zeros_allowed)
        .take_while(|e| e.norm() < 1e-6 * scale)
        .count();
    let mut rest = ev.split_off(zeros);
    rest.sort_by(|x, y| y.re.total_cmp(&x.re));
    (rest, zeros)
}

/// The local verdict at one configuration: the largest real part of an
/// eigenvalue of A other than the self-motion zeros, the number of those,
/// and σ = trace(A)/2n (eq. 4.6 / 4.13).
pub fn local_analysis(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> (f64, usize, f64) {
    let n = model.nv();
    let a = linearisation(model, cfg, kind, q);
    let zeros_allowed = self_motion_modes(kind, n);
    let (ev, zeros) = spectrum(&a, zeros_allowed);
    (ev[0].re, zeros, a.trace() / (2.0 * n as f64))
}

/// The largest share of a tip load's joint torque that no rest
/// displacement balances, at rest at `q` (linearised): the loop's static
/// stiffness K = −M ∂q̈/∂q (from [`linearisation`], gravity compensated
/// exactly), and for each unit force and torque at the tool the torque
/// τ = Jᵀ w, the part of τ outside K's range over |τ| (the range by SVD,
/// singular values below 1e-6 of the largest dropped). 0 when a rest
/// exists for every load (K's range holds J's row space); hybrid with a
/// non-uniform diagonal K_q leaves part of every load unbalanced and
/// creeps (errata 16).
pub fn unbalanced_load(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> f64 {
    let n = model.nv();
    let a = linearisation(model, cfg, kind, q);
    let mut data = Data::new(model);
    let m = teleop_core::crba::crba(model, &mut data, q).clone();
    let k = -(m * a.view((n, 0), (n, n))); // K = −M ∂q̈/∂q
    let svd = k.svd(true, false);
    let u = svd.u.expect("U requested");
    let largest = svd.singular_values.max();
    let range: Vec<usize> = (0..n)
        .filter(|&i| svd.singular_values[i] > 1e-6 * largest)
        .collect();
    let basis = u.select_columns(&range); // orthonormal basis of K's range
    let (_, j, _) = rest_terms(model, cfg, q);
    (0..6)
        .map(|axis| {
            let tau = j.row(axis).transpose(); // Jᵀ e_axis
            let outside = &tau - &basis * (basis.transpose() * &tau);
            outside.norm() / tau.norm()
        })
        .fold(0.0, f64::max)
}

/// M⁻¹, J and J⁺J at `q` (the damped J⁺ the laws use): the terms of the
/// local matrices and mean eigenvalues at rest.
pub fn rest_terms(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    q: &DVector<f64>,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let n = model.nv();
    let mut data = Data::new(model);
    let m_inv = teleop_core::crba::crba(model, &mut data, q)
        .clone()
        .cholesky()
        .expect("M is positive definite")
        .inverse();
    tip_jacobian(model, &mut data, q);
    let mut pinv = nalgebra::MatrixXx6::zeros(n);
    crate::controller::pseudo_inverse(&data.jacobian, cfg.controller.pinv_damping, &mut pinv);
    let j = DMatrix::from_fn(6, n, |r, c| data.jacobian[(r, c)]);
    let jpj = &pinv * &j; // J⁺J
    (m_inv, j, jpj)
}

/// The local matrix of report eq. 5.32 (position-position, M δq̈ = −K δq − D δq̇)
/// and of eq. 5.37 (hybrid, M δq̈ = −K J⁺J δq − (D J⁺J + k_v (I − J⁺J)) δq̇,
/// the report's 5.35 with δq̇ in its damping term and the null damping of
/// 5.33), from M(q), J(q), the damped J⁺ and the controller's joint gains.
pub fn report_local_matrix(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> DMatrix<f64> {
    let n = model.nv();
    let r = rig(model, cfg, kind, q);
    let (k, d) = r.controller.joint_gains();
    let (m_inv, _, jpj) = rest_terms(model, cfg, q);
    let (kq, dq) = match kind {
        ControllerKind::PositionPosition => (DMatrix::from_diagonal(k), DMatrix::from_diagonal(d)),
        ControllerKind::Hybrid => {
            let kv = r.controller.null_joint_damping();
            let p = DMatrix::identity(n, n) - &jpj;
            (
                DMatrix::from_diagonal(k) * &jpj,
                DMatrix::from_diagonal(d) * &jpj + p * kv,
            )
        }
        _ => panic!("eq. 5.32 and 5.37 are position-position's and hybrid's"),
    };
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    a.view_mut((0, n), (n, n)).fill_with_identity();
    a.view_mut((n, 0), (n, n)).copy_from(&(-&m_inv * kq));
    a.view_mut((n, n), (n, n)).copy_from(&(-&m_inv * dq));
    a
}

/// The closed forms of the mean eigenvalue: σ = −tr(M⁻¹ K_v)/2n with K_v the
/// joint damping (position-position, eq. 4.6) or D J⁺J + k_v (I − J⁺J)
/// (hybrid: the trace of eq. 5.37's matrix, with the null damping of 5.33).
pub fn mean_eigenvalue_closed_form(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> f64 {
    report_local_matrix(model, cfg, kind, q).trace() / (2.0 * model.nv() as f64)
}

/// The stiffness law's mean eigenvalue at rest at `q`: eq. 4.13,
/// σ = −tr(M⁻¹ Jᵀ K_vs J)/2n, and the same with the null damping the law
/// runs, −tr(M⁻¹ (Jᵀ K_vs J + k_v (I − J⁺J)))/2n, which 4.13 omits:
/// (as printed, with the null damping).
pub fn stiffness_mean_eigenvalue(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    q: &DVector<f64>,
) -> (f64, f64) {
    let n = model.nv();
    let r = rig(model, cfg, ControllerKind::Stiffness, q);
    let kv = r.controller.null_joint_damping();
    let d = DMatrix::from_diagonal(&DVector::from_row_slice(
        &r.controller.setup.gains.task_damping,
    ));
    let (m_inv, j, jpj) = rest_terms(model, cfg, q);
    let null = DMatrix::identity(n, n) - jpj; // I − J⁺J
    let task = j.transpose() * d * &j; // Jᵀ K_vs J
    let printed = -(&m_inv * &task).trace() / (2.0 * n as f64); // (4.13)
    let with_null = -(&m_inv * (task + null * kv)).trace() / (2.0 * n as f64);
    (printed, with_null)
}

/// Length of the settling run (s).
pub const SETTLE_WINDOW: f64 = 5.0;

/// (converged, settle time, controller tick times in ns) from a perturbed start.
pub fn settle(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
    seed: u64,
) -> (bool, f64, Vec<f64>) {
    let mut r = rig(model, cfg, kind, q);
    let target = r.arm.tool_pose();
    r.arm.reset(&small_start(q, seed), &DVector::zeros(q.len()));
    let mut last_outside = 0.0;
    let mut ticks = Vec::new();
    let period = r.period;
    let mut state = teleop_core::arm_io::JointState::zeros(q.len());
    let steps = (SETTLE_WINDOW / period) as usize;
    for _ in 0..steps {
        use teleop_core::arm_io::ArmIo;
        let _ = r.arm.read_state(&mut state);
        let w = r.arm.read_wrist_wrench();
        let start = Instant::now();
        let tau = r.controller.step(
            &state.q,
            &state.qd,
            w.as_ref(),
            Some(&fixed(target)),
            period,
        );
        ticks.push(start.elapsed().as_nanos() as f64);
        let _ = r.arm.write_torques(tau);
        r.arm.step(period);
        let e = pose_error(&target, &r.arm.tool_pose());
        if e.fixed_rows::<3>(0).norm() > 1e-3 || e.fixed_rows::<3>(3).norm() > 1e-2 {
            last_outside = r.arm.time;
        }
    }
    let converged = last_outside < SETTLE_WINDOW - 0.5 && r.arm.state.qd.amax() < 0.05;
    (converged, last_outside, ticks)
}

/// A start perturbed by up to 0.08 rad per joint from `q` (seeded).
pub(super) fn small_start(q: &DVector<f64>, seed: u64) -> DVector<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    DVector::from_fn(q.len(), |i, _| q[i] + rng.random_range(-0.08..0.08))
}
