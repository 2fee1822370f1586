//! One remote-site control tick: turn the latest master command into a
//! reference (or hold), run the slave controller, and report the slave's
//! state for the operator.
//!
//! Watchdog: a command older than `timeout` (default 50 ms), its age taken
//! from its send time on the operator's clock (mapped onto ours by the stream
//! filter's offset estimate), counts as silence and the slave holds its
//! current pose at zero velocity. A command with the clutch open or the
//! operator's enable off also holds.
//!
//! Arm faults ([`RemoteNode::tick`]): no state, or an invalid one, holds the
//! last good gravity torque for `safety.invalid_state_grace`, then stops the
//! arm through [`ArmIo::stop`]; a refused torque command is counted, and
//! `MAX_FAILURES_IN_A_ROW` in a row stop the arm. Once stopped, it stays stopped.
//!
//! Passivity (slave port of [`teleop_link::passivity`]): the port is the
//! contact. The observer books the power the environment exchanges with the
//! tool, F_s·ẋ_s (the environment is the passive termination); the
//! controller's output is the reference twist, which yields along F_s when
//! the observer runs short, the yield accumulating in a pose offset δ added
//! to the commanded pose (the two bookings tried and rejected:
//! docs/DECISIONS.md, "What the slave port books").

use std::sync::Arc;

use nalgebra::{DVector, Rotation3, Vector3, Vector6};
pub use teleop_core::arm_io::ArmReport;
use teleop_core::arm_io::{ArmIo, JointState, WristWrench, MAX_FAILURES_IN_A_ROW};
use teleop_core::Model;
use teleop_link::messages::{MasterCommand, SlaveInfo, SlaveState};
use teleop_link::passivity::{PassivityMode, PortEnergy};
use teleop_link::stream_filter::Arrival;

use crate::config::{ControllerKind, RemoteConfig};
use crate::controller::{Fault, SlaveController, SlaveReference};

/// The remote site's logic, transport-agnostic.
#[derive(Debug)]
pub struct RemoteNode {
    pub controller: SlaveController,
    /// A command older than this is silence (s) [0.05].
    pub timeout: f64,
    last_command: Option<MasterCommand>,
    /// The command's send time on our clock (plus the fastest delivery).
    command_sent_here: f64,
    /// When it arrived (our clock), echoed for the operator's clock estimate.
    command_received_at: f64,
    seq: u64,
    /// This remote session's identity in every state (drawn at start).
    pub session: u32,
    /// Arm I/O: failed reads and writes, the last fault, and whether the arm was stopped.
    pub arm: ArmReport,
    /// Ticks per fault.
    pub faults: FaultCounts,
    write_failures_in_a_row: u32,
    /// The slave port's passivity observer and controller.
    pub passivity: PortEnergy,
    /// The reference offset δ the passivity controller accumulated (task frame: m, rad).
    pub passivity_offset: [f64; 6],
    /// Whether the passivity controller may act on this tick.
    pub passivity_active: bool,
    /// The last gain-request epoch seen and the last applied (0: none), and
    /// the task gains at start (stiffness, damping) that bound requests.
    pub gains_epoch: u32,
    pub gains_applied: u32,
    pub base_gains: ([f64; 6], [f64; 6]),
    /// F_s and ẋ_s of the last tick (task frame).
    last_wrench: [f64; 6],
    last_tool_twist: [f64; 6],
}

/// Ticks on which each fault held the slave (or, for `BadWrench`, ignored the reading).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct FaultCounts {
    pub invalid_state: u64,
    pub non_finite_reference: u64,
    pub target_outside_workspace: u64,
    pub target_too_far: u64,
    pub reference_too_fast: u64,
    pub bad_wrench: u64,
    pub non_finite_torque: u64,
    pub target_angle_too_far: u64,
    pub reference_jump: u64,
    pub engage_too_far: u64,
    pub joint_too_fast: u64,
    /// Operator gain requests refused (outside this site's bounds, or for a
    /// law whose gains cannot change at run time).
    pub gains_refused: u64,
}

impl FaultCounts {
    pub fn count(&mut self, f: Option<Fault>) {
        let c = match f {
            None => return,
            Some(Fault::InvalidState) => &mut self.invalid_state,
            Some(Fault::NonFiniteReference) => &mut self.non_finite_reference,
            Some(Fault::TargetOutsideWorkspace) => &mut self.target_outside_workspace,
            Some(Fault::TargetTooFar) => &mut self.target_too_far,
            Some(Fault::ReferenceTooFast) => &mut self.reference_too_fast,
            Some(Fault::BadWrench) => &mut self.bad_wrench,
            Some(Fault::NonFiniteTorque) => &mut self.non_finite_torque,
            Some(Fault::TargetAngleTooFar) => &mut self.target_angle_too_far,
            Some(Fault::ReferenceJump) => &mut self.reference_jump,
            Some(Fault::EngageTooFar) => &mut self.engage_too_far,
            Some(Fault::JointTooFast) => &mut self.joint_too_fast,
        };
        *c += 1;
    }
}

/// The lowest fraction of its own stiffness a remote lets an operator's
/// gain request set (report §3.3; see `RemoteNode::apply_gains`).
pub const GAIN_FLOOR: f64 = 0.02;

/// Fault as a wire code (0: none; else [`Fault`]'s discriminant).
pub fn fault_code(f: Option<Fault>) -> u8 {
    f.map_or(0, |f| f as u8)
}

impl RemoteNode {
    pub fn new(
        model: Arc<Model>,
        config: RemoteConfig,
        q0: &DVector<f64>,
    ) -> Result<Self, teleop_core::Invalid> {
        let controller = SlaveController::new(model, config, q0)?;
        let info = Self::task_gains(&controller);
        Ok(Self {
            controller,
            gains_epoch: 0,
            gains_applied: 0,
            base_gains: (info.0, info.1),
            timeout: 0.05,
            last_command: None,
            command_sent_here: f64::NEG_INFINITY,
            command_received_at: 0.0,
            seq: 0,
            session: teleop_link::messages::session_id(),
            arm: ArmReport::default(),
            faults: FaultCounts::default(),
            write_failures_in_a_row: 0,
            passivity: PortEnergy::new(1.0),
            passivity_offset: [0.0; 6],
            passivity_active: false,
            last_wrench: [0.0; 6],
            last_tool_twist: [0.0; 6],
        })
    }

    /// What the operator must know: the task gains the master's α refers to
    /// (impedance gains for impedance and ROIC, stiffness gains otherwise).
    pub fn info(&self, start_pose: nalgebra::IsometryMatrix3<f64>) -> SlaveInfo {
        // The gains at start: the operator re-derives its own from these.
        let (k, d) = self.base_gains;
        let (_, _, m) = Self::task_gains(&self.controller);
        SlaveInfo {
            stiffness: Vector6::from_row_slice(&k),
            damping: Vector6::from_row_slice(&d),
            inertia: Vector6::from_row_slice(&m),
            start_pose,
            session: self.session,
            shoulder: self.controller.setup.workspace.shoulder,
            reach: self.controller.setup.workspace.reach,
        }
    }

    /// The operator's elbow target of the command in force, if it sends one.
    pub fn elbow_target(&self) -> Option<nalgebra::Vector3<f64>> {
        self.last_command.and_then(|c| c.elbow)
    }

    /// A command arrived at `at` (our clock), already checked by the
    /// transport, which puts its send time at `sent_here` on our clock.
    pub fn receive(&mut self, cmd: &MasterCommand, sent_here: f64, at: f64) {
        if self.last_command.is_some_and(|c| c.session != cmd.session) {
            // A new operator session: its energy books start over, so must
            // ours, and the old session's yield offset means nothing to it.
            self.passivity = PortEnergy::new(1.0);
            self.passivity_offset = [0.0; 6];
            // Its gain requests start over too, from this site's own gains.
            if self.gains_applied > 0 {
                self.restore_gains();
            }
            self.gains_epoch = 0;
            self.gains_applied = 0;
        }
        self.passivity.receive_other(cmd.energy_in);
        if let Some(g) = &cmd.gains {
            if g.epoch > self.gains_epoch {
                self.apply_gains(g);
            }
        }
        self.last_command = Some(*cmd);
        self.command_sent_here = sent_here;
        self.command_received_at = at;
    }

    /// An operator's gain request (adaptive impedance, report §3.3): applied
    /// when every stiffness lies in [`GAIN_FLOOR`, 1] × this site's own gains
    /// at start (those the torque limits allowed, `arm_setup`) and every
    /// damping in [0, 2] × its own; else refused and counted, the gains kept.
    /// Impedance and ROIC take them as K and D of eq. 4.14, stiffness control
    /// as K_ps, K_vs; position-position and hybrid refuse (their joint gains
    /// are derived once). The epoch is taken either way, so one bad request
    /// is counted once.
    fn restore_gains(&mut self) {
        let (k0, d0) = self.base_gains;
        let gains = &mut self.controller.setup.gains;
        match self.controller.kind {
            ControllerKind::Impedance | ControllerKind::Roic => {
                gains.impedance.stiffness = k0;
                gains.impedance.damping = d0;
            }
            _ => {
                gains.task_stiffness = k0;
                gains.task_damping = d0;
            }
        }
    }

    /// The task gains the operator's α refers to (impedance gains for
    /// impedance and ROIC, stiffness gains otherwise), and M_d (zeros for
    /// a law without one).
    fn task_gains(c: &SlaveController) -> ([f64; 6], [f64; 6], [f64; 6]) {
        let g = &c.setup.gains;
        match c.config.controller.kind {
            ControllerKind::Impedance | ControllerKind::Roic => (
                g.impedance.stiffness,
                g.impedance.damping,
                g.impedance.inertia,
            ),
            _ => (g.task_stiffness, g.task_damping, [0.0; 6]),
        }
    }

    fn apply_gains(&mut self, g: &teleop_link::messages::GainRequest) {
        self.gains_epoch = g.epoch;
        let base = &self.base_gains;
        let ok = (0..6).all(|i| {
            let (k, d) = (g.stiffness[i], g.damping[i]);
            k >= GAIN_FLOOR * base.0[i]
                && k <= base.0[i] * (1.0 + 1e-9)
                && (0.0..=2.0 * base.1[i]).contains(&d)
        });
        let gains = &mut self.controller.setup.gains;
        let target = match self.controller.kind {
            ControllerKind::Impedance | ControllerKind::Roic => {
                Some((&mut gains.impedance.stiffness, &mut gains.impedance.damping))
            }
            ControllerKind::Stiffness => Some((&mut gains.task_stiffness, &mut gains.task_damping)),
            _ => None,
        };
        match (ok, target) {
            (true, Some((k, d))) => {
                k.copy_from_slice(g.stiffness.as_slice());
                d.copy_from_slice(g.damping.as_slice());
                self.gains_applied = g.epoch;
            }
            _ => self.faults.gains_refused += 1,
        }
    }

    /// Age of the command in force at `now` (s), from its send time.
    pub fn command_age(&self, now: f64) -> f64 {
        now - self.command_sent_here
    }

    /// The remote site's tick, the only copy (the program, the lock-step
    /// harness, the benches and the tests run this): takes the command that
    /// arrived, if one did; reads the arm's state and wrench; steps the node
    /// ([`RemoteNode::step`]: reference or hold, the slave law of §4, the
    /// null-space torques of §2, the slave port of the passivity layer); writes the
    /// torques; reacts to arm faults (module doc); ends the arm's tick.
    /// Returns the state to send. `state` is the caller's buffer (no
    /// allocation).
    pub fn tick(
        &mut self,
        now: f64,
        command: Option<&Arrival<MasterCommand>>,
        arm: &mut dyn ArmIo,
        state: &mut JointState,
    ) -> SlaveState {
        if let Some(a) = command {
            self.receive(&a.msg, a.sent_here(), a.at);
        }
        let s = self.control(now, arm, state);
        arm.finish_tick(self.controller.config.controller.period);
        s
    }

    /// Read, step and write, with the fault reactions of the module doc.
    fn control(&mut self, now: f64, arm: &mut dyn ArmIo, state: &mut JointState) -> SlaveState {
        let period = self.controller.config.controller.period;
        let read = arm.read_state(state);
        if read.is_err() {
            self.arm.read_failures += 1;
        }
        // Stopped (the brakes hold) or no state: nothing to control with.
        let s = if self.arm.stopped_at.is_some() || read.is_err() {
            self.controller.invalid_state(period);
            self.report(now, false)
        } else {
            let w = arm.read_wrist_wrench();
            self.step(now, &state.q, &state.qd, w.as_ref())
        };
        self.faults.count(self.controller.status.fault);
        match self.controller.status.fault {
            Some(Fault::InvalidState) => self.arm.invalid_state_ticks += 1,
            Some(Fault::NonFiniteTorque) => self.arm.non_finite_torque_ticks += 1,
            _ => {}
        }
        if self.arm.stopped_at.is_none() {
            if self.controller.status.stop {
                self.arm.stop(arm, now, "no valid joint state or torque");
            } else {
                match arm.write_torques(&self.controller.tau) {
                    Ok(()) => self.write_failures_in_a_row = 0,
                    Err(_) => {
                        self.arm.write_failures += 1;
                        self.write_failures_in_a_row += 1;
                        if self.write_failures_in_a_row >= MAX_FAILURES_IN_A_ROW {
                            self.arm.stop(arm, now, "the arm refused torque commands");
                        }
                    }
                }
            }
        }
        s
    }

    /// One tick at `now`: torques in `self.controller.tau`, and the state to send.
    pub fn step(
        &mut self,
        now: f64,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        wrench: Option<&WristWrench>,
    ) -> SlaveState {
        let fresh = self.command_age(now) <= self.timeout;
        let period = self.controller.config.controller.period;
        let settings = &self.controller.config.passivity;
        let reference = match &self.last_command {
            Some(c) if fresh && c.engaged && c.enabled => {
                self.passivity_active = match settings.mode {
                    PassivityMode::On => true,
                    PassivityMode::Off => false,
                    PassivityMode::Auto => c.passivity,
                };
                let mut v: [f64; 6] = c.twist.to_vector().into();
                let d = &mut self.passivity_offset;
                self.passivity.limit_velocity(
                    &self.last_wrench,
                    &self.last_tool_twist,
                    &mut v,
                    d,
                    period,
                    settings,
                    self.passivity_active,
                );
                let mut pose = c.pose;
                pose.translation.vector += Vector3::new(d[0], d[1], d[2]);
                pose.rotation = Rotation3::new(Vector3::new(d[3], d[4], d[5])) * pose.rotation;
                Some(SlaveReference {
                    pose,
                    twist: teleop_core::Twist::from_vector(&Vector6::from(v)),
                    elbow: c.elbow,
                    time: c.time,
                })
            }
            _ => None,
        };
        self.controller
            .step(q, qd, wrench, reference.as_ref(), period);
        if self.controller.status.holding {
            // The yield offset belongs to one stretch of following.
            self.passivity_offset = [0.0; 6];
        }
        self.report(now, reference.is_some())
    }

    /// The state to send after a tick.
    fn report(&mut self, now: f64, following: bool) -> SlaveState {
        let st = &self.controller.status;
        self.last_wrench = st.wrench.to_vector().into();
        self.last_tool_twist = st.tool_twist.to_vector().into();
        self.seq += 1;
        SlaveState {
            seq: self.seq,
            time: now,
            pose: st.tool_pose,
            twist: st.tool_twist,
            wrench: st.wrench,
            holding: st.holding,
            fault: fault_code(st.fault),
            last_master_seq: self.last_command.map_or(0, |c| c.seq),
            last_master_time: self.last_command.map_or(0.0, |c| c.time),
            last_master_received: self.command_received_at,
            energy_in: self.passivity.energy_in,
            passivity: self.passivity_active && following,
            session: self.session,
            gains_epoch: self.gains_applied,
        }
    }
}
