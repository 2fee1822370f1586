//! Linear analysis of the joint (nonlinearities off), report §6.1.2.1–2.
//!
//! State x = (θ_m, θ̇_m, θ_L, θ̇_L), input the load torque T_L, θ_d = 0:
//! ```text
//! T_s = K_s (θ_m/n − θ_L),   i = −K_p θ_m/n − K_v θ̇_m − K_tor T_fb
//! J_m θ̈_m = K_T i − K_vm θ̇_m − T_s/n,   J_L θ̈_L = T_s − K_vL θ̇_L − T_L
//! ```
//! Steady backdrive velocity under a unit load torque, K_p = K_v = 0:
//! ```text
//! Case 1 (T_fb = T_s):  θ̇_L = −1 / [K_vL + n² K_vm / (n K_T K_tor + 1)]        (6.11–6.14)
//! Case 2 (T_fb = T_L):  θ̇_L = −(n K_T K_tor + 1) / [K_vL + n² K_vm]            (6.17–6.19)
//! ```
//! Erratum found here: eq. 6.17 as printed divides n K_T K_tor by K_s, which
//! is not dimensionless (K_T K_tor is); the derivation from 6.1–6.4 with the
//! sensor on T_L gives the form above, which also yields 6.18 (K_tor = 0) and
//! 6.19 (K_tor → ∞). The tests check it against the time simulation.
//!
//! Characteristic polynomial (6.16, generalised with the PD gains):
//! ```text
//! p(s) = n² P_m(s) (P_L(s) + K_s) + (n K_T K'_tor + 1) K_s P_L(s)
//! P_m = J_m s² + (K_vm + K_T K_v) s + K_T K_p / n,   P_L = J_L s² + K_vL s
//! K'_tor = K_tor in Case 1, 0 in Case 2 (T_L is an input, not a state)
//! ```
//! which reproduces the printed s⁴, s³ and s² coefficients for K_p = K_v = 0.
//! Erratum: the printed last bracket, n² K_vm K_s + K_vL K_s (n K_T K_tor + 1),
//! is the s¹ coefficient (its s is lost), so for K_p = 0 the polynomial has
//! no constant term: a pole at s = 0 (θ_m free to drift, no position loop),
//! not a Hurwitz quartic.

use nalgebra::{Matrix4, Vector4};

use super::model::{JointParams, Sensor};

/// (A, b): ẋ = A x + b T_L for the linear joint.
pub fn state_space(p: &JointParams) -> (Matrix4<f64>, Vector4<f64>) {
    let n = p.gear_ratio;
    let (jm, jl, ks, kt) = (
        p.motor_inertia,
        p.load_inertia,
        p.stiffness,
        p.torque_constant,
    );
    let ktor_s = if p.sensor == Sensor::JointTorque {
        p.ktor
    } else {
        0.0
    };
    let ktor_l = if p.sensor == Sensor::Wrist {
        p.ktor
    } else {
        0.0
    };
    // i = −K_p θ_m/n − K_v ω_m − K_tor,s K_s (θ_m/n − θ_L) − K_tor,L T_L
    let mut a = Matrix4::zeros();
    a[(0, 1)] = 1.0;
    a[(1, 0)] = (kt * (-p.kp / n - ktor_s * ks / n) - ks / (n * n)) / jm;
    a[(1, 1)] = (-kt * p.kv - p.motor_damping) / jm;
    a[(1, 2)] = (kt * ktor_s * ks + ks / n) / jm;
    a[(2, 3)] = 1.0;
    a[(3, 0)] = ks / (n * jl);
    a[(3, 2)] = -ks / jl;
    a[(3, 3)] = -p.load_damping / jl;
    let b = Vector4::new(0.0, -kt * ktor_l / jm, 0.0, -1.0 / jl);
    (a, b)
}

/// Coefficients of p(s), highest power first (degree 4).
pub fn characteristic_polynomial(p: &JointParams) -> [f64; 5] {
    let n = p.gear_ratio;
    let kt = p.torque_constant;
    let ktor = if p.sensor == Sensor::JointTorque {
        p.ktor
    } else {
        0.0
    };
    let pm = [p.motor_inertia, p.motor_damping + kt * p.kv, kt * p.kp / n]; // s², s, 1
    let pl_ks = [p.load_inertia, p.load_damping, p.stiffness];
    let pl = [p.load_inertia, p.load_damping, 0.0];
    let mut c = [0.0; 5];
    for i in 0..3 {
        for j in 0..3 {
            c[i + j] += n * n * pm[i] * pl_ks[j];
        }
    }
    let g = (n * kt * ktor + 1.0) * p.stiffness;
    for j in 0..3 {
        c[2 + j] += g * pl[j];
    }
    c
}

/// Routh–Hurwitz: true when every root of the polynomial (highest power
/// first) has a negative real part.
pub fn routh_hurwitz_stable(coeffs: &[f64]) -> bool {
    let c: Vec<f64> = coeffs.iter().copied().skip_while(|x| *x == 0.0).collect();
    if c.len() < 2 {
        return false;
    }
    let sign = c[0].signum();
    let c: Vec<f64> = c.iter().map(|x| x * sign).collect();
    let cols = c.len().div_ceil(2);
    let mut rows: Vec<Vec<f64>> = vec![
        (0..cols).map(|k| *c.get(2 * k).unwrap_or(&0.0)).collect(),
        (0..cols)
            .map(|k| *c.get(2 * k + 1).unwrap_or(&0.0))
            .collect(),
    ];
    for r in 2..c.len() {
        let (a, b) = (&rows[r - 2], &rows[r - 1]);
        if b[0] == 0.0 {
            return false; // a zero pivot: roots on or right of the axis
        }
        let row: Vec<f64> = (0..cols)
            .map(|k| {
                let a_next = *a.get(k + 1).unwrap_or(&0.0);
                let b_next = *b.get(k + 1).unwrap_or(&0.0);
                (b[0] * a_next - a[0] * b_next) / b[0]
            })
            .collect();
        rows.push(row);
    }
    rows.iter().all(|r| r[0] > 0.0)
}

/// Steady load speed under a unit load torque with K_p = K_v = 0 (closed forms above).
pub fn backdrive_velocity(p: &JointParams) -> f64 {
    let n = p.gear_ratio;
    let g = n * p.torque_constant * p.ktor + 1.0;
    match p.sensor {
        Sensor::JointTorque => -1.0 / (p.load_damping + n * n * p.motor_damping / g),
        Sensor::Wrist => -g / (p.load_damping + n * n * p.motor_damping),
    }
}

/// Case 2 in contact: the load pressed against an environment of stiffness
/// K_E (N·m/rad), T_L = K_E θ_L. The wrist sensor then reads a function of
/// the state, so K_tor closes a loop that the free-load analysis (eq. 6.76,
/// T_L an input) does not have, as the report warns for Case 2:
/// A_c = A + b K_E e₃ᵀ (b of [`state_space`], e₃ selecting θ_L). For Case 1
/// the same substitution only adds the environment's spring.
pub fn contact_state_matrix(p: &JointParams, k_e: f64) -> Matrix4<f64> {
    let (mut a, b) = state_space(p);
    for r in 0..4 {
        a[(r, 2)] += b[r] * k_e;
    }
    a
}

/// The largest real part of an eigenvalue of [`contact_state_matrix`].
pub fn contact_max_real_part(p: &JointParams, k_e: f64) -> f64 {
    contact_state_matrix(p, k_e)
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::MIN, f64::max)
}

/// The smallest K_tor ≥ 0 at which the linear joint in contact with K_E
/// loses stability (bisection on the eigenvalues, to 1e-6 relative), or
/// None if it is stable up to `k_tor_max`; None also if it is unstable at
/// K_tor = 0.
pub fn contact_stability_limit(p: &JointParams, k_e: f64, k_tor_max: f64) -> Option<f64> {
    let with = |k: f64| {
        let mut q = p.clone();
        q.ktor = k;
        contact_max_real_part(&q, k_e)
    };
    if with(0.0) >= 0.0 || with(k_tor_max) < 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (0.0, k_tor_max);
    while hi - lo > 1e-6 * hi {
        let mid = 0.5 * (lo + hi);
        if with(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}
