//! One remote-site control tick: turn the latest master command into a
//! reference (or hold), run the slave controller, and report the slave's
//! state for the operator.
//!
//! Watchdog: a command older than `timeout` (default 50 ms) counts as
//! silence and the slave holds its current pose at zero velocity. A command
//! with the clutch open or the operator's enable off also holds.

use std::sync::Arc;

use nalgebra::{DVector, Vector6};
use teleop_common::arm_io::WristWrench;
use teleop_common::messages::{MasterCommand, SlaveInfo, SlaveState};
use teleop_common::Model;

use crate::config::{ControllerKind, RemoteConfig};
use crate::controller::{Fault, SlaveController, SlaveReference};

/// The remote site's logic, transport-agnostic.
#[derive(Debug)]
pub struct RemoteNode {
    pub controller: SlaveController,
    /// A command older than this is silence (s) [0.05].
    pub timeout: f64,
    last_command: Option<MasterCommand>,
    received_at: f64,
    seq: u64,
}

/// Fault as a wire code (0: none).
pub fn fault_code(f: Option<Fault>) -> u8 {
    match f {
        None => 0,
        Some(Fault::InvalidState) => 1,
        Some(Fault::NonFiniteReference) => 2,
        Some(Fault::TargetOutsideWorkspace) => 3,
        Some(Fault::TargetTooFar) => 4,
        Some(Fault::ReferenceTooFast) => 5,
        Some(Fault::BadWrench) => 6,
        Some(Fault::NonFiniteTorque) => 7,
    }
}

impl RemoteNode {
    pub fn new(model: Arc<Model>, config: RemoteConfig, q0: &DVector<f64>) -> Result<Self, String> {
        Ok(Self {
            controller: SlaveController::new(model, config, q0)?,
            timeout: 0.05,
            last_command: None,
            received_at: f64::NEG_INFINITY,
            seq: 0,
        })
    }

    /// What the operator must know: the task gains the master's α refers to
    /// (impedance gains for impedance and ROIC, stiffness gains otherwise).
    pub fn info(&self, start_pose: nalgebra::IsometryMatrix3<f64>) -> SlaveInfo {
        let c = &self.controller.config;
        let (k, d, m) = match c.controller.kind {
            ControllerKind::Impedance | ControllerKind::Roic => (
                c.impedance.stiffness,
                c.impedance.damping,
                c.impedance.inertia,
            ),
            _ => (c.stiffness.stiffness, c.stiffness.damping, [1.0; 6]),
        };
        SlaveInfo {
            stiffness: Vector6::from_row_slice(&k),
            damping: Vector6::from_row_slice(&d),
            inertia: Vector6::from_row_slice(&m),
            start_pose,
        }
    }

    /// A fresh command arrived (already checked by the transport).
    pub fn receive(&mut self, cmd: &MasterCommand, now: f64) {
        self.last_command = Some(*cmd);
        self.received_at = now;
    }

    /// One tick at `now`: torques in `self.controller.tau`, and the state to send.
    pub fn step(
        &mut self,
        now: f64,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        wrench: Option<&WristWrench>,
    ) -> SlaveState {
        let fresh = now - self.received_at <= self.timeout;
        let reference = match &self.last_command {
            Some(c) if fresh && c.engaged && c.enabled => Some(SlaveReference {
                pose: c.pose,
                twist: c.twist,
                elbow: c.elbow,
            }),
            _ => None,
        };
        let period = self.controller.config.controller.period;
        self.controller
            .step(q, qd, wrench, reference.as_ref(), period);
        let st = &self.controller.status;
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
        }
    }
}
