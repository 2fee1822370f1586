//! Wrist force/torque sensor: the wrench between flange and tool.
//!
//! The sensor sees what the tool (every link distal to the sensor frame)
//! exerts on it. From the tool's Newton–Euler equation in base coordinates,
//! with I_t the tool's spatial inertia, V and A the last body's velocity and
//! acceleration as the ABA leaves them (A includes the fictitious upward
//! acceleration that stands for gravity, so I_t A carries the tool's weight):
//! ```text
//! W_sensor = W_env − (I_t A + V ×* I_t V)
//! ```
//! reported in the sensor frame, moment about the sensor origin, plus a
//! constant bias and Gaussian noise, through an optional first-order low-pass
//! y ← y + α (x − y), α = dt / (dt + 1/(2π f_c)).

use nalgebra::{IsometryMatrix3, Vector6};
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use teleop_core::spatial::{Force, Inertia, Motion};
use teleop_core::Invalid;
use teleop_core::{Model, Wrench};

/// Sensor settings (units SI).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FtSensorSettings {
    /// URDF link of the measurement frame; default "slave_ft_sensor".
    pub frame: String,
    /// Constant bias [f (N); τ (N·m)] in the sensor frame; default 0.
    pub bias: [f64; 6],
    /// Standard deviation of white noise per sample [N ×3, N·m ×3]; default 0.
    pub noise_std: [f64; 6],
    /// Low-pass cutoff (Hz); 0 turns the filter off; default 0.
    pub cutoff_hz: f64,
}

impl Default for FtSensorSettings {
    fn default() -> Self {
        Self {
            frame: "slave_ft_sensor".into(),
            bias: [0.0; 6],
            noise_std: [0.0; 6],
            cutoff_hz: 0.0,
        }
    }
}

/// A simulated wrist F/T sensor bound to one model.
#[derive(Clone, Debug)]
pub struct FtSensor {
    pub settings: FtSensorSettings,
    /// Index of the sensor frame in `model.frames`.
    pub frame: usize,
    /// Placement of the sensor frame in the last body.
    pub body_from_sensor: IsometryMatrix3<f64>,
    /// Inertia of the links distal to the sensor, in the last body's frame.
    pub distal_inertia: Inertia,
    filtered: Vector6<f64>,
    initialised: bool,
}

impl FtSensor {
    /// Binds the sensor to `model`; the frame must be on the chain after the last joint.
    pub fn new(model: &Model, settings: FtSensorSettings) -> Result<Self, Invalid> {
        let frame = model.frame_index(&settings.frame).ok_or_else(|| {
            Invalid::new(
                "sensor.frame",
                format!("`{}`", settings.frame),
                "must be a link of the model",
            )
        })?;
        let last = model.nv() - 1;
        let f = &model.frames[frame];
        if f.body != Some(last) || !f.on_chain {
            return Err(Invalid::new(
                "sensor.frame",
                format!("`{}`", settings.frame),
                "must be on the chain after the last joint",
            ));
        }
        let mut distal = Inertia::ZERO;
        for g in &model.frames[frame + 1..] {
            if g.on_chain && g.body == Some(last) {
                let x = g.body_from_frame;
                distal.add_assign(
                    &g.inertia
                        .transformed(x.rotation.matrix(), &x.translation.vector),
                );
            }
        }
        Ok(Self {
            body_from_sensor: f.body_from_frame,
            frame,
            distal_inertia: distal,
            filtered: Vector6::zeros(),
            initialised: false,
            settings,
        })
    }

    /// The noiseless wrench on the sensor, in the sensor frame.
    pub fn ideal(
        &self,
        base_from_body: &IsometryMatrix3<f64>,
        velocity: &Motion,
        acceleration: &Motion,
        env_at_origin: &Force,
    ) -> Wrench {
        let inertia = self.distal_inertia.transformed(
            base_from_body.rotation.matrix(),
            &base_from_body.translation.vector,
        );
        let mut f = inertia.mul_motion(acceleration);
        f.add_assign(&velocity.cross_force(&inertia.mul_motion(velocity)));
        let w = env_at_origin.add(&Force {
            angular: -f.angular,
            linear: -f.linear,
        });
        let base_from_sensor = base_from_body * self.body_from_sensor;
        let s = base_from_sensor.translation.vector;
        let torque_about_sensor = w.angular - s.cross(&w.linear);
        let r_inv = base_from_sensor.rotation.inverse();
        Wrench::new(r_inv * w.linear, r_inv * torque_about_sensor)
    }

    /// Advances the sensor by one sample of length `dt` and returns the reading.
    pub fn sample(&mut self, ideal: &Wrench, dt: f64, rng: &mut StdRng) -> Wrench {
        let mut x = ideal.to_vector();
        for i in 0..6 {
            x[i] += self.settings.bias[i];
            let s = self.settings.noise_std[i];
            if s > 0.0 {
                x[i] += Normal::new(0.0, s).map(|n| n.sample(rng)).unwrap_or(0.0);
            }
        }
        if self.settings.cutoff_hz > 0.0 && self.initialised {
            let tau = 1.0 / (2.0 * std::f64::consts::PI * self.settings.cutoff_hz);
            let alpha = dt / (dt + tau);
            self.filtered += (x - self.filtered) * alpha;
        } else {
            self.filtered = x;
            self.initialised = true;
        }
        Wrench::from_vector(&self.filtered)
    }

    /// Validates the settings' numbers.
    pub fn validate(settings: &FtSensorSettings) -> Result<(), Invalid> {
        if !settings.bias.iter().all(|b| b.is_finite()) {
            return Err(Invalid::new(
                "sensor.bias",
                format!("{:?}", settings.bias),
                "must be finite",
            ));
        }
        if !settings
            .noise_std
            .iter()
            .all(|s| s.is_finite() && *s >= 0.0)
        {
            return Err(Invalid::new(
                "sensor.noise_std",
                format!("{:?}", settings.noise_std),
                "must be finite and ≥ 0",
            ));
        }
        if !(settings.cutoff_hz.is_finite() && settings.cutoff_hz >= 0.0) {
            return Err(Invalid::new(
                "sensor.cutoff_hz",
                settings.cutoff_hz,
                "must be finite and ≥ 0 (0: no filter)",
            ));
        }
        Ok(())
    }
}
