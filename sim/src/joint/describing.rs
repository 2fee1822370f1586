//! Describing functions (report §6.1.2.3), every one computed the same way:
//! numerical Fourier integration of the nonlinearity's response to a
//! sinusoid (the method of eq. 6.42–6.45, errata 9 of docs/REPORT.md):
//! ```text
//! x(t) = A sin ωt,   y = NL(x)   (a memory nonlinearity runs one period first)
//! b₁ = (2/T) ∫ y sin ωt dt,  a₁ = (2/T) ∫ y cos ωt dt,   N(A) = (b₁ + j a₁) / A
//! ```
//! The standard closed forms are tested against it: saturation (eq. 6.26,
//! 6.34) N = f(a/A), backlash (eq. 6.24–6.25) with α = b/A_x,
//! n_p = ½[1 + f(1 − α)], n_q = −(2α − α²)/π, and Coulomb friction 4F/(πA),
//! where f(γ) = (2/π)(asin γ + γ√(1 − γ²)) for |γ| ≤ 1 (±1 outside).
//! The printed DF of Coulomb friction plus stiction (6.21) is not
//! self-consistent (errata 9): only the numerical one is used.

use num_complex::Complex64;

use super::model::{
    backlash, friction, gearbox, saturation, Backlash, Friction, Gearbox, Saturation,
};

/// Samples per period of the Fourier integration.
pub const SAMPLES: usize = 1024;

/// The first harmonic (b₁ + j a₁)/A of `nl` driven by A sin θ over one period
/// (after one settling period when `memory` is set), θ = ωt.
pub fn describing_function(
    amplitude: f64,
    memory: bool,
    mut nl: impl FnMut(f64, f64) -> f64,
) -> Complex64 {
    if amplitude <= 0.0 {
        return Complex64::new(0.0, 0.0);
    }
    let periods = if memory { 2 } else { 1 };
    let (mut b1, mut a1) = (0.0, 0.0);
    for p in 0..periods {
        for k in 0..SAMPLES {
            let theta = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / SAMPLES as f64;
            let y = nl(amplitude * theta.sin(), theta);
            if p + 1 == periods {
                b1 += y * theta.sin();
                a1 += y * theta.cos();
            }
        }
    }
    let scale = 2.0 / SAMPLES as f64;
    Complex64::new(b1 * scale, a1 * scale) / amplitude
}

/// f(γ) of the closed forms.
pub fn f(gamma: f64) -> f64 {
    if gamma <= -1.0 {
        -1.0
    } else if gamma >= 1.0 {
        1.0
    } else {
        2.0 / std::f64::consts::PI * (gamma.asin() + gamma * (1.0 - gamma * gamma).sqrt())
    }
}

/// NLSat DF at input amplitude A (the input is the motor torque command).
pub fn saturation_df(amplitude: f64, s: &Saturation) -> Complex64 {
    describing_function(amplitude, false, |x, _| saturation(x, s))
}

/// NLSat closed form f(T_max / A) (eq. 6.34).
pub fn saturation_closed_form(amplitude: f64, t_max: f64) -> f64 {
    f(t_max / amplitude)
}

/// NLB DF at input amplitude A (joint-side angle).
pub fn backlash_df(amplitude: f64, b: &Backlash) -> Complex64 {
    let mut y = 0.0;
    describing_function(amplitude, true, |x, _| {
        y = backlash(x, y, b);
        y
    })
}

/// NLB closed form (eq. 6.24–6.25) in terms of α = b / A (b the total width).
pub fn backlash_closed_form(alpha: f64) -> Complex64 {
    if alpha >= 2.0 {
        return Complex64::new(0.0, 0.0);
    }
    Complex64::new(
        0.5 * (1.0 + f(1.0 - alpha)),
        -(2.0 * alpha - alpha * alpha) / std::f64::consts::PI,
    )
}

/// NLF_m DF at speed amplitude A.
pub fn friction_df(amplitude: f64, fr: &Friction) -> Complex64 {
    describing_function(amplitude, false, |x, _| friction(x, fr))
}

/// NLGB DF (eq. 6.42–6.45): output torque A sin(θ + β) with the motor speed sin θ setting the power flow.
pub fn gearbox_df(amplitude: f64, phase: f64, g: &Gearbox) -> Complex64 {
    // Integrate against the input's own phase: x = A sin(θ + β).
    if amplitude <= 0.0 {
        return Complex64::new(0.0, 0.0);
    }
    let (mut b1, mut a1) = (0.0, 0.0);
    for k in 0..SAMPLES {
        let theta = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / SAMPLES as f64;
        let x = amplitude * (theta + phase).sin();
        let y = gearbox(x, theta.sin(), g);
        b1 += y * (theta + phase).sin();
        a1 += y * (theta + phase).cos();
    }
    let scale = 2.0 / SAMPLES as f64;
    Complex64::new(b1 * scale, a1 * scale) / amplitude
}
