//! One operator-site control tick: read the master, map it into the task
//! frame, keep the target inside the slave's reach, reflect the slave's
//! wrench, and produce the command for the remote site.
//!
//! Clutch (indexing): while the operator holds the clutch open the command
//! says `engaged = false` (the slave holds still) and the master moves freely
//! under gravity compensation and light damping; on closing, the map is
//! re-indexed on the slave's last pose so nothing jumps.
//!
//! Watchdog: a slave state older than `timeout` (its age taken from its
//! send time on the remote's clock, mapped onto ours by the stream filter)
//! counts as silence: the reflected force ramps to zero over
//! `reflection_ramp`, the coupling gives way to light damping, and the
//! command says `engaged = false`, so the slave holds rather than follow a
//! handle whose operator feels nothing. When states return, the map is
//! re-indexed on the slave's pose before the slave follows again.
//!
//! Remote sessions: the operator follows one remote session, whose gains it
//! checked against eq. 3.15 at session start. States of a new session (a
//! restarted remote) keep the slave disengaged until that session's gains
//! have been fetched and checked again ([`OperatorNode::needs_info`],
//! [`OperatorNode::confirm_remote`]); then the map is re-indexed. A slave
//! that refuses to leave its hold because the target is too far from its
//! tool (`EngageTooFar`) also gets a re-indexed target.
//!
//! Clock: each slave state echoes the last command's send time t₁ and its
//! arrival t₂ at the remote; with the state's own send time t₃ and its
//! arrival t₄ here, the exchange of NTP [Mills, RFC 5905 §8] gives
//! ```text
//! θ = ((t₂ − t₁) + (t₃ − t₄)) / 2     remote clock − operator clock
//! δ = (t₄ − t₁) − (t₃ − t₂)           round trip without the remote's wait
//! ```
//! taken at the smallest δ of each second ([`ClockSync`]).
//!
//! Passivity: the master port of [`teleop_link::passivity`] (in
//! [`ProbeMaster`]). Auto mode turns its controller (and, through the
//! command's flag, the slave's) on when the measured round trip, or the
//! delay this site was told to expect, exceeds the threshold.
//!
//! Boundary: if the mapped target leaves the sphere of the configured
//! centre and radius, the target sent is its projection on the sphere (no
//! wind-up) and the handle feels a spring of `boundary.stiffness` pushing it
//! back.

use std::sync::Arc;

use nalgebra::{DVector, Vector3, Vector6};
use teleop_core::arm_io::{
    ArmIo, ArmReport, HandleState, HapticDevice, JointState, Switches, MAX_FAILURES_IN_A_ROW,
};
use teleop_core::jacobian::jacobian_transpose_times;
use teleop_core::{Model, Twist, Wrench};
use teleop_link::messages::{GainBounds, GainRequest, MasterCommand, SlaveState};
use teleop_link::passivity::{PassivityMode, PortEnergy};
use teleop_link::stream_filter::Arrival;

use crate::adaptive::{AdaptiveMode, GainScheduler, HandEstimator};
use crate::config::{check_coupling, gains_from_alpha, Coupling, OperatorConfig};
use crate::coupling::{in_master_axes, CouplingError};
use crate::mapping::TaskMap;
use crate::master::{MappedSlave, ProbeMaster};

/// Operator inputs besides the arm: clutch and enable switches, the elbow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OperatorInput {
    /// Clutch closed (engaged): the slave follows.
    pub engaged: bool,
    /// Dead-man enable.
    pub enabled: bool,
    /// Operator's elbow position in the master frame, if tracked.
    pub elbow: Option<Vector3<f64>>,
}

impl Default for OperatorInput {
    fn default() -> Self {
        Self {
            engaged: true,
            enabled: true,
            elbow: None,
        }
    }
}

/// The clock offset to the remote and the one-way delays, from the
/// four timestamps of each echoed command (module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ClockSync {
    /// θ: remote clock − operator clock (ms), at the fastest exchange of the last whole second.
    pub remote_offset_ms: Option<f64>,
    /// δ of that exchange (ms).
    pub round_trip_min_ms: Option<f64>,
    /// One-way delays with that θ, mean over the last whole second (ms).
    pub up_delay_ms: Option<f64>,
    pub down_delay_ms: Option<f64>,
    /// Exchanges seen.
    pub exchanges: u64,
    #[serde(skip)]
    second: SyncSecond,
}

/// The exchanges of the second under way.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct SyncSecond {
    /// t₄ of its first exchange (s).
    start: f64,
    /// The fastest exchange's δ and θ (s).
    best_delta: f64,
    best_theta: f64,
    /// Sums of t₂ − t₁ and t₄ − t₃ (s), and how many.
    up: f64,
    down: f64,
    n: u32,
}

impl ClockSync {
    fn exchange(&mut self, t1: f64, t2: f64, t3: f64, t4: f64) {
        let theta = 0.5 * ((t2 - t1) + (t3 - t4)); // offset θ [RFC 5905 §8]
        let delta = (t4 - t1) - (t3 - t2); // round-trip delay δ [RFC 5905 §8]
        self.exchanges += 1;
        let b = &mut self.second;
        if b.n == 0 {
            *b = SyncSecond {
                start: t4,
                best_delta: f64::INFINITY,
                ..Default::default()
            };
        }
        if delta < b.best_delta {
            b.best_delta = delta;
            b.best_theta = theta;
        }
        b.up += t2 - t1;
        b.down += t4 - t3;
        b.n += 1;
        if t4 - b.start >= 1.0 {
            let (th, n) = (b.best_theta, b.n as f64);
            self.remote_offset_ms = Some(1e3 * th);
            self.round_trip_min_ms = Some(1e3 * b.best_delta);
            self.up_delay_ms = Some(1e3 * (b.up / n - th));
            self.down_delay_ms = Some(1e3 * (b.down / n + th));
            self.second = SyncSecond::default();
        }
    }
}

/// What one operator tick gives: the command to send (None: no state from
/// the master, or the master stopped) and, when the arriving state echoed a
/// new command, the round trip it measured.
#[derive(Clone, Copy, Debug)]
pub struct OperatorTick {
    pub command: Option<MasterCommand>,
    pub echo: Option<Echo>,
}

/// One new echo's times (s): the force loop's round trip and where it went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Echo {
    /// From the command's tick to the tick that uses the state answering it
    /// (this site's clock): the age of the force the master renders.
    pub round_trip: f64,
    /// From the command's tick to the state's arrival here.
    pub at_arrival: f64,
    /// How long the state waited here for this tick.
    pub waited_here: f64,
    /// How long the command waited at the remote for its tick (the remote's clock).
    pub waited_remote: f64,
}

/// The operator site's logic, transport-agnostic.
#[derive(Debug)]
pub struct OperatorNode {
    pub config: OperatorConfig,
    pub master: ProbeMaster,
    pub map: TaskMap,
    pub coupling: Coupling,
    /// A slave state older than this is silence (s) [0.05].
    pub timeout: f64,
    seq: u64,
    was_engaged: bool,
    indexed: bool,
    last_slave: Option<SlaveState>,
    /// The last state's send time on our clock (plus the fastest delivery).
    last_slave_sent_here: f64,
    ramp: f64,
    /// The remote session whose gains were checked (eq. 3.15), if known.
    remote_session: Option<u32>,
    /// A remote session seen in the states whose gains are not checked yet.
    pending_session: Option<u32>,
    /// Remote restarts noticed (a new session after the first).
    pub remote_restarts: u64,
    /// Why the last new session's gains were refused, if they were.
    pub coupling_refused: Option<String>,
    /// Offset to the remote's clock and the one-way delays.
    pub clock: ClockSync,
    /// Times the map was indexed on the slave's pose (engaging, the clutch,
    /// states returning after a silence, a new remote session).
    pub reindexes: u64,
    /// Whether the target was clipped by the boundary on the last tick.
    pub at_boundary: bool,
    /// This operator session's identity in every command (drawn at start).
    pub session: u32,
    /// Round trip measured from the slave's echoes, smoothed over ≈ 0.1 s (s).
    pub round_trip: f64,
    /// Round trip (s) this site was told to expect (e.g. inserted delay), for auto passivity.
    pub expected_round_trip: f64,
    /// What the master's interface reported, and the stop if there was one.
    pub arm: ArmReport,
    failures_in_a_row: u32,
    /// Adaptive impedance (report §3.3), when `adaptive.mode` is not off.
    pub adaptive: Option<AdaptiveState>,
    /// A Cartesian device has said something.
    device_heard: bool,
    /// What the ticks saw of a Cartesian device ([`OperatorNode::tick_device`]).
    pub device: DeviceTicks,
    /// The remote's bounds on gain requests.
    gain_bounds: GainBounds,
}

/// A Cartesian device's ticks over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct DeviceTicks {
    /// Ticks before the device's first handle state (no command sent).
    pub waiting_ticks: u64,
    /// Ticks the device was silent (no handle state within its watchdog):
    /// the slave disengaged, no wrench rendered.
    pub silent_ticks: u64,
    /// Ticks the handle was outside the device's workspace (refused).
    pub outside_workspace_ticks: u64,
    /// Ticks the dead-man was released: no wrench rendered.
    pub released_ticks: u64,
    /// Ticks the device's force or moment limit clipped the wrench.
    pub limited_ticks: u64,
    /// Wrench commands the device refused.
    pub write_failures: u64,
    /// The largest force the device was sent (N).
    pub peak_force_n: f64,
}

/// The adaptive layer of a node (see [`crate::adaptive`]).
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

impl AdaptiveState {
    fn new(
        config: &OperatorConfig,
        slave_stiffness: &[f64; 6],
        slave_damping: &[f64; 6],
        bounds: &GainBounds,
    ) -> Option<Self> {
        (config.adaptive.mode != AdaptiveMode::Off).then(|| Self {
            estimator: HandEstimator::new(config.adaptive.clone(), config.period.0),
            scheduler: GainScheduler::new(*slave_stiffness, *slave_damping).bounded_by(bounds),
            acknowledged: slave_stiffness[0],
            acknowledged_epoch: 0,
            unacknowledged_since: None,
            fallbacks: 0,
            sent: [slave_stiffness[0]; 256],
            no_sensor: false,
        })
    }
}

/// Viscous friction (N·m·s/rad) each master joint keeps uncompensated: the
/// sampled coupling leaks a little energy that the joints' own friction
/// absorbs (with master6's 0.002 cancelled, L rose by a fifth after the
/// operator let go; kept, it does not rise).
pub const MASTER_KEPT_VISCOUS: f64 = 0.1;

/// The master's gains against the slave's (task axes) under eq. 3.15: the
/// slave's turned into the master's axes by the map's rotation first
/// ([`crate::coupling::in_master_axes`]); derived from `master.alpha` when
/// it is set, else the configured gains checked.
fn coupling_for(
    config: &OperatorConfig,
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
) -> Result<Coupling, CouplingError> {
    let s = config.mapping.scale();
    let rotation = TaskMap::new(&config.mapping).rotation;
    let k_s = crate::coupling::in_master_axes(&rotation, slave_stiffness)?;
    let d_s = crate::coupling::in_master_axes(&rotation, slave_damping)?;
    let (k, d) = if config.master.alpha > 0.0 {
        gains_from_alpha(config.master.alpha, &k_s, &d_s, s)
    } else {
        (config.master.stiffness, config.master.damping)
    };
    check_coupling(&k, &d, &k_s, &d_s, s)
}

impl OperatorNode {
    /// Builds the node for the master `model`, checking eq. 3.15 against the
    /// slave's gains (K_ps, K_vs): with `master.alpha` > 0 the master gains
    /// are derived from them, otherwise the configured gains must satisfy it.
    pub fn new(
        model: Arc<Model>,
        config: OperatorConfig,
        slave_stiffness: &[f64; 6],
        slave_damping: &[f64; 6],
    ) -> Result<Self, CouplingError> {
        let coupling = coupling_for(&config, slave_stiffness, slave_damping)?;
        let bounds = GainBounds::default();
        let adaptive = AdaptiveState::new(&config, slave_stiffness, slave_damping, &bounds);
        let mut node = Self::with_gains(model, config, coupling);
        node.adaptive = adaptive;
        Ok(node)
    }

    /// The remote's bounds on gain requests (its session-start answer): the
    /// adaptive schedule asks only for what the remote takes.
    pub fn set_gain_bounds(&mut self, bounds: &GainBounds) {
        if let Some(a) = &mut self.adaptive {
            a.scheduler = a.scheduler.clone().bounded_by(bounds);
        }
        self.gain_bounds = *bounds;
    }

    /// Builds the node with the given gains, unchecked (the harness uses this
    /// to show what happens when eq. 3.15 is broken).
    pub fn with_gains(model: Arc<Model>, config: OperatorConfig, coupling: Coupling) -> Self {
        let map = TaskMap::new(&config.mapping);
        let mut master = ProbeMaster::new(
            model,
            config.master.clone(),
            coupling.stiffness,
            coupling.damping,
        );
        master.passivity = PortEnergy::new(config.mapping.scale() / config.mapping.force_scale);
        master.passivity_settings = config.passivity.clone();
        master.period = config.period.0;
        Self {
            master,
            map,
            coupling,
            timeout: 0.05,
            seq: 0,
            was_engaged: false,
            indexed: false,
            last_slave: None,
            last_slave_sent_here: f64::NEG_INFINITY,
            ramp: 0.0,
            remote_session: None,
            pending_session: None,
            remote_restarts: 0,
            coupling_refused: None,
            clock: ClockSync::default(),
            reindexes: 0,
            at_boundary: false,
            session: teleop_link::messages::session_id(),
            round_trip: 0.0,
            expected_round_trip: 0.0,
            arm: ArmReport::default(),
            failures_in_a_row: 0,
            adaptive: None,
            device_heard: false,
            device: DeviceTicks::default(),
            gain_bounds: GainBounds::default(),
            config,
        }
    }

    /// The remote session whose gains were checked at session start (the
    /// `<prefix>/info` answer); states of any other session keep the slave
    /// disengaged until [`OperatorNode::confirm_remote`].
    pub fn set_remote_session(&mut self, session: u32) {
        self.remote_session = Some(session);
    }

    /// A remote session is in the states whose gains have not been checked:
    /// fetch `<prefix>/info` and hand it to [`OperatorNode::confirm_remote`].
    pub fn needs_info(&self) -> Option<u32> {
        self.pending_session
    }

    /// The session-start answer of a new remote session: re-checks eq. 3.15
    /// against its gains (re-deriving the master's from α), and lets the
    /// slave follow again once the map is re-indexed. A refusal keeps it
    /// disengaged and is kept in `coupling_refused`.
    pub fn confirm_remote(
        &mut self,
        session: u32,
        slave_stiffness: &[f64; 6],
        slave_damping: &[f64; 6],
    ) -> Result<(), CouplingError> {
        match coupling_for(&self.config, slave_stiffness, slave_damping) {
            Ok(c) => {
                // A new remote starts from its own gains: so does the schedule
                // (the estimate is the operator's and carries on).
                let bounds = self.gain_bounds;
                if let Some(a) = &mut self.adaptive {
                    let estimator = a.estimator.clone();
                    if let Some(mut fresh) =
                        AdaptiveState::new(&self.config, slave_stiffness, slave_damping, &bounds)
                    {
                        fresh.estimator = estimator;
                        fresh.scheduler.epoch = a.scheduler.epoch;
                        *a = fresh;
                    }
                }
                self.master.stiffness = c.stiffness;
                self.master.damping = c.damping;
                self.coupling = c;
                self.coupling_refused = None;
                if self.pending_session == Some(session) {
                    self.pending_session = None;
                }
                self.remote_session = Some(session);
                self.indexed = false;
                Ok(())
            }
            Err(e) => {
                self.coupling_refused = Some(e.to_string());
                Err(e)
            }
        }
    }

    /// A slave state arrived at `at` (our clock), already checked by the
    /// transport, which puts its send time at `sent_here` on our clock.
    /// Returns the round trip it measured (s), if it echoes a new command.
    pub fn receive(&mut self, state: &SlaveState, sent_here: f64, at: f64) -> Option<f64> {
        let new_session = self.last_slave.is_some_and(|s| s.session != state.session);
        if new_session || self.last_slave.is_some_and(|s| state.seq < s.seq) {
            // The remote site restarted: its energy books start over, so must ours.
            let scale = self.master.passivity.scale;
            self.master.passivity = PortEnergy::new(scale);
        }
        if self.remote_session.is_none() && self.pending_session.is_none() {
            // No session-start answer was asked for (gains given locally):
            // the first session is the one those gains are for.
            self.remote_session = Some(state.session);
        } else if self.remote_session != Some(state.session)
            && self.pending_session != Some(state.session)
        {
            if self.last_slave.is_some() {
                self.remote_restarts += 1;
            }
            self.pending_session = Some(state.session);
            self.indexed = false;
        }
        if state.fault == teleop_link::wire::FAULT_ENGAGE_TOO_FAR {
            // The slave will not leave its hold for a target this far away: re-index.
            self.indexed = false;
        }
        // A round trip is a new echo: a slave that stopped hearing us keeps
        // echoing its last command, and that age is not a round trip.
        let new_echo = state.last_master_seq > 0
            && self
                .last_slave
                .is_none_or(|s| s.last_master_seq != state.last_master_seq);
        if new_echo && state.last_master_received != 0.0 {
            self.clock.exchange(
                state.last_master_time,
                state.last_master_received,
                state.time,
                at,
            );
        }
        self.master.passivity.receive_other(state.energy_in);
        if self.pending_session.is_none() {
            self.acknowledge(state.gains_epoch);
        }
        let rtt = new_echo.then(|| (at - state.last_master_time).max(0.0));
        if let Some(rtt) = rtt {
            let a = (self.config.period.0 / 0.1).min(1.0);
            self.round_trip += a * (rtt - self.round_trip);
        }
        self.last_slave = Some(*state);
        self.last_slave_sent_here = sent_here;
        rtt
    }

    /// The epoch the remote echoes, at `now`: the master's coupling takes
    /// the gains of that epoch (epoch 0: the slave's own), eq. 3.15 with
    /// what the slave runs. An echo that falls back (the remote held, or a
    /// new session) starts the schedule again from there.
    fn acknowledge(&mut self, epoch: u32) {
        let Some(a) = self.adaptive.as_mut() else {
            return;
        };
        if epoch == a.acknowledged_epoch {
            return;
        }
        // Only an epoch this node sent (within the ring) is believed.
        if epoch > a.scheduler.epoch || a.scheduler.epoch - epoch >= a.sent.len() as u32 {
            return;
        }
        let fell_back = epoch < a.acknowledged_epoch;
        a.acknowledged_epoch = epoch;
        a.acknowledged = if epoch == 0 {
            a.scheduler.base_stiffness[0]
        } else {
            a.sent[epoch as usize % a.sent.len()]
        };
        if epoch == a.scheduler.epoch {
            a.unacknowledged_since = None;
        }
        if fell_back {
            a.scheduler.rebase(a.acknowledged);
            a.unacknowledged_since = None;
            a.fallbacks += 1;
        }
        let (k, d) = a.scheduler.gains_at(a.acknowledged);
        // α was checked at session start (eq. 3.15); the acknowledged gains
        // in the master's axes, without the check's allocations.
        let s = self.config.mapping.scale();
        let rotation = &self.map.rotation;
        if let (Ok(k_m), Ok(d_m)) = (in_master_axes(rotation, &k), in_master_axes(rotation, &d)) {
            let (km, dm) = gains_from_alpha(self.coupling.alpha, &k_m, &d_m, s);
            self.master.stiffness = km;
            self.master.damping = dm;
            self.coupling.stiffness = km;
            self.coupling.damping = dm;
        }
    }

    /// The last slave state's send time on this site's clock (s).
    pub fn last_slave_sent_here(&self) -> f64 {
        self.last_slave_sent_here
    }

    /// Whether the slave's states are fresh at `now` and from the checked session.
    pub fn linked(&self, now: f64) -> bool {
        self.last_slave.is_some()
            && now - self.last_slave_sent_here <= self.timeout
            && self.pending_session.is_none()
    }

    /// The last slave state received, if any.
    pub fn last_slave(&self) -> Option<&SlaveState> {
        self.last_slave.as_ref()
    }

    /// The operator site's tick, the only copy (the program, the lock-step
    /// harness and the benches run this): takes the slave state that
    /// arrived, if one did; reads the master's state and switches; steps the
    /// node ([`OperatorNode::step`]: the map, the probe master of §3.2, the
    /// master port of the passivity layer); writes the torques; ends the arm's tick.
    /// `state` is the caller's buffer (no allocation).
    ///
    /// Arm faults: a failed read sends no command (the remote's watchdog
    /// holds the slave) and a refused torque write is counted; either
    /// [`MAX_FAILURES_IN_A_ROW`] times in a row stops the master
    /// ([`ArmIo::stop`]), and a stopped master sends nothing until restarted.
    pub fn tick(
        &mut self,
        now: f64,
        slave: Option<&Arrival<SlaveState>>,
        arm: &mut dyn ArmIo,
        state: &mut JointState,
    ) -> OperatorTick {
        let echo = self.echo(now, slave);
        let period = self.config.period.0;
        let command = self.control(now, arm, state);
        arm.finish_tick(period);
        OperatorTick { command, echo }
    }

    /// The tick with a Cartesian haptic device as the master: as
    /// [`OperatorNode::tick`], but the handle is read from the device and
    /// the task wrench (the probe method of §3.2 in Cartesian form) is
    /// written to it, within the device's limits (`[device]`).
    ///
    /// The watchdog on the device: a silent device (no handle state within
    /// its timeout) or a handle outside its workspace makes the command
    /// `engaged = false` (the slave holds) and renders no wrench; the map is
    /// re-indexed when the device speaks again. A released dead-man
    /// (`enabled = false`) renders no wrench either. Nothing here stops
    /// the device for good: it is a device across a network.
    pub fn tick_device(
        &mut self,
        now: f64,
        slave: Option<&Arrival<SlaveState>>,
        device: &mut dyn HapticDevice,
        handle: &mut HandleState,
    ) -> OperatorTick {
        let echo = self.echo(now, slave);
        let command = self.control_device(now, device, handle);
        device.finish_tick(self.config.period.0);
        OperatorTick { command, echo }
    }

    fn control_device(
        &mut self,
        now: f64,
        device: &mut dyn HapticDevice,
        handle: &mut HandleState,
    ) -> Option<MasterCommand> {
        let heard = device.read_handle(handle).is_ok();
        self.device_heard |= heard;
        if !self.device_heard {
            // Never heard: nothing to send (the remote's watchdog holds the slave).
            self.device.waiting_ticks += 1;
            return None;
        }
        let inside = self.config.device.holds(&handle.pose.translation.vector);
        if !heard {
            self.device.silent_ticks += 1;
        } else if !inside {
            self.device.outside_workspace_ticks += 1;
        }
        let trusted = heard && inside;
        let switches = device.read_switches().unwrap_or(Switches {
            clutch_closed: true,
            enabled: true,
        });
        let input = OperatorInput {
            engaged: switches.clutch_closed && trusted,
            enabled: switches.enabled && trusted,
            elbow: None,
        };
        if trusted && !switches.enabled {
            self.device.released_ticks += 1;
        }
        let (command, mut wrench) = self.step_device(now, handle, &input);
        if input.enabled {
            self.device.limited_ticks += self.config.device.limit(&mut wrench) as u64;
        } else {
            wrench = Wrench::default();
        }
        // What the operator feels is what the device renders.
        self.master.status.felt = wrench;
        self.device.peak_force_n = self.device.peak_force_n.max(wrench.force.norm());
        if device.write_wrench(&wrench).is_err() {
            self.device.write_failures += 1;
        }
        Some(command)
    }

    /// Takes the slave state that arrived, if one did; the echo it carried.
    fn echo(&mut self, now: f64, slave: Option<&Arrival<SlaveState>>) -> Option<Echo> {
        slave.and_then(|a| {
            let at_arrival = self.receive(&a.msg, a.sent_here(), a.at)?;
            let waited_here = (now - a.at).max(0.0);
            Some(Echo {
                round_trip: at_arrival + waited_here,
                at_arrival,
                waited_here,
                waited_remote: (a.msg.time - a.msg.last_master_received).max(0.0),
            })
        })
    }

    /// Read, step and write, with the fault reactions of [`OperatorNode::tick`].
    fn control(
        &mut self,
        now: f64,
        arm: &mut dyn ArmIo,
        state: &mut JointState,
    ) -> Option<MasterCommand> {
        if self.arm.stopped_at.is_some() {
            return None;
        }
        if arm.read_state(state).is_err() {
            self.arm.read_failures += 1;
            self.arm.invalid_state_ticks += 1;
            self.failures_in_a_row += 1;
            if self.failures_in_a_row >= MAX_FAILURES_IN_A_ROW {
                self.arm.stop(arm, now, "no joint state from the master");
            }
            return None;
        }
        let input = arm
            .read_switches()
            .map(|s| OperatorInput {
                engaged: s.clutch_closed,
                enabled: s.enabled,
                elbow: None,
            })
            .unwrap_or_default();
        let mut command = self.step(now, &state.q, &state.qd, &input);
        self.adapt(now, arm, &mut command);
        match arm.write_torques(&self.master.tau) {
            Ok(()) => self.failures_in_a_row = 0,
            Err(_) => {
                self.arm.write_failures += 1;
                self.failures_in_a_row += 1;
                if self.failures_in_a_row >= MAX_FAILURES_IN_A_ROW {
                    self.arm
                        .stop(arm, now, "the master refused torque commands");
                    return None;
                }
            }
        }
        Some(command)
    }

    /// The adaptive layer's tick (module [`crate::adaptive`]): the handle
    /// wrench into the estimator, the dither onto the torques, and in
    /// `apply` mode the slave gains scheduled and the request put in the
    /// command (the master's gains follow the remote's echo,
    /// [`OperatorNode::acknowledge`]; an unanswered request falls back).
    fn adapt(&mut self, now: f64, arm: &mut dyn ArmIo, command: &mut MasterCommand) {
        let Some(a) = self.adaptive.as_mut() else {
            return;
        };
        let st = self.master.status;
        let Some(w) = arm.read_wrist_wrench() else {
            if !a.no_sensor {
                tracing::warn!(
                    "adaptive impedance: the master reports no handle wrench (no F/T sensor at the handle); nothing is estimated"
                );
                a.no_sensor = true;
            }
            return;
        };
        let force = st.handle_pose.rotation * w.wrench_in_sensor.force; // the hand's force on the handle (base frame)
        let x = st.handle_pose.translation.vector;
        let estimate = a.estimator.update(&x, &force);
        let f_d = a.estimator.dither();
        let j = &self.master.data.jacobian;
        for i in 0..self.master.tau.len() {
            self.master.tau[i] += (0..3).map(|r| j[(r, i)] * f_d[r]).sum::<f64>();
            // τ += J_vᵀ f_d
        }
        let cfg = &self.config.adaptive;
        if cfg.mode == AdaptiveMode::Apply && self.gain_bounds.accepts {
            let s = self.config.mapping.scale();
            let alpha = self.coupling.alpha;
            let (e, ed) = (st.coupling_error, st.coupling_rate);
            // A request the remote did not take in time: start again from
            // what it has (its refusals are counted there, by reason).
            let wait = ACK_TIMEOUT + 2.0 * self.round_trip.max(self.expected_round_trip);
            if a.unacknowledged_since.is_some_and(|t| now - t > wait) {
                a.scheduler.rebase(a.acknowledged);
                a.unacknowledged_since = None;
                a.fallbacks += 1;
            }
            // What the coupling's damper dissipates (W) fills the tank; ½ α s² |e|²
            // is the potential one N/m more of slave stiffness adds to L (eq. 3.12).
            let power: f64 = (0..3).map(|i| self.master.damping[i] * ed[i] * ed[i]).sum();
            let rise_cost = 0.5 * alpha * s * s * (0..3).map(|i| e[i] * e[i]).sum::<f64>();
            if a.scheduler
                .step(cfg, self.config.period.0, estimate, power, rise_cost)
            {
                let (k, _) = a.scheduler.gains();
                a.sent[a.scheduler.epoch as usize % 256] = k[0];
                a.unacknowledged_since.get_or_insert(now);
            }
        }
        if a.scheduler.epoch > 0 {
            let (k, d) = a.scheduler.gains();
            command.gains = Some(GainRequest {
                epoch: a.scheduler.epoch,
                stiffness: Vector6::from_row_slice(&k),
                damping: Vector6::from_row_slice(&d),
            });
        }
    }

    /// One step at time `now`: torques in `self.master.tau`, and the command to send.
    pub fn step(
        &mut self,
        now: f64,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        input: &OperatorInput,
    ) -> MasterCommand {
        self.master.update_kinematics(q, qd);
        let (command, fade) = self.step_handle(now, input);
        let f = self.master.status.felt.to_vector();
        self.master.joint_torques(&f); // τ_m = J_mᵀ F + τ_grav (3.2)
        if let Some(f_c) = fade {
            let j = &self.master.data.jacobian;
            jacobian_transpose_times(j, &f_c, &mut self.master.tau, true); // τ_m += J_mᵀ F_c (3.2)
        }
        command
    }

    /// One step at time `now` of a Cartesian device's handle: the wrench
    /// to render (before the device's own limits), and the command to send.
    pub fn step_device(
        &mut self,
        now: f64,
        handle: &HandleState,
        input: &OperatorInput,
    ) -> (MasterCommand, Wrench) {
        self.master.set_handle(handle);
        let (command, fade) = self.step_handle(now, input);
        let mut f = self.master.status.felt.to_vector();
        if let Some(f_c) = fade {
            f += f_c; // F += F_c = −D_free ẋ_m
        }
        (command, Wrench::from_vector(&f))
    }

    /// The step on the handle's pose and twist in `self.master.status`:
    /// the map, the watchdog ramp, the boundary, the probe master's task
    /// wrench (in `status.felt`). While the slave is silent and the
    /// reflection only fades out, also the free damping F_c = −D_free ẋ_m,
    /// added outside the limits.
    fn step_handle(
        &mut self,
        now: f64,
        input: &OperatorInput,
    ) -> (MasterCommand, Option<Vector6<f64>>) {
        let dt = self.config.period.0;
        let p = &self.config.passivity;
        self.master.passivity_active = match p.mode {
            PassivityMode::On => true,
            PassivityMode::Off => false,
            PassivityMode::Auto => {
                self.round_trip.max(self.expected_round_trip) * 1e3 > p.auto_threshold_ms
            }
        };
        let x_m = self.master.status.handle_pose;
        let fresh = self.linked(now);
        let engaged = input.engaged && input.enabled;
        // Re-index on engaging (and on the first fresh slave state).
        if engaged && fresh && (!self.was_engaged || !self.indexed) {
            if let Some(s) = &self.last_slave {
                self.map.engage(&x_m, &s.pose);
                self.indexed = true;
                self.reindexes += 1;
            }
        }
        self.was_engaged = engaged && fresh;
        // Watchdog ramp of the reflected force.
        let ramp_rate = dt / self.config.master.reflection_ramp;
        self.ramp = if fresh && engaged {
            (self.ramp + ramp_rate).min(1.0)
        } else {
            (self.ramp - ramp_rate).max(0.0)
        };

        // Target in the task frame, clipped to the boundary.
        let mut target = self.map.pose_to_task(&x_m);
        let mut boundary = Vector6::zeros();
        let c = Vector3::from(self.config.boundary.center());
        let rel = target.translation.vector - c;
        let dist = rel.norm();
        self.at_boundary = dist > self.config.boundary.radius();
        if self.at_boundary {
            let n = rel / dist;
            target.translation.vector = c + n * self.config.boundary.radius();
            // Spring on the master's overshoot, in master units.
            let overshoot_m = (dist - self.config.boundary.radius()) / self.map.position_scale;
            let f =
                self.map.rotation.inverse() * (-n * (self.config.boundary.stiffness * overshoot_m));
            boundary[0] = f.x;
            boundary[1] = f.y;
            boundary[2] = f.z;
        }
        let twist = self.map.twist_to_task(&self.master.status.handle_twist);

        let slave = match (&self.last_slave, fresh && engaged && self.indexed) {
            (Some(s), true) => Some(MappedSlave {
                pose: self.map.pose_to_master(&s.pose),
                twist: self.map.twist_to_master(&s.twist),
                wrench: self.map.wrench_to_master(&s.wrench),
            }),
            _ => None,
        };
        // While the slave is silent but the ramp is still up, keep reflecting the last wrench.
        let fading = match (&slave, &self.last_slave) {
            (None, Some(s)) if self.ramp > 0.0 && self.indexed => Some(MappedSlave {
                pose: x_m,
                twist: self.master.status.handle_twist,
                wrench: self.map.wrench_to_master(&s.wrench),
            }),
            _ => None,
        };
        let fade = match (slave, fading) {
            (Some(s), _) => {
                self.master.task_wrench(Some(&s), self.ramp, &boundary);
                None
            }
            (None, Some(f)) => {
                // x_s = x_m, ẋ_s = ẋ_m: only the fading reflection acts, plus free damping.
                self.master.task_wrench(Some(&f), self.ramp, &boundary);
                let d = Vector6::from(self.config.master.free_damping);
                let v = self.master.status.handle_twist.to_vector();
                Some(-d.component_mul(&v)) // F_c = −D_free ẋ_m
            }
            (None, None) => {
                self.master.task_wrench(None, 0.0, &boundary);
                None
            }
        };
        self.seq += 1;
        let elbow = input
            .elbow
            .map(|e| self.map.rotation * e * self.map.position_scale + self.map.offset);
        let command = MasterCommand {
            seq: self.seq,
            time: now,
            pose: target,
            twist: if self.at_boundary {
                Twist::default()
            } else {
                twist
            },
            elbow,
            // Blind (no fresh state) or not yet re-indexed: the slave holds.
            engaged: engaged && self.indexed && fresh,
            enabled: input.enabled,
            session: self.session,
            energy_in: self.master.passivity.energy_in,
            passivity: self.master.passivity_active,
            gains: None,
            remote: self.remote_session.unwrap_or(0),
        };
        (command, fade)
    }
}
