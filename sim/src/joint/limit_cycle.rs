//! Limit-cycle prediction by describing functions (report §6.1.2.3.6–7).
//!
//! With θ̇_m = A₁ sin ωt, s = jω, the harmonic balance of eq. 6.67 (Case 1) and
//! 6.76 (Case 2) is
//! ```text
//! F(α, ω) = 1 + G₂ [ N_sat K_T (K_v + K'_tor G₁ N_B/(s n) + K_p N_B/(s n)) + N_F + N_GB G₁ N_B/(s n²) ] = 0
//! G₂ = 1/(J_m s + K_vm),   G₁ = s K_s (J_L s + K_vL)/(J_L s² + K_vL s + K_s)      (6.51)
//! α = b n ω / A₁  (6.78), 0 < α < 2 (6.82);  K'_tor = K_tor (Case 1), 0 (Case 2)
//! ```
//! N_B(α) is the backlash DF at the gear input amplitude A₁/(nω); N_F the
//! motor-friction DF at A₁; N_sat the saturation DF at the motor torque
//! command amplitude K_T |K_v + K'_tor G₁N_B/(sn) + K_p N_B/(sn)| A₁; N_GB the
//! gearbox DF at the amplitude and phase of T_s/n = G₁ N_B A₁/(s n²) (6.55–6.58
//! in phasor form). F = 0 is G₃ = −1/N_B (6.77) multiplied out; it is solved as
//! |F|² ≤ tol (6.83–6.85) by Nelder–Mead (argmin) from a grid of starts.

use argmin::core::{CostFunction, Error, Executor};
use argmin::solver::neldermead::NelderMead;
use num_complex::Complex64;

use super::describing::{backlash_closed_form, friction_df, gearbox_df, saturation_df};
use super::model::{JointParams, Sensor};

/// A predicted limit cycle.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LimitCycle {
    pub alpha: f64,
    /// Angular frequency ω (rad/s).
    pub omega: f64,
    /// Frequency (Hz).
    pub frequency_hz: f64,
    /// Motor speed amplitude A₁ (rad/s).
    pub motor_speed_amplitude: f64,
    /// Amplitude of the gear input angle θ_m/n (rad, joint side) = A₁/(nω).
    pub gear_angle_amplitude: f64,
    /// |F|² at the solution.
    pub residual: f64,
}

/// Complex factors on each describing function: 1 is the sinusoidal DF;
/// a factor measured in a simulated cycle (its block's fundamental out over
/// fundamental in, over the sinusoidal DF at the same input amplitude)
/// asks what the harmonic balance predicts with that block as the cycle
/// has it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DfFactors {
    pub saturation: Complex64,
    pub backlash: Complex64,
    pub friction: Complex64,
    pub gearbox: Complex64,
}

impl Default for DfFactors {
    fn default() -> Self {
        let one = Complex64::new(1.0, 0.0);
        Self {
            saturation: one,
            backlash: one,
            friction: one,
            gearbox: one,
        }
    }
}

fn g1(p: &JointParams, s: Complex64) -> Complex64 {
    s * p.stiffness * (s * p.load_inertia + p.load_damping)
        / (s * s * p.load_inertia + s * p.load_damping + p.stiffness)
}

fn g2(p: &JointParams, s: Complex64) -> Complex64 {
    Complex64::new(1.0, 0.0) / (s * p.motor_inertia + p.motor_damping)
}

/// The harmonic balance split as F = D + N_B·U, with
/// D = 1 + G₂ (N_F + N_sat K_T K_v) and U = G₂ [N_sat K_T (K'_tor C G₁ + K_p)/(s n) + N_GB G₁/(s n²)],
/// every DF taken at the amplitudes implied by (α, ω). Returns (D, U, N_B).
fn loop_terms(
    p: &JointParams,
    alpha: f64,
    omega: f64,
    compensator: Option<&dyn Fn(Complex64) -> Complex64>,
    factors: &DfFactors,
) -> (Complex64, Complex64, Complex64) {
    let one = Complex64::new(1.0, 0.0);
    let s = Complex64::new(0.0, omega);
    let n = p.gear_ratio;
    let a1 = p.backlash.width * n * omega / alpha;
    let nb = if p.backlash.enabled {
        backlash_closed_form(alpha) * factors.backlash
    } else {
        one
    };
    let g1s = g1(p, s);
    let c = compensator.map(|f| f(s)).unwrap_or(one);
    let ktor = if p.sensor == Sensor::JointTorque {
        p.ktor
    } else {
        0.0
    };
    let control = p.kv + ktor * c * g1s * nb / (s * n) + p.kp * nb / (s * n);
    let nsat = if p.saturation.enabled {
        saturation_df(p.torque_constant * control.norm() * a1, &p.saturation) * factors.saturation
    } else {
        one
    };
    let nf = if p.motor_friction.enabled {
        friction_df(a1, &p.motor_friction) * factors.friction
    } else {
        Complex64::new(0.0, 0.0)
    };
    let ts_over_n = g1s * nb / (s * n * n); // T_s/n per unit motor-speed phasor
    let ngb = if p.gearbox.enabled {
        gearbox_df(ts_over_n.norm() * a1, ts_over_n.arg(), &p.gearbox) * factors.gearbox
    } else {
        one
    };
    let g2s = g2(p, s);
    let d = 1.0 + g2s * (nf + nsat * p.torque_constant * p.kv);
    let u = g2s
        * (nsat * p.torque_constant * (ktor * c * g1s + p.kp) / (s * n) + ngb * g1s / (s * n * n));
    (d, u, nb)
}

/// F(α, ω) of the harmonic balance, with an optional compensator C(s) on the torque feedback.
pub fn harmonic_balance(
    p: &JointParams,
    alpha: f64,
    omega: f64,
    compensator: Option<&dyn Fn(Complex64) -> Complex64>,
) -> Complex64 {
    harmonic_balance_with(p, alpha, omega, compensator, &DfFactors::default())
}

/// [`harmonic_balance`] with each describing function times its factor.
pub fn harmonic_balance_with(
    p: &JointParams,
    alpha: f64,
    omega: f64,
    compensator: Option<&dyn Fn(Complex64) -> Complex64>,
    factors: &DfFactors,
) -> Complex64 {
    let (d, u, nb) = loop_terms(p, alpha, omega, compensator, factors);
    d + nb * u
}

/// G₃(jω) of eq. 6.77 at the amplitudes implied by α (its value depends on α
/// through the other nonlinearities): the limit-cycle condition is G₃ = −1/N_B(α).
pub fn g3(
    p: &JointParams,
    alpha: f64,
    omega: f64,
    compensator: Option<&dyn Fn(Complex64) -> Complex64>,
) -> Complex64 {
    let (d, u, _) = loop_terms(p, alpha, omega, compensator, &DfFactors::default());
    u / d
}

struct Residual<'a> {
    p: &'a JointParams,
    band: (f64, f64),
    compensator: Option<&'a dyn Fn(Complex64) -> Complex64>,
    factors: &'a DfFactors,
}

impl CostFunction for Residual<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Self::Param) -> Result<f64, Error> {
        // Parameters: α and log ω, kept inside their ranges by a penalty.
        let (alpha, omega) = (x[0], x[1].exp());
        if !(alpha > 1e-4 && alpha < 1.999 && omega >= self.band.0 && omega <= self.band.1) {
            return Ok(1e6);
        }
        Ok(harmonic_balance_with(self.p, alpha, omega, self.compensator, self.factors).norm_sqr())
    }
}

/// Every (α, ω) with |F|² ≤ `tol`, 0 < α < 2, ω in `band` (rad/s), distinct solutions only.
pub fn predict(
    p: &JointParams,
    band: (f64, f64),
    tol: f64,
    compensator: Option<&dyn Fn(Complex64) -> Complex64>,
) -> Vec<LimitCycle> {
    predict_with(p, band, tol, compensator, &DfFactors::default())
}

/// [`predict`] with each describing function times its factor.
pub fn predict_with(
    p: &JointParams,
    band: (f64, f64),
    tol: f64,
    compensator: Option<&dyn Fn(Complex64) -> Complex64>,
    factors: &DfFactors,
) -> Vec<LimitCycle> {
    let mut out: Vec<LimitCycle> = Vec::new();
    if !p.backlash.enabled || p.backlash.width <= 0.0 {
        return out;
    }
    let (lo, hi) = (band.0.ln(), band.1.ln());
    for ai in 0..6 {
        for wi in 0..10 {
            let a0 = 0.1 + 1.8 * ai as f64 / 5.0;
            let w0 = lo + (hi - lo) * (wi as f64 + 0.5) / 10.0;
            let simplex = vec![vec![a0, w0], vec![a0 + 0.1, w0], vec![a0, w0 + 0.1]];
            let Ok(solver) = NelderMead::new(simplex).with_sd_tolerance(1e-14) else {
                continue;
            };
            let problem = Residual {
                p,
                band,
                compensator,
                factors,
            };
            let Ok(res) = Executor::new(problem, solver)
                .configure(|s| s.max_iters(400))
                .run()
            else {
                continue;
            };
            let state = res.state();
            let (Some(x), cost) = (state.best_param.clone(), state.best_cost) else {
                continue;
            };
            if cost > tol {
                continue;
            }
            let (alpha, omega) = (x[0], x[1].exp());
            if out
                .iter()
                .any(|c| (c.alpha - alpha).abs() < 1e-3 && ((c.omega - omega) / omega).abs() < 1e-3)
            {
                continue;
            }
            let a1 = p.backlash.width * p.gear_ratio * omega / alpha;
            out.push(LimitCycle {
                alpha,
                omega,
                frequency_hz: omega / (2.0 * std::f64::consts::PI),
                motor_speed_amplitude: a1,
                gear_angle_amplitude: a1 / (p.gear_ratio * omega),
                residual: cost,
            });
        }
    }
    out.sort_by(|a, b| a.alpha.total_cmp(&b.alpha));
    out
}
