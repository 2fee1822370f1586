//! An arm that stands still: the same joint state (and wrist wrench) every
//! tick, whatever torques it is given. The benchmarks and diagnostics time
//! a site's tick on it without the cost of a physics step.

use nalgebra::DVector;
use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};

#[derive(Clone, Debug)]
pub struct StillArm {
    pub q: DVector<f64>,
    pub qd: DVector<f64>,
    /// What the wrist sensor reads [no sensor].
    pub wrench: Option<WristWrench>,
}

impl ArmIo for StillArm {
    fn dof(&self) -> usize {
        self.q.len()
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
        state.q.copy_from(&self.q);
        state.qd.copy_from(&self.qd);
        Ok(())
    }
    fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
        self.wrench
    }
    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault> {
        if tau.len() != self.q.len() {
            return Err(ArmFault::DofMismatch {
                expected: self.q.len(),
                found: tau.len(),
            });
        }
        Ok(())
    }
    fn stop(&mut self) -> Result<(), ArmFault> {
        Ok(())
    }
}
