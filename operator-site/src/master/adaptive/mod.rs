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
//!
//! The slave is not driven by the dither: with `notch` (the default) the
//! pose and twist the master sends are notched at the tones
//! ([`CommandNotch`]), and the slave's own motion at the tones is measured
//! from its states ([`AdaptiveState::slave_tones`], the summary's
//! `slave_motion_at_tones_mm`). The dither is a force source at the
//! handle: its work ∫ f_dᵀ ẋ_m dt is booked ([`AdaptiveState::dither_work`]),
//! so "L + tank − dither work never grows" is the energy statement a run
//! can check. The dither runs only while a hand holds the handle: when the
//! hand's force, once felt, stays under `release_force` for
//! [`RELEASE_TIME`], the dither fades out over that time and the estimate
//! and schedule hold, until the force exceeds twice `release_force` (the
//! hand pushes or moves the handle again). A dither on a free handle
//! estimates nothing and swings the handle on the coupling alone.

mod estimator;
mod phases;
mod schedule;

pub use estimator::{CommandNotch, HandEstimator, ToneLockIn, NOTCH_Q};
pub use phases::{AdaptivePhase, AdaptiveSummary, PhaseLog};
pub use schedule::GainScheduler;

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
    /// Notch the dither tones out of the pose and twist sent to the slave [true].
    pub notch: bool,
    /// Below this hand force (N) for [`RELEASE_TIME`] the hand has let go
    /// [0.02]: above the F/T sensor's noise, below a held hand's force.
    pub release_force: f64,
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
            notch: true,
            release_force: 0.02,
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
        if !(self.release_force.is_finite() && self.release_force > 0.0) {
            return bad("release_force", self.release_force, "must be > 0 N");
        }
        Ok(())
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
    /// The notches on the command, and the re-index they last started from.
    pub notch: Option<CommandNotch>,
    pub notch_index: u64,
    /// The slave's task position at the tones (from its states).
    pub slave_tones: ToneLockIn,
    /// Work the dither did on the handle, ∫ f_dᵀ ẋ_m dt (J).
    pub dither_work: f64,
    /// The dither force applied this tick (N, base frame).
    applied_dither: Vector3<f64>,
    /// The hand holds the handle (module doc); its force has shown (above
    /// twice `release_force`) since it last counted as gone, so a still
    /// hand at the start is not a release; how long the force has been
    /// under `release_force` (s); the dither's share now (0–1, fading).
    pub hand_on: bool,
    felt: bool,
    quiet_for: f64,
    dither_share: f64,
}

/// How long the hand's force stays under `release_force` before the hand
/// counts as gone, and how long the dither takes to fade (s). A held
/// hand's force stayed under 0.02 N for at most 3 ms in the adaptive
/// scenario's 40 s (an anisotropic hand; 0 ms for the others).
pub const RELEASE_TIME: f64 = 0.02;

/// The handle this tick (master base frame): position, velocity, and the
/// hand's force on it.
#[derive(Clone, Copy, Debug)]
pub struct HandleNow {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub force: Vector3<f64>,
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
            notch: config
                .notch
                .then(|| CommandNotch::new(&config.dither_hz, period)),
            notch_index: 0,
            slave_tones: ToneLockIn::new(config.band_hz, period),
            dither_work: 0.0,
            applied_dither: Vector3::zeros(),
            hand_on: true,
            felt: false,
            quiet_for: 0.0,
            dither_share: 1.0,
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

    /// One tick at `now` with the `handle` (its position, velocity and the
    /// hand's force on it, base frame): the dither's work over the last
    /// period booked, the estimate updated; in `apply`
    /// mode (and `accepts`: the remote takes requests) the schedule stepped,
    /// paid from the coupling's dissipation. Returns the dither force to add
    /// at the handle (translational, base frame) and the request for the
    /// command (None before the first).
    pub fn tick(
        &mut self,
        config: &AdaptiveConfig,
        period: f64,
        now: f64,
        handle: &HandleNow,
        coupling: &CouplingNow,
        accepts: bool,
    ) -> (Vector3<f64>, Option<teleop_link::messages::GainRequest>) {
        self.dither_work += period * self.applied_dither.dot(&handle.velocity); // ∫ f_dᵀ ẋ_m dt
        let f = handle.force.norm();
        self.quiet_for = if f < config.release_force && self.felt {
            self.quiet_for + period
        } else {
            0.0
        };
        if self.quiet_for >= RELEASE_TIME {
            (self.hand_on, self.felt) = (false, false);
        } else if f > 2.0 * config.release_force {
            (self.hand_on, self.felt) = (true, true);
        }
        let fade = period / RELEASE_TIME;
        self.dither_share = if self.hand_on {
            (self.dither_share + fade).min(1.0)
        } else {
            (self.dither_share - fade).max(0.0)
        };
        // Without a hand nothing is learnt and nothing is asked: the
        // estimate and the schedule hold where the hand left them.
        let estimate = if self.hand_on {
            self.estimator.update(&handle.position, &handle.force)
        } else {
            self.estimator.advance();
            self.estimator.stiffness()
        };
        let f_d = self.estimator.dither() * self.dither_share;
        self.applied_dither = f_d;
        if config.mode == AdaptiveMode::Apply && accepts && self.hand_on {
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

    /// The slave's task position `x` heard this tick into its lock-in at the tones.
    pub fn hear_slave(&mut self, x: &Vector3<f64>) {
        let blend = self.estimator.period() / self.estimator.config.memory;
        let hz = self.estimator.config.dither_hz;
        self.slave_tones
            .update(x, self.estimator.time(), &hz, blend);
    }

    /// The slave's motion at each tone now (m, amplitude over the axes).
    pub fn slave_motion_at_tones(&self) -> [f64; 2] {
        [self.slave_tones.amplitude(0), self.slave_tones.amplitude(1)]
    }

    /// Notches the command's pose and twist at the tones
    /// (with `notch`), starting again after the map's re-index `index`.
    pub fn notch_command(
        &mut self,
        index: u64,
        command: &mut teleop_link::messages::MasterCommand,
    ) {
        let Some(n) = self.notch.as_mut() else {
            return;
        };
        if index != self.notch_index {
            n.reset();
            self.notch_index = index;
        }
        n.run(&mut command.pose, &mut command.twist);
    }
}
