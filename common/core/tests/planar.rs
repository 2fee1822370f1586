//! A two-link planar arm whose M, C and g are written out in closed form
//! [Spong, Hutchinson, Vidyasagar 2006, §7.4.1].

mod support;

use nalgebra::{DMatrix, DVector};
use support::*;
use teleop_core::{
    coriolis::coriolis_matrix, crba::crba, kinetic_energy::kinetic_energy, rnea::gravity_torque,
    Data,
};

// The parameters of PLANAR_URDF.
const M1: f64 = 2.0;
const M2: f64 = 1.5;
const L1: f64 = 1.0;
const LC1: f64 = 0.4;
const LC2: f64 = 0.3;
const I1: f64 = 0.08;
const I2: f64 = 0.05;
const G: f64 = 9.81;

fn closed_form(q: &DVector<f64>, qd: &DVector<f64>) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>) {
    let (c2, s2) = (q[1].cos(), q[1].sin());
    let m11 = M1 * LC1 * LC1 + M2 * (L1 * L1 + LC2 * LC2 + 2.0 * L1 * LC2 * c2) + I1 + I2;
    let m12 = M2 * (LC2 * LC2 + L1 * LC2 * c2) + I2;
    let m22 = M2 * LC2 * LC2 + I2;
    let h = -M2 * L1 * LC2 * s2;
    let m = DMatrix::from_row_slice(2, 2, &[m11, m12, m12, m22]);
    let c = DMatrix::from_row_slice(2, 2, &[h * qd[1], h * (qd[0] + qd[1]), -h * qd[0], 0.0]);
    let g1 = (M1 * LC1 + M2 * L1) * G * q[0].cos() + M2 * LC2 * G * (q[0] + q[1]).cos();
    let g2 = M2 * LC2 * G * (q[0] + q[1]).cos();
    (m, c, DVector::from_vec(vec![g1, g2]))
}

#[test]
fn planar_two_link_matches_closed_form() {
    let model = planar();
    let mut data = Data::new(&model);
    let mut r = rng(5);
    for _ in 0..200 {
        let q = random_vector(&mut r, 2, 3.0);
        let qd = random_vector(&mut r, 2, 3.0);
        let (m, c, g) = closed_form(&q, &qd);
        assert!((crba(&model, &mut data, &q) - &m).amax() < 1e-12);
        assert!((gravity_torque(&model, &mut data, &q) - &g).amax() < 1e-12);
        // The Christoffel-symbol C of the closed form, entry by entry.
        assert!((coriolis_matrix(&model, &mut data, &q, &qd) - &c).amax() < 1e-12);
    }
}

#[test]
fn kinetic_energy_matches_the_sum_over_the_links() {
    // T = Σ ½ m_i |v_ci|² + ½ I_i ω_i², written out for the planar pair.
    let model = planar();
    let mut data = Data::new(&model);
    let mut r = rng(9);
    for _ in 0..200 {
        let q = random_vector(&mut r, 2, 3.0);
        let qd = random_vector(&mut r, 2, 3.0);
        let (w1, w2) = (qd[0], qd[0] + qd[1]);
        let (a1, a2) = (q[0], q[0] + q[1]);
        // Centre-of-mass velocities in the plane.
        let v1 = [-LC1 * a1.sin() * w1, LC1 * a1.cos() * w1];
        let v2 = [
            -L1 * a1.sin() * w1 - LC2 * a2.sin() * w2,
            L1 * a1.cos() * w1 + LC2 * a2.cos() * w2,
        ];
        let t = 0.5 * M1 * (v1[0] * v1[0] + v1[1] * v1[1])
            + 0.5 * M2 * (v2[0] * v2[0] + v2[1] * v2[1])
            + 0.5 * I1 * w1 * w1
            + 0.5 * I2 * w2 * w2;
        let got = kinetic_energy(&model, &mut data, &q, &qd);
        assert!((got - t).abs() < 1e-12 * t.max(1.0), "{got} vs {t}");
    }
}
