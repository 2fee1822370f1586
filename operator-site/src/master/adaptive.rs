//! Adaptive impedance (report §3.3), an option the report deemed infeasible:
//! estimate the operator's hand stiffness online at the master handle and,
//! in `apply` mode, give the slave that stiffness.
//!
//! ```text
//! dither       f_d = a Σ_k sin(2π f_k t + φ_k,axis)  added at the handle (J_mᵀ f_d)
//! hand model   F_h = −K x̃ − B ẋ̃ − M ẍ̃       (F_h the hand's force on the handle)
//! ```
//! x̃ and F_h band-passed alike (second-order Butterworth high- and
//! low-pass, `adaptive.band_hz`: the band removes the bulk of the operator's
//! slow motion and push), then a lock-in at each tone: the complex
//! amplitudes of x̃ and F_h there, averaged with exponential forgetting over
//! `memory` (least squares in the frequency domain, shared by the three
//! translational axes; [`HandEstimator::update`]). Two tones give K and M
//! apart: the mass term keeps K the hand's static stiffness although the
//! dither runs at 1–2 Hz, where the hand's own mass already shows (its
//! stiffness seen at 2 Hz is 20 % below the static one for the simulated
//! hand).
//!
//! Apply (every `update_period`): the slave's translational task stiffness
//! K_s moves toward clamp(K̂, min, max) by at most `rate` × period (min and
//! rate also within the bounds the remote told at session start); its
//! damping keeps the slave's damping ratio (D_s = D₀ √(K_s/K₀), M_d fixed);
//! the request goes to the remote in every command (a new epoch per
//! change), and K_pm = α s² K_s and K_vm = α s² D_s are set on the master
//! when the remote's states echo the epoch (eq. 3.15 with the gains the
//! slave runs; `node::AdaptiveState`). A rise of K_pm raises the coupling potential ½ e_mᵀ K_pm e_m
//! of eq. 3.12's L by ½ ΔK |e_m|²: it is paid from an energy tank filled by
//! what the coupling's damper dissipates (ė_mᵀ K_vm ė_m, up to
//! `tank_capacity`), and cut to what the tank holds, so L + tank never grows
//! from a gain change. Lowering costs nothing. Allocation-free after start.

use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type, Q_BUTTERWORTH_F64};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// What the adaptive layer does.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum AdaptiveMode {
    /// Nothing (no dither, no estimate).
    #[default]
    Off,
    /// Dither and estimate the hand's stiffness; the slave's gains stay.
    Estimate,
    /// Estimate and give the slave that stiffness (bounded, rate-limited, paid from the tank).
    Apply,
}

impl AdaptiveMode {
    pub fn name(self) -> &'static str {
        match self {
            AdaptiveMode::Off => "off",
            AdaptiveMode::Estimate => "estimate",
            AdaptiveMode::Apply => "apply",
        }
    }
}

/// `[adaptive]` of the operator's configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveConfig {
    /// off | estimate | apply [off].
    pub mode: AdaptiveMode,
    /// Dither amplitude per tone and axis (N) [0.6].
    pub dither_force: f64,
    /// Dither tones (Hz) [0.9, 2.1].
    pub dither_hz: [f64; 2],
    /// Band of the estimator's filters (Hz) [0.4, 8].
    pub band_hz: [f64; 2],
    /// Time constant of the lock-in's forgetting (s) [2]: several periods
    /// of the slowest dither tone.
    pub memory: f64,
    /// Bounds on the slave stiffness set from the estimate (N/m) [50, the slave's own].
    pub min_stiffness: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_stiffness: Option<f64>,
    /// Largest change of the slave's stiffness (N/m per s) [400].
    pub rate: f64,
    /// Period of the gain updates (s) [0.05].
    pub update_period: f64,
    /// Energy tank that pays stiffness increases (J) [0.2].
    pub tank_capacity: f64,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            mode: AdaptiveMode::Off,
            dither_force: 0.6,
            dither_hz: [0.9, 2.1],
            band_hz: [0.4, 8.0],
            memory: 2.0,
            min_stiffness: 50.0,
            max_stiffness: None,
            rate: 400.0,
            update_period: 0.05,
            tank_capacity: 0.2,
        }
    }
}

impl AdaptiveConfig {
    /// Checks every value, naming the field and its range.
    pub fn validate(&self, period: f64) -> Result<(), teleop_core::Invalid> {
        let bad = |field: &str, v: f64, range: &str| {
            Err(teleop_core::Invalid::new(
                format!("adaptive.{field}"),
                format!("{v}"),
                range.to_string(),
            ))
        };
        let nyquist = 0.5 / period;
        if !(self.dither_force.is_finite() && (0.0..=10.0).contains(&self.dither_force)) {
            return bad("dither_force", self.dither_force, "must be in [0, 10] N");
        }
        for f in self.dither_hz {
            if !(f > self.band_hz[0] && f < self.band_hz[1]) {
                return bad("dither_hz", f, "must lie inside adaptive.band_hz");
            }
        }
        if !(self.band_hz[0] > 0.0
            && self.band_hz[0] < self.band_hz[1]
            && self.band_hz[1] < nyquist)
        {
            return bad(
                "band_hz",
                self.band_hz[1],
                "must be 0 < low < high < half the control rate",
            );
        }
        if !(self.memory.is_finite() && self.memory > 10.0 * period) {
            return bad("memory", self.memory, "must exceed 10 control periods (s)");
        }
        if !(self.min_stiffness.is_finite() && self.min_stiffness > 0.0) {
            return bad("min_stiffness", self.min_stiffness, "must be > 0 N/m");
        }
        if let Some(m) = self.max_stiffness {
            if !(m.is_finite() && m >= self.min_stiffness) {
                return bad("max_stiffness", m, "must be ≥ adaptive.min_stiffness");
            }
        }
        if !(self.rate.is_finite() && self.rate > 0.0) {
            return bad("rate", self.rate, "must be > 0 N/m per s");
        }
        if !(self.update_period.is_finite() && self.update_period >= period) {
            return bad(
                "update_period",
                self.update_period,
                "must be ≥ one control period",
            );
        }
        if !(self.tank_capacity.is_finite() && self.tank_capacity >= 0.0) {
            return bad("tank_capacity", self.tank_capacity, "must be ≥ 0 J");
        }
        Ok(())
    }
}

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

/// The hand's estimated impedance and the adaptive layer's state.
#[derive(Clone, Debug)]
pub struct HandEstimator {
    pub config: AdaptiveConfig,
    period: f64,
    /// θ = (K, B, M): stiffness (N/m), damping (N·s/m), mass (kg).
    pub theta: Vector3<f64>,
    /// Band-pass of the handle position and of the hand's force, per axis.
    filters: [[BandPass; 2]; 3],
    /// Lock-in amplitudes at each tone, per axis: position X and force F
    /// (complex, as (re, im)), exponentially averaged over `memory`.
    position: [[(f64, f64); 3]; 2],
    force: [[(f64, f64); 3]; 2],
    /// The first sample, taken off every later one: the filters start at
    /// rest instead of ringing from a step of the handle's whole position.
    origin: Option<(Vector3<f64>, Vector3<f64>)>,
    time: f64,
    /// Ticks the estimator has seen.
    pub samples: u64,
}

impl HandEstimator {
    pub fn new(config: AdaptiveConfig, period: f64) -> Self {
        let bp = BandPass::new(config.band_hz, period);
        Self {
            config,
            period,
            theta: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
            filters: [[bp; 2]; 3],
            position: [[(0.0, 0.0); 3]; 2],
            force: [[(0.0, 0.0); 3]; 2],
            origin: None,
            time: 0.0,
            samples: 0,
        }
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
    /// Lock-in at each dither tone ω_k: X_k = ⟨x̃ e^{−jω_k t}⟩, F_k = ⟨F̃ e^{−jω_k t}⟩
    /// (x̃, F̃ band-passed, ⟨·⟩ an exponential average over `memory`), the
    /// hand's impedance there Z_k = Σ F_k X̄_k / Σ |X_k|² over the axes, and
    /// from F = −(K − M ω²) x − j ω B x at the two tones:
    /// M = (Re Z₂ − Re Z₁)/(ω₂² − ω₁²), K = −Re Z₁ + M ω₁², B = −Im Z/ω.
    /// Only what moves at the tones enters: the operator's own motion and
    /// push, slow and uncorrelated with the dither, average out (a
    /// broadband least-squares fit let the slow part of the motion soak up
    /// the slow part of the push and missed K by half).
    pub fn update(&mut self, x: &Vector3<f64>, force: &Vector3<f64>) -> f64 {
        self.time += self.period;
        if self.config.mode == AdaptiveMode::Off {
            return self.theta[0];
        }
        let tau = 2.0 * std::f64::consts::PI;
        let blend = self.period / self.config.memory;
        let (x0, f0) = *self.origin.get_or_insert((*x, *force));
        for axis in 0..3 {
            let [fx, ff] = &mut self.filters[axis];
            let xf = fx.run(x[axis] - x0[axis]);
            let f = ff.run(force[axis] - f0[axis]);
            for (k, hz) in self.config.dither_hz.iter().enumerate() {
                let (c, s) = ((tau * hz * self.time).cos(), -(tau * hz * self.time).sin());
                let p = &mut self.position[k][axis];
                p.0 += blend * (xf * c - p.0);
                p.1 += blend * (xf * s - p.1);
                let q = &mut self.force[k][axis];
                q.0 += blend * (f * c - q.0);
                q.1 += blend * (f * s - q.1);
            }
        }
        self.samples += 1;
        if (self.samples as f64) * self.period < self.config.memory {
            return self.theta[0];
        }
        let mut z = [(0.0, 0.0); 2];
        for (k, zk) in z.iter_mut().enumerate() {
            let (mut re, mut im, mut norm) = (0.0, 0.0, 0.0);
            for axis in 0..3 {
                let (xr, xi) = self.position[k][axis];
                let (fr, fi) = self.force[k][axis];
                re += fr * xr + fi * xi; // F X̄
                im += fi * xr - fr * xi;
                norm += xr * xr + xi * xi;
            }
            *zk = (re / norm, im / norm);
        }
        let w = self.config.dither_hz.map(|f| tau * f);
        let m = (z[1].0 - z[0].0) / (w[1] * w[1] - w[0] * w[0]); // −Re Z = K − M ω²
        let k = -z[0].0 + m * w[0] * w[0];
        let b = -0.5 * (z[0].1 / w[0] + z[1].1 / w[1]);
        self.theta = Vector3::new(k, b, m);
        k
    }

    /// The stiffness estimate K̂ (N/m; NaN before the first memory).
    pub fn stiffness(&self) -> f64 {
        self.theta[0]
    }
}

/// The slave gains the adaptive layer asks for, and the tank that pays rises.
#[derive(Clone, Debug)]
pub struct GainScheduler {
    /// The slave's gains at session start (task axes, the remote's info).
    pub base_stiffness: [f64; 6],
    pub base_damping: [f64; 6],
    /// The translational stiffness asked for now (N/m).
    pub stiffness: f64,
    /// Energy in the tank (J), and what rises have drawn from it in total.
    pub tank: f64,
    pub paid: f64,
    /// Rises cut short because the tank could not pay all of them.
    pub cut_rises: u64,
    /// Epoch of the request in force (0: none sent yet).
    pub epoch: u32,
    /// The remote's bounds (its session-start answer): the lowest stiffness
    /// (N/m) and the fastest change (N/m per s) it takes.
    pub floor: f64,
    pub max_rate: f64,
    since_update: f64,
}

impl GainScheduler {
    pub fn new(base_stiffness: [f64; 6], base_damping: [f64; 6]) -> Self {
        Self {
            base_stiffness,
            base_damping,
            stiffness: base_stiffness[0],
            tank: 0.0,
            paid: 0.0,
            cut_rises: 0,
            epoch: 0,
            floor: 0.0,
            max_rate: f64::INFINITY,
            since_update: 0.0,
        }
    }

    /// Keeps the requests inside what the remote said it takes: stiffness
    /// down to `min_fraction` of its own, changes at most `max_rate` of its
    /// own per second (the damping follows the slave's own damping ratio,
    /// so its ζ floor holds whenever the slave's own gains meet it).
    pub fn bounded_by(mut self, bounds: &teleop_link::messages::GainBounds) -> Self {
        self.floor = bounds.min_fraction * self.base_stiffness[0];
        self.max_rate = bounds.max_rate * self.base_stiffness[0];
        self
    }

    /// The requested slave gains (task axes): translational stiffness as
    /// scheduled, damping at the slave's own damping ratio, rotation as it was.
    pub fn gains(&self) -> ([f64; 6], [f64; 6]) {
        self.gains_at(self.stiffness)
    }

    /// The slave gains for a translational `stiffness` (N/m), as [`GainScheduler::gains`].
    pub fn gains_at(&self, stiffness: f64) -> ([f64; 6], [f64; 6]) {
        let mut k = self.base_stiffness;
        let mut d = self.base_damping;
        for i in 0..3 {
            k[i] = stiffness;
            d[i] = self.base_damping[i] * (stiffness / self.base_stiffness[i]).sqrt();
        }
        (k, d)
    }

    /// Starts the schedule again from what the remote has (`stiffness`,
    /// N/m): after a refusal, or a hold that put the slave back on its own
    /// gains. The next change is a new epoch.
    pub fn rebase(&mut self, stiffness: f64) {
        self.stiffness = stiffness;
        self.since_update = 0.0;
    }

    /// One tick: fill the tank with the coupling damper's dissipation
    /// (`dissipated_power`, W), and every `update_period` move the stiffness
    /// toward `estimate`. `rise_cost_per_n_per_m` is ½ α s² |e_m|², the
    /// potential one N/m more of slave stiffness adds. True when the gains
    /// changed (a new epoch).
    pub fn step(
        &mut self,
        config: &AdaptiveConfig,
        period: f64,
        estimate: f64,
        dissipated_power: f64,
        rise_cost_per_n_per_m: f64,
    ) -> bool {
        self.tank = (self.tank + period * dissipated_power.max(0.0)).min(config.tank_capacity);
        self.since_update += period;
        if self.since_update + 1e-12 < config.update_period || !estimate.is_finite() {
            return false;
        }
        let dt = self.since_update;
        self.since_update = 0.0;
        let max = config
            .max_stiffness
            .unwrap_or(self.base_stiffness[0])
            .min(self.base_stiffness[0]);
        let min = config.min_stiffness.max(self.floor).min(max);
        let target = estimate.clamp(min, max);
        let rate = config.rate.min(self.max_rate);
        let step = (target - self.stiffness).clamp(-rate * dt, rate * dt);
        let mut next = self.stiffness + step;
        if step > 0.0 {
            let cost = step * rise_cost_per_n_per_m;
            if cost > self.tank {
                next = self.stiffness + self.tank / rise_cost_per_n_per_m.max(f64::MIN_POSITIVE);
                self.cut_rises += 1;
            }
            let spent = (next - self.stiffness) * rise_cost_per_n_per_m;
            self.tank -= spent;
            self.paid += spent;
        }
        if (next - self.stiffness).abs() < 1e-9 {
            return false;
        }
        self.stiffness = next;
        self.epoch += 1;
        true
    }
}

/// The adaptive layer of a node: the estimator, the schedule, and what the
/// remote acknowledged.
///
/// The master's coupling follows what the remote *acknowledged*: K_pm =
/// α s² K_s of the epoch its states echo (epoch 0: the slave's own gains),
/// never a request in flight, so eq. 3.15 holds with the gains the slave
/// runs (one network delay after it switched). A request not acknowledged
/// within [`ACK_TIMEOUT`] (plus two round trips), or an echo that falls
/// back (the slave held and returned to its own gains), starts the
/// schedule again from the acknowledged stiffness.
#[derive(Clone, Debug)]
pub struct AdaptiveState {
    pub estimator: HandEstimator,
    pub scheduler: GainScheduler,
    /// The translational stiffness the remote acknowledged (N/m): the
    /// request whose epoch its states echo.
    pub acknowledged: f64,
    /// The epoch the remote echoes (0: its own gains).
    pub acknowledged_epoch: u32,
    /// When the oldest request not yet acknowledged went out (s), if one is out.
    unacknowledged_since: Option<f64>,
    /// Requests that were not acknowledged in time, or reverted by the remote.
    pub fallbacks: u64,
    /// The stiffness of each recent epoch (ring, by epoch), for the echo.
    sent: [f64; 256],
    /// The master has no handle wrench to estimate from (said once).
    pub no_sensor: bool,
}

/// How long a gain request may go unacknowledged beyond two round trips (s).
pub const ACK_TIMEOUT: f64 = 0.1;

/// What the coupling is doing this tick, for the schedule's tank (master frame).
#[derive(Clone, Copy, Debug)]
pub struct CouplingNow {
    /// e = x_s − x_m and ė (the translational part is read).
    pub error: nalgebra::Vector6<f64>,
    pub rate: nalgebra::Vector6<f64>,
    /// K_vm in use (N·s/m ×3, …): its dissipation fills the tank.
    pub damping: [f64; 6],
    /// α of eq. 3.15 and the position scale s.
    pub alpha: f64,
    pub scale: f64,
    /// How long an answer takes: the round trip measured or expected (s).
    pub round_trip: f64,
}

impl AdaptiveState {
    /// The layer for `config` against the slave's gains and the remote's
    /// bounds; None when `adaptive.mode` is off.
    pub fn new(
        config: &AdaptiveConfig,
        period: f64,
        slave_stiffness: &[f64; 6],
        slave_damping: &[f64; 6],
        bounds: &teleop_link::messages::GainBounds,
    ) -> Option<Self> {
        (config.mode != AdaptiveMode::Off).then(|| Self {
            estimator: HandEstimator::new(config.clone(), period),
            scheduler: GainScheduler::new(*slave_stiffness, *slave_damping).bounded_by(bounds),
            acknowledged: slave_stiffness[0],
            acknowledged_epoch: 0,
            unacknowledged_since: None,
            fallbacks: 0,
            sent: [slave_stiffness[0]; 256],
            no_sensor: false,
        })
    }

    /// The epoch the remote echoes: the slave gains the master's coupling
    /// must match now, if they changed (epoch 0: the slave's own). An echo
    /// that falls back starts the schedule again from there. Only an epoch
    /// this layer sent (within its ring) is believed.
    pub fn acknowledge(&mut self, epoch: u32) -> Option<([f64; 6], [f64; 6])> {
        if epoch == self.acknowledged_epoch
            || epoch > self.scheduler.epoch
            || self.scheduler.epoch - epoch >= self.sent.len() as u32
        {
            return None;
        }
        let fell_back = epoch < self.acknowledged_epoch;
        self.acknowledged_epoch = epoch;
        self.acknowledged = if epoch == 0 {
            self.scheduler.base_stiffness[0]
        } else {
            self.sent[epoch as usize % self.sent.len()]
        };
        if epoch == self.scheduler.epoch {
            self.unacknowledged_since = None;
        }
        if fell_back {
            self.scheduler.rebase(self.acknowledged);
            self.unacknowledged_since = None;
            self.fallbacks += 1;
        }
        Some(self.scheduler.gains_at(self.acknowledged))
    }

    /// One tick at `now` with the hand's force on the handle `force` and the
    /// handle's position `x` (base frame): the estimate updated; in `apply`
    /// mode (and `accepts`: the remote takes requests) the schedule stepped,
    /// paid from the coupling's dissipation. Returns the dither force to add
    /// at the handle (translational, base frame) and the request for the
    /// command (None before the first).
    pub fn tick(
        &mut self,
        config: &AdaptiveConfig,
        period: f64,
        now: f64,
        x: &Vector3<f64>,
        force: &Vector3<f64>,
        coupling: &CouplingNow,
        accepts: bool,
    ) -> (Vector3<f64>, Option<teleop_link::messages::GainRequest>) {
        let estimate = self.estimator.update(x, force);
        let f_d = self.estimator.dither();
        if config.mode == AdaptiveMode::Apply && accepts {
            let (e, ed, s) = (&coupling.error, &coupling.rate, coupling.scale);
            // A request the remote did not take in time: start again from
            // what it has (its refusals are counted there, by reason).
            let wait = ACK_TIMEOUT + 2.0 * coupling.round_trip;
            if self.unacknowledged_since.is_some_and(|t| now - t > wait) {
                self.scheduler.rebase(self.acknowledged);
                self.unacknowledged_since = None;
                self.fallbacks += 1;
            }
            // What the coupling's damper dissipates (W) fills the tank; ½ α s² |e|²
            // is the potential one N/m more of slave stiffness adds to L (eq. 3.12).
            let power: f64 = (0..3).map(|i| coupling.damping[i] * ed[i] * ed[i]).sum();
            let rise_cost = 0.5 * coupling.alpha * s * s * (0..3).map(|i| e[i] * e[i]).sum::<f64>();
            if self
                .scheduler
                .step(config, period, estimate, power, rise_cost)
            {
                let (k, _) = self.scheduler.gains();
                self.sent[self.scheduler.epoch as usize % self.sent.len()] = k[0];
                self.unacknowledged_since.get_or_insert(now);
            }
        }
        let request = (self.scheduler.epoch > 0).then(|| {
            let (k, d) = self.scheduler.gains();
            teleop_link::messages::GainRequest {
                epoch: self.scheduler.epoch,
                stiffness: nalgebra::Vector6::from_row_slice(&k),
                damping: nalgebra::Vector6::from_row_slice(&d),
            }
        });
        (f_d, request)
    }
}

/// One phase of an adaptive run (between the hand's impedance changes).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AdaptivePhase {
    pub start_s: f64,
    pub end_s: f64,
    /// The hand's static stiffness at the handle: arm and grip in series (N/m).
    pub true_stiffness_n_per_m: f64,
    /// The mean estimate over the phase's last 40 % (NaN if the run ended before).
    #[serde(deserialize_with = "teleop_core::serde_nan::or_nan")]
    pub estimated_stiffness_n_per_m: f64,
    /// The slave's translational stiffness over the same window (N/m), as
    /// the remote acknowledged it.
    #[serde(deserialize_with = "teleop_core::serde_nan::or_nan")]
    pub slave_stiffness_n_per_m: f64,
}

/// `adaptive` of a run's summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdaptiveSummary {
    pub mode: String,
    pub phases: Vec<AdaptivePhase>,
    /// Energy drawn from the tank by stiffness rises (J), and the rises it cut.
    pub tank_paid_j: f64,
    pub cut_rises: u64,
}

/// Collects the phases of an adaptive run from per-tick records.
#[derive(Clone, Debug)]
pub struct PhaseLog {
    phases: Vec<AdaptivePhase>,
    /// Per phase: Σ estimate, Σ slave stiffness, samples (in its last 40 %).
    sums: Vec<(f64, f64, f64)>,
}

impl PhaseLog {
    /// `phases`: (start, end, true stiffness) of each phase.
    pub fn new(phases: &[(f64, f64, f64)]) -> Self {
        Self {
            phases: phases
                .iter()
                .map(|&(start_s, end_s, k)| AdaptivePhase {
                    start_s,
                    end_s,
                    true_stiffness_n_per_m: k,
                    ..Default::default()
                })
                .collect(),
            sums: vec![(0.0, 0.0, 0.0); phases.len()],
        }
    }

    /// A tick at `t` with the estimate and the slave's acknowledged stiffness.
    pub fn record(&mut self, t: f64, estimate: f64, slave_stiffness: f64) {
        for (p, s) in self.phases.iter_mut().zip(self.sums.iter_mut()) {
            if t >= p.end_s - 0.4 * (p.end_s - p.start_s) && t < p.end_s {
                s.0 += estimate;
                s.1 += slave_stiffness;
                s.2 += 1.0;
            }
        }
    }

    pub fn summary(&self, mode: AdaptiveMode, tank_paid_j: f64, cut_rises: u64) -> AdaptiveSummary {
        let phases = self
            .phases
            .iter()
            .zip(&self.sums)
            .map(|(p, s)| AdaptivePhase {
                estimated_stiffness_n_per_m: s.0 / s.2,
                slave_stiffness_n_per_m: s.1 / s.2,
                ..p.clone()
            })
            .collect();
        AdaptiveSummary {
            mode: mode.name().into(),
            phases,
            tank_paid_j,
            cut_rises,
        }
    }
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
mod scheduler_tests {
    use super::*;

    /// A rise is paid from the tank: with the tank empty and a coupling
    /// error present, the stiffness may fall but not rise; the damper's
    /// dissipation fills the tank and buys exactly that much rise; the tank
    /// never exceeds its capacity and what was paid equals what was drawn.
    #[test]
    fn rises_are_paid_from_the_tank_and_falls_are_free() {
        let config = AdaptiveConfig {
            mode: AdaptiveMode::Apply,
            tank_capacity: 0.01,
            rate: 1e6,
            update_period: 0.001,
            ..Default::default()
        };
        let h = 0.001;
        let mut g = GainScheduler::new([1000.0; 6], [60.0; 6]);
        // Falls: free, immediate (rate unbounded here).
        assert!(g.step(&config, h, 300.0, 0.0, 1e-3));
        assert_eq!(g.stiffness, 300.0);
        assert_eq!(g.paid, 0.0);
        // A rise with an empty tank: refused, counted.
        assert!(!g.step(&config, h, 600.0, 0.0, 1e-3));
        assert_eq!((g.stiffness, g.cut_rises), (300.0, 1));
        // 2 W dissipated for one tick: 2e-3 J in the tank buys 2 N/m at 1e-3 J per N/m.
        g.step(&config, h, 600.0, 2.0, 1e-3);
        assert!((g.stiffness - 302.0).abs() < 1e-9, "{}", g.stiffness);
        assert!(g.tank.abs() < 1e-12 && (g.paid - 2e-3).abs() < 1e-12);
        // The tank is capped.
        for _ in 0..100 {
            g.step(&config, h, 302.0, 1000.0, 1e-3);
        }
        assert!(g.tank <= config.tank_capacity + 1e-15);
        // The damping keeps the slave's ratio: D = D₀ √(K/K₀).
        let (k, d) = g.gains();
        assert!((d[0] - 60.0 * (k[0] / 1000.0).sqrt()).abs() < 1e-9);
        assert_eq!((k[3], d[3]), (1000.0, 60.0));
    }
}
