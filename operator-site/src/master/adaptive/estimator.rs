//! The hand's impedance at the dither tones (report §3.3): band-pass,
//! lock-in, and the fit of K, B, M from two tones.

use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type, Q_BUTTERWORTH_F64};
use nalgebra::{IsometryMatrix3, Rotation3, Vector3};
use teleop_core::Twist;

use super::{AdaptiveConfig, AdaptiveMode};

/// A second-order band-pass (Butterworth high-pass then low-pass).
#[derive(Clone, Copy, Debug)]
struct BandPass {
    high: DirectForm2Transposed<f64>,
    low: DirectForm2Transposed<f64>,
}

impl BandPass {
    fn new(band: [f64; 2], period: f64) -> Self {
        let fs = (1.0 / period).hz();
        let make = |kind, f: f64| {
            DirectForm2Transposed::<f64>::new(
                Coefficients::<f64>::from_params(kind, fs, f.hz(), Q_BUTTERWORTH_F64)
                    .expect("band checked by AdaptiveConfig::validate"),
            )
        };
        Self {
            high: make(Type::HighPass, band[0]),
            low: make(Type::LowPass, band[1]),
        }
    }

    fn run(&mut self, x: f64) -> f64 {
        self.low.run(self.high.run(x))
    }
}

/// Lock-in of a 3-vector signal at the two dither tones: the signal less
/// its first sample, band-passed, then X_k = ⟨x̃ e^{−jω_k t}⟩ per axis
/// (x̃ = A sin(ω_k t + φ) gives |X_k| = A/2). ⟨·⟩ is two exponential
/// averages in series, each over half of `memory`: the other tone, 1.2 Hz
/// away, leaks in by 1/(1 + (Δω memory/2)²) = 1.7 % instead of one
/// average's 1/|1 + jΔω memory| = 6.6 %.
#[derive(Clone, Copy, Debug)]
pub struct ToneLockIn {
    filters: [BandPass; 3],
    /// X_k per tone and axis, as (re, im), after the first average and the second.
    first: [[(f64, f64); 3]; 2],
    phasor: [[(f64, f64); 3]; 2],
    /// The first sample, taken off every later one: the filters start at
    /// rest instead of ringing from a step of the signal's whole value.
    origin: Option<Vector3<f64>>,
}

impl ToneLockIn {
    pub fn new(band: [f64; 2], period: f64) -> Self {
        Self {
            filters: [BandPass::new(band, period); 3],
            first: [[(0.0, 0.0); 3]; 2],
            phasor: [[(0.0, 0.0); 3]; 2],
            origin: None,
        }
    }

    /// One sample `x` at time `t` (s) against the tones `hz`, forgetting at
    /// `blend` = period / memory.
    pub fn update(&mut self, x: &Vector3<f64>, t: f64, hz: &[f64; 2], blend: f64) {
        let tau = 2.0 * std::f64::consts::PI;
        let x0 = *self.origin.get_or_insert(*x);
        for axis in 0..3 {
            let xf = self.filters[axis].run(x[axis] - x0[axis]);
            for (k, f) in hz.iter().enumerate() {
                let (c, s) = ((tau * f * t).cos(), -(tau * f * t).sin());
                let a = &mut self.first[k][axis];
                a.0 += 2.0 * blend * (xf * c - a.0);
                a.1 += 2.0 * blend * (xf * s - a.1);
                let a = *a;
                let p = &mut self.phasor[k][axis];
                p.0 += 2.0 * blend * (a.0 - p.0);
                p.1 += 2.0 * blend * (a.1 - p.1);
            }
        }
    }

    /// X_k on `axis`, as (re, im).
    pub fn phasor(&self, tone: usize, axis: usize) -> (f64, f64) {
        self.phasor[tone][axis]
    }

    /// The amplitude of the signal's motion at tone `tone`, over the three
    /// axes: 2 |X_k|.
    pub fn amplitude(&self, tone: usize) -> f64 {
        2.0 * self.phasor[tone]
            .iter()
            .map(|(re, im)| re * re + im * im)
            .sum::<f64>()
            .sqrt()
    }
}

/// The hand's estimated impedance and the adaptive layer's state.
#[derive(Clone, Debug)]
pub struct HandEstimator {
    pub config: AdaptiveConfig,
    period: f64,
    /// θ = (K, B, M): stiffness (N/m), damping (N·s/m), mass (kg).
    pub theta: Vector3<f64>,
    /// The handle position's and the hand force's lock-ins.
    position: ToneLockIn,
    force: ToneLockIn,
    time: f64,
    /// Ticks the estimator has seen.
    pub samples: u64,
}

impl HandEstimator {
    pub fn new(config: AdaptiveConfig, period: f64) -> Self {
        let lock_in = ToneLockIn::new(config.band_hz, period);
        Self {
            config,
            period,
            theta: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
            position: lock_in,
            force: lock_in,
            time: 0.0,
            samples: 0,
        }
    }

    /// The control period (s).
    pub fn period(&self) -> f64 {
        self.period
    }

    /// The estimator's clock (s): the dither's and the lock-ins' phase.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The dither force to add at the handle this tick (master base frame, N).
    pub fn dither(&self) -> Vector3<f64> {
        if self.config.mode == AdaptiveMode::Off {
            return Vector3::zeros();
        }
        let a = self.config.dither_force;
        let tau = 2.0 * std::f64::consts::PI;
        Vector3::from_fn(|axis, _| {
            self.config
                .dither_hz
                .iter()
                .enumerate()
                .map(|(k, f)| {
                    let phase = tau * (axis as f64 / 3.0 + k as f64 * 0.37);
                    a * (tau * f * self.time + phase).sin()
                })
                .sum()
        })
    }

    /// One tick: the handle's position (master base frame) and the hand's
    /// force on it. Returns the stiffness estimate (N/m; NaN until the
    /// first memory has passed).
    ///
    /// Lock-in at each dither tone ω_k ([`ToneLockIn`]): X_k of the handle's
    /// position, F_k of the hand's force, the hand's impedance there
    /// Z_k = Σ F_k X̄_k / Σ |X_k|² over the axes, and from
    /// F = −(K − M ω²) x − j ω B x at the two tones:
    /// M = (Re Z₂ − Re Z₁)/(ω₂² − ω₁²), K = −Re Z₁ + M ω₁², B = −Im Z/ω.
    /// Only what moves at the tones enters: the operator's own motion and
    /// push, slow and uncorrelated with the dither, average out (a
    /// broadband least-squares fit let the slow part of the motion soak up
    /// the slow part of the push and missed K by half).
    /// A tick without a hand on the handle: the clock moves, nothing is learnt.
    pub fn advance(&mut self) {
        self.time += self.period;
    }

    pub fn update(&mut self, x: &Vector3<f64>, force: &Vector3<f64>) -> f64 {
        self.time += self.period;
        if self.config.mode == AdaptiveMode::Off {
            return self.theta[0];
        }
        let blend = self.period / self.config.memory;
        let hz = self.config.dither_hz;
        self.position.update(x, self.time, &hz, blend);
        self.force.update(force, self.time, &hz, blend);
        self.samples += 1;
        if (self.samples as f64) * self.period < self.config.memory {
            return self.theta[0];
        }
        let mut z = [(0.0, 0.0); 2];
        for (k, zk) in z.iter_mut().enumerate() {
            let (mut re, mut im, mut norm) = (0.0, 0.0, 0.0);
            for axis in 0..3 {
                let (xr, xi) = self.position.phasor(k, axis);
                let (fr, fi) = self.force.phasor(k, axis);
                re += fr * xr + fi * xi; // F X̄
                im += fi * xr - fr * xi;
                norm += xr * xr + xi * xi;
            }
            *zk = (re / norm, im / norm);
        }
        let w = hz.map(|f| std::f64::consts::TAU * f);
        let m = (z[1].0 - z[0].0) / (w[1] * w[1] - w[0] * w[0]); // −Re Z = K − M ω²
        let k = -z[0].0 + m * w[0] * w[0];
        let b = -0.5 * (z[0].1 / w[0] + z[1].1 / w[1]);
        self.theta = Vector3::new(k, b, m);
        k
    }

    /// The handle's motion at each tone now (m, amplitude over the axes).
    pub fn handle_motion_at_tones(&self) -> [f64; 2] {
        [self.position.amplitude(0), self.position.amplitude(1)]
    }

    /// The stiffness estimate K̂ (N/m; NaN before the first memory).
    pub fn stiffness(&self) -> f64 {
        self.theta[0]
    }
}

/// Notches at the dither tones on the translation and linear velocity the
/// master sends: the slave is not driven by the dither (what the handle
/// does at the tones is for the estimate, not for the slave). Each axis
/// runs the two notches in series on the signal less its value at the
/// last re-index, so an index step does not ring.
#[derive(Clone, Copy, Debug)]
pub struct CommandNotch {
    position: [[DirectForm2Transposed<f64>; 2]; 3],
    velocity: [[DirectForm2Transposed<f64>; 2]; 3],
    rotation: [[DirectForm2Transposed<f64>; 2]; 3],
    angular: [[DirectForm2Transposed<f64>; 2]; 3],
    /// The two notches at rest, what a reset starts every axis from.
    pristine: [DirectForm2Transposed<f64>; 2],
    origin: Option<(Vector3<f64>, Rotation3<f64>)>,
    /// The last rotation vector, to keep it continuous past a half turn.
    last_rho: Vector3<f64>,
}

/// The notches' quality factor: −3 dB over f/Q around each tone
/// (0.45 Hz wide at 0.9 Hz), settling in about Q/(π f) (0.7 s).
pub const NOTCH_Q: f64 = 2.0;

impl CommandNotch {
    pub fn new(hz: &[f64; 2], period: f64) -> Self {
        let fs = (1.0 / period).hz();
        let make = |f: f64| {
            DirectForm2Transposed::<f64>::new(
                Coefficients::<f64>::from_params(Type::Notch, fs, f.hz(), NOTCH_Q)
                    .expect("tones checked by AdaptiveConfig::validate"),
            )
        };
        let pair = [make(hz[0]), make(hz[1])];
        Self {
            position: [pair; 3],
            velocity: [pair; 3],
            rotation: [pair; 3],
            angular: [pair; 3],
            pristine: pair,
            origin: None,
            last_rho: Vector3::zeros(),
        }
    }

    /// Starts again at the next sample (a re-index: the target jumped).
    pub fn reset(&mut self) {
        self.position = [self.pristine; 3];
        self.velocity = [self.pristine; 3];
        self.rotation = [self.pristine; 3];
        self.angular = [self.pristine; 3];
        self.origin = None;
        self.last_rho = Vector3::zeros();
    }

    /// Filters the pose and twist in place: the translation and the
    /// rotation (as the rotation vector from the first pose: the hand's
    /// dither turns the handle too) and both velocities, axis by axis.
    pub fn run(&mut self, pose: &mut IsometryMatrix3<f64>, twist: &mut Twist) {
        let (x0, r0) = *self
            .origin
            .get_or_insert((pose.translation.vector, pose.rotation));
        let x = &mut pose.translation.vector;
        // From the first pose, by the quaternion (the matrix's own axis is
        // lost near a half turn).
        let mut rho =
            nalgebra::UnitQuaternion::from_rotation_matrix(&(r0.inverse() * pose.rotation))
                .scaled_axis();
        // The same rotation is ρ̂ (|ρ| + 2πk) for every integer k: the one
        // nearest the last keeps the filtered signal continuous past a
        // half turn.
        // (At a whole turn ρ is 0 and any axis will do: the last one's.)
        let angle = rho.norm();
        let axis = if angle > 1e-9 {
            rho / angle
        } else {
            self.last_rho.normalize()
        };
        if axis.iter().all(|a| a.is_finite()) {
            let k = ((axis.dot(&self.last_rho) - angle) / std::f64::consts::TAU).round();
            rho = axis * (angle + std::f64::consts::TAU * k);
        }
        self.last_rho = rho;
        for axis in 0..3 {
            notch(&mut self.position[axis], &mut x[axis], x0[axis]);
            notch(&mut self.velocity[axis], &mut twist.linear[axis], 0.0);
            notch(&mut self.rotation[axis], &mut rho[axis], 0.0);
            notch(&mut self.angular[axis], &mut twist.angular[axis], 0.0);
        }
        pose.rotation = r0 * Rotation3::new(rho);
    }
}

/// One axis through its two notches, about `offset`.
fn notch(pair: &mut [DirectForm2Transposed<f64>; 2], value: &mut f64, offset: f64) {
    let [a, b] = pair;
    *value = offset + b.run(a.run(*value - offset));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand that is exactly the model: F = −K x − B ẋ − M ẍ about a slowly
    /// moving rest point, the handle moved by two tones; the estimate lands
    /// on K within 2 % after 6 s, and follows a step in K to 7 % in 6 s.
    #[test]
    fn recovers_a_mass_spring_damper_and_follows_a_step() {
        let h = 0.001;
        let config = AdaptiveConfig {
            mode: AdaptiveMode::Estimate,
            ..Default::default()
        };
        let mut est = HandEstimator::new(config, h);
        let (b, m) = (15.0, 0.3);
        let mut k_at_end = Vec::new();
        for (phase, k) in [300.0, 700.0].into_iter().enumerate() {
            for i in 0..6000 {
                let t = (phase * 6000 + i) as f64 * h;
                let w = [
                    2.0 * std::f64::consts::PI * 0.9,
                    2.0 * std::f64::consts::PI * 2.1,
                ];
                let drift = 0.02 * (0.2 * t).sin();
                let x =
                    Vector3::repeat(drift + 0.002 * (w[0] * t).sin() + 0.001 * (w[1] * t).cos());
                let v = Vector3::repeat(
                    0.004 * (0.2 * t).cos() + 0.002 * w[0] * (w[0] * t).cos()
                        - 0.001 * w[1] * (w[1] * t).sin(),
                );
                let a = Vector3::repeat(
                    -0.02 * 0.04 * (0.2 * t).sin()
                        - 0.002 * w[0] * w[0] * (w[0] * t).sin()
                        - 0.001 * w[1] * w[1] * (w[1] * t).cos(),
                );
                let rest = Vector3::repeat(0.03 * (0.1 * t).sin());
                let f = -(x - rest) * k - v * b - a * m;
                est.update(&x, &f);
            }
            k_at_end.push(est.stiffness());
        }
        println!("estimates at the phases' ends: {k_at_end:?}");
        assert!((k_at_end[0] - 300.0).abs() < 6.0, "{k_at_end:?}");
        // 6 s after the step, 3 memories: e⁻³ = 5 % of it left.
        assert!((k_at_end[1] - 700.0).abs() < 0.07 * 700.0, "{k_at_end:?}");
    }
}
#[cfg(test)]
mod notch_tests {
    use super::*;

    /// The command's notches at 1 kHz: each tone on a 0.5 m offset and on
    /// a turn of 0.05 rad about a tilted axis from a rotated pose is gone to
    /// 0.1 % after 10 s (position, rotation, both velocities), motion at
    /// 0.2 Hz (the operator's) passes at ≥ 95 % of its amplitude, and a
    /// step lands where it was sent.
    #[test]
    fn the_notches_take_the_tones_and_pass_the_operators_motion() {
        use nalgebra::{Translation3, Unit};
        let tau = std::f64::consts::TAU;
        let base = Rotation3::from_euler_angles(0.4, -0.3, 1.2);
        let axis = Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
        let amplitude_out = |hz: f64| {
            let mut n = CommandNotch::new(&[0.9, 2.1], 0.001);
            let mut peak: f64 = 0.0;
            for i in 0..20000 {
                let t = i as f64 * 0.001;
                let (s, c) = (tau * hz * t).sin_cos();
                let turn = Rotation3::from_axis_angle(&axis, 0.05 * s);
                let mut pose = IsometryMatrix3::from_parts(
                    Translation3::from(Vector3::repeat(0.5 + 0.005 * s)),
                    base * turn,
                );
                let mut twist = Twist {
                    linear: Vector3::repeat(0.005 * tau * hz * c),
                    angular: base * axis.into_inner() * (0.05 * tau * hz * c),
                };
                n.run(&mut pose, &mut twist);
                if i >= 10000 {
                    let turned = (base.inverse() * pose.rotation).angle();
                    peak = peak
                        .max((pose.translation.vector[1] - 0.5).abs() / 0.005)
                        .max(twist.linear[2].abs() / (0.005 * tau * hz))
                        .max(turned / 0.05)
                        .max(twist.angular.norm() / (0.05 * tau * hz));
                }
            }
            peak
        };
        for hz in [0.9, 2.1] {
            let out = amplitude_out(hz);
            assert!(out < 1e-3, "{hz} Hz passes at {out}");
        }
        let slow = amplitude_out(0.2);
        assert!(slow > 0.95, "0.2 Hz passes at {slow}");
        // The handle turned slowly through two whole turns: the notched
        // rotation follows it (no jump at the half turns).
        let mut n = CommandNotch::new(&[0.9, 2.1], 0.001);
        let mut worst: f64 = 0.0;
        for i in 0..40000 {
            let angle = 2.0 * tau * i as f64 / 40000.0;
            let sent = base * Rotation3::from_axis_angle(&axis, angle);
            let mut pose = IsometryMatrix3::from_parts(Translation3::identity(), sent);
            n.run(&mut pose, &mut Twist::default());
            if i > 2000 {
                worst = worst.max((sent.inverse() * pose.rotation).angle());
            }
        }
        // (A ramp through two notches lags by its rate × Σ 1/(Q ω₀):
        // 0.31 rad/s × 0.126 s = 0.04 rad.)
        assert!(worst < 0.05, "the turn left by {worst} rad");
        let mut n = CommandNotch::new(&[0.9, 2.1], 0.001);
        let mut pose = IsometryMatrix3::identity();
        for i in 0..10000 {
            pose = IsometryMatrix3::translation(0.0, 0.0, if i < 10 { 0.0 } else { 0.01 });
            n.run(&mut pose, &mut Twist::default());
        }
        let x = pose.translation.vector;
        assert!((x[2] - 0.01).abs() < 1e-6, "the step landed at {}", x[2]);
    }
}
