//! What the remote site counts of its faults: the ticks each fault held
//! the slave, and each refused gain request by its reason.

use crate::controller::Fault;

/// Ticks on which each fault held the slave (or, for `BadWrench`, ignored the reading).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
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
    /// Operator gain requests refused, by reason.
    pub gains_refused: GainRefusals,
}

impl FaultCounts {
    /// Every count: the ticks held for a fault, the wrench readings ignored
    /// and the gain requests refused.
    pub fn total(&self) -> u64 {
        self.invalid_state
            + self.non_finite_reference
            + self.target_outside_workspace
            + self.target_too_far
            + self.reference_too_fast
            + self.bad_wrench
            + self.non_finite_torque
            + self.target_angle_too_far
            + self.reference_jump
            + self.engage_too_far
            + self.joint_too_fast
            + self.gains_refused.total()
    }
}

/// Why operator gain requests were refused (each epoch counted once).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GainRefusals {
    /// Stiffness outside [`min_gain_fraction`, 1] × the site's own, or
    /// damping above twice its own.
    pub outside_bounds: u64,
    /// Damping below 2 ζ_min √(K M_d) on some axis.
    pub underdamped: u64,
    /// A change faster than `safety.max_gain_rate` allows.
    pub too_fast: u64,
    /// An epoch further ahead than the operator can have counted.
    pub epoch_jump: u64,
    /// The law's gains cannot change at run time (position-position, hybrid).
    pub fixed_law: u64,
}

impl GainRefusals {
    pub fn total(&self) -> u64 {
        self.outside_bounds + self.underdamped + self.too_fast + self.epoch_jump + self.fixed_law
    }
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

/// Why one gain request was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GainRefusal {
    OutsideBounds,
    Underdamped,
    TooFast,
    EpochJump,
    FixedLaw,
}

/// Fault as a wire code (0: none; else [`Fault`]'s discriminant).
pub fn fault_code(f: Option<Fault>) -> u8 {
    f.map_or(0, |f| f as u8)
}
