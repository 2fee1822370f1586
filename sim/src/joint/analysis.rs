//! Joint analysis built on the model: simulated limit cycles, their stability,
//! the K_tor sweep, a lead/lag compensator, and the unmodeled-dynamics
//! estimate of report §6.2.

use nalgebra::{Complex, Matrix4, Vector4};
use num_complex::Complex64;
use serde::Serialize;

use super::limit_cycle::{predict, LimitCycle};
use super::linear::{backdrive_velocity, state_space};
use super::model::JointParams;
use super::simulate::{run, step, JointState, LeadLag};

/// Fixed simulation step (s).
pub const DT: f64 = 1e-5;

/// The joint at rest with the gear's input displaced by `amplitude` (rad,
/// joint side): where a limit-cycle run starts.
pub fn cycle_start(p: &JointParams, amplitude: f64) -> JointState {
    JointState {
        motor_angle: p.gear_ratio * amplitude,
        gear_output: amplitude,
        ..Default::default()
    }
}

/// A limit cycle measured in the time simulation: amplitude of θ_m/n (rad)
/// and frequency (Hz), over the last 1.5 s of a 3 s run from `start_amplitude`.
pub fn simulate_limit_cycle(
    p: &JointParams,
    start_amplitude: f64,
    compensator: Option<&LeadLag>,
) -> Option<(f64, f64)> {
    let start = cycle_start(p, start_amplitude);
    let mut samples: Vec<(f64, f64)> = Vec::with_capacity(150_000);
    run(
        p,
        start,
        compensator,
        |_| (0.0, 0.0),
        3.0,
        DT,
        |t, s, _| {
            if t >= 1.5 {
                samples.push((t, s.motor_angle / p.gear_ratio));
            }
        },
    );
    let mean = samples.iter().map(|x| x.1).sum::<f64>() / samples.len() as f64;
    let (lo, hi) = samples
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x.1), b.max(x.1)));
    let amplitude = 0.5 * (hi - lo);
    if amplitude < 0.05 * p.backlash.width.max(1e-9) {
        return None;
    }
    // Upward mean crossings, interpolated.
    let crossings: Vec<f64> = samples
        .windows(2)
        .filter(|w| w[0].1 < mean && w[1].1 >= mean)
        .map(|w| w[0].0 + (mean - w[0].1) / (w[1].1 - w[0].1) * (w[1].0 - w[0].0))
        .collect();
    if crossings.len() < 3 {
        return None;
    }
    let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    Some((amplitude, 1.0 / period))
}

/// A predicted limit cycle and what the simulation says of it.
#[derive(Clone, Debug, Serialize)]
pub struct CheckedCycle {
    pub predicted: LimitCycle,
    /// Simulated (amplitude, Hz) starting near the prediction, if it persisted.
    pub simulated: Option<(f64, f64)>,
    /// Stable: the simulation started 1.5× outside it settles on it (within 25 %).
    pub stable: bool,
}

/// Predicts the limit cycles in `band` and checks each by simulation.
pub fn check_cycles(
    p: &JointParams,
    band: (f64, f64),
    compensator: Option<&LeadLag>,
) -> Vec<CheckedCycle> {
    let c = compensator.copied();
    let cfun = c.map(|c| move |s: Complex64| (s * c.zero + 1.0) / (s * c.pole + 1.0));
    let cref: Option<&dyn Fn(Complex64) -> Complex64> =
        cfun.as_ref().map(|f| f as &dyn Fn(Complex64) -> Complex64);
    predict(p, band, 1e-8, cref)
        .into_iter()
        .map(|lc| {
            let simulated = simulate_limit_cycle(p, 1.5 * lc.gear_angle_amplitude, compensator);
            let stable = simulated.is_some_and(|(a, _)| {
                ((a - lc.gear_angle_amplitude) / lc.gear_angle_amplitude).abs() < 0.25
            });
            CheckedCycle {
                predicted: lc,
                simulated,
                stable,
            }
        })
        .collect()
}

/// One row of the K_tor sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    pub ktor: f64,
    /// The stable predicted cycle, if any.
    pub predicted: Option<LimitCycle>,
    /// The simulated cycle (from a start at 1.5× the predicted amplitude, or 2 b without prediction).
    pub simulated: Option<(f64, f64)>,
    /// Relative errors of amplitude and frequency, when both exist.
    pub amplitude_error: Option<f64>,
    pub frequency_error: Option<f64>,
}

pub fn sweep_ktor(
    p: &JointParams,
    values: &[f64],
    band: (f64, f64),
    mut progress: impl FnMut(usize, usize),
) -> Vec<SweepRow> {
    values
        .iter()
        .enumerate()
        .map(|(k, &ktor)| {
            progress(k, values.len());
            let mut q = p.clone();
            q.ktor = ktor;
            let cycles = check_cycles(&q, band, None);
            let stable = cycles.iter().find(|c| c.stable).cloned();
            let simulated = match &stable {
                Some(c) => c.simulated,
                None => simulate_limit_cycle(&q, 2.0 * q.backlash.width, None),
            };
            let (amplitude_error, frequency_error) = match (&stable, simulated) {
                (Some(c), Some((a, f))) => (
                    Some((c.predicted.gear_angle_amplitude - a) / a),
                    Some((c.predicted.frequency_hz - f) / f),
                ),
                _ => (None, None),
            };
            SweepRow {
                ktor,
                predicted: stable.map(|c| c.predicted),
                simulated,
                amplitude_error,
                frequency_error,
            }
        })
        .collect()
}

/// The outcome of a compensator design.
#[derive(Clone, Debug, Serialize)]
pub struct Compensation {
    pub compensator: LeadLag,
    /// The stable limit cycle predicted with it, if any.
    pub predicted: Option<LimitCycle>,
    /// The simulated one, from 1.5× the uncompensated amplitude.
    pub simulated: Option<(f64, f64)>,
    /// Backdrive velocity with the compensator (PD off, 1 N·m), simulated.
    pub backdrive: f64,
}

/// Designs a lead/lag C(s) = (τ_z s + 1)/(τ_p s + 1) (unit DC gain, so the
/// friction compensation of eq. 6.11–6.14 is kept) from the prediction:
/// candidates with corners around the limit-cycle frequency ω_lc, leads and
/// lags, each scored by the larger of the stable limit-cycle amplitude the
/// describing functions predict with it (moving G₃ away from −1/N_B) and the
/// one simulated; a candidate must keep the backdriven joint (PD off) stable.
pub fn design_compensator(
    p: &JointParams,
    lc: &LimitCycle,
    band: (f64, f64),
) -> Option<Compensation> {
    let mut best: Option<(f64, LeadLag)> = None;
    for corner in [0.1, 0.3, 1.0, 3.0] {
        for ratio in [0.1f64, 0.3, 3.0, 10.0] {
            // Geometric mean of the two corners at corner·ω_lc.
            let wc = corner * lc.omega;
            let c = LeadLag {
                zero: ratio.sqrt() / wc,
                pole: 1.0 / (ratio.sqrt() * wc),
            };
            let backdrive = simulated_backdrive(p, Some(&c));
            if !(backdrive.is_finite() && backdrive.abs() < 1e3) {
                continue;
            }
            let predicted = check_cycles(p, band, Some(&c))
                .iter()
                .filter(|k| k.stable)
                .map(|k| k.predicted.gear_angle_amplitude)
                .fold(0.0, f64::max);
            // Checked in simulation too: the describing function's filter
            // hypothesis can fail once the compensator reshapes the loop.
            let simulated = simulate_limit_cycle(p, 1.5 * lc.gear_angle_amplitude, Some(&c))
                .map_or(0.0, |(a, _)| a);
            let amp = predicted.max(simulated);
            if best.is_none_or(|(a, _)| amp < a) {
                best = Some((amp, c));
            }
        }
    }
    let (_, c) = best?;
    let predicted = check_cycles(p, band, Some(&c))
        .into_iter()
        .find(|k| k.stable)
        .map(|k| k.predicted);
    Some(Compensation {
        compensator: c,
        predicted,
        simulated: simulate_limit_cycle(p, 1.5 * lc.gear_angle_amplitude, Some(&c)),
        backdrive: simulated_backdrive(p, Some(&c)),
    })
}

/// Steady backdrive velocity (rad/s per N·m) measured in the time simulation:
/// PD off, a unit load torque, 20 s.
pub fn simulated_backdrive(p: &JointParams, compensator: Option<&LeadLag>) -> f64 {
    let mut q = p.linear();
    q.kp = 0.0;
    q.kv = 0.0;
    let mut blown = false;
    let end = run(
        &q,
        JointState::default(),
        compensator,
        |_| (0.0, 1.0),
        20.0,
        DT,
        |_, s, _| {
            blown |= s.load_speed.is_nan() || s.load_speed.abs() >= 1e6;
        },
    );
    if blown {
        f64::INFINITY
    } else {
        end.load_speed
    }
}

/// The linear closed-loop response H(jω) from θ_d to θ'_m/n (joint side).
pub fn linear_closed_loop(p: &JointParams, omega: f64) -> Complex64 {
    let (a, _) = state_space(&p.linear());
    let n = p.gear_ratio;
    // θ_d enters as K_T K_p θ_d / J_m in θ̈_m.
    let b = Vector4::new(0.0, p.torque_constant * p.kp / p.motor_inertia, 0.0, 0.0);
    let m: Matrix4<Complex<f64>> = Matrix4::from_fn(|r, c| {
        let d = if r == c {
            Complex::new(0.0, omega)
        } else {
            Complex::new(0.0, 0.0)
        };
        d - Complex::new(a[(r, c)], 0.0)
    });
    let bc = b.map(|x| Complex::new(x, 0.0));
    let x = m.lu().solve(&bc).unwrap_or_else(Vector4::zeros);
    x[0] / n
}

/// The closed-loop response H(jω) of the (nonlinear) joint measured by a sine
/// of amplitude `amplitude` (rad, joint side) on θ_d: first harmonic of
/// θ'_m/n over whole periods after settling.
pub fn measured_closed_loop(p: &JointParams, omega: f64, amplitude: f64) -> Complex64 {
    let period = 2.0 * std::f64::consts::PI / omega;
    let settle = (1.0f64).max(4.0 * period);
    let periods = (2.0 / period).ceil().max(4.0);
    let total = settle + periods * period;
    let steps = (total / DT).round() as usize;
    let mut s = JointState::default();
    let (mut re, mut im) = (0.0, 0.0);
    let mut count = 0.0;
    for k in 0..steps {
        let t = k as f64 * DT;
        let u = amplitude * (omega * t).sin();
        step(p, &mut s, None, u, 0.0, DT);
        if t >= settle {
            let y = s.gear_output;
            re += y * (omega * t).sin();
            im += y * (omega * t).cos();
            count += 1.0;
        }
    }
    Complex64::new(re, im) * (2.0 / count) / amplitude
}

/// E = −[1 + G⁻¹ (1 − H⁻¹)⁻¹] (report eq. 6.86, evaluated as printed) for the
/// nominal loop G with H_nom = G/(1 + G), i.e. G = H_nom/(1 − H_nom), and the
/// robustness margin |1 + G⁻¹| of eq. 6.87.
pub fn unmodeled(h_nominal: Complex64, h_measured: Complex64) -> (Complex64, f64) {
    let one = Complex64::new(1.0, 0.0);
    let g = h_nominal / (one - h_nominal);
    let e = -(one + (one / g) * (one / (one - one / h_measured)));
    (e, (one + one / g).norm())
}

/// The backdrive velocity of the closed form, for comparison.
pub fn backdrive_closed_form(p: &JointParams) -> f64 {
    let mut q = p.linear();
    q.kp = 0.0;
    q.kv = 0.0;
    backdrive_velocity(&q)
}
