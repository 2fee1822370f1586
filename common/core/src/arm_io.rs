//! The hardware abstraction each site's control loop talks to.
//!
//! A simulated arm (`teleop-sim`) implements it; so would a driver for a real
//! robot or haptic device. The loop does not know which.

use nalgebra::DVector;

use crate::Wrench;

/// A fault reported by an arm driver. Small and `Copy`, for the control loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArmFault {
    /// The driver has no fresh state (communication with the arm lost).
    NoState,
    /// The commanded torque vector has the wrong length.
    DofMismatch { expected: usize, found: usize },
    /// A non-finite torque was commanded; nothing was applied.
    NonFiniteCommand,
    /// The arm is stopped ([`ArmIo::stop`]); commands are ignored.
    Stopped,
}

/// Joint state read from an arm.
#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    /// Joint positions (rad or m), base to tip.
    pub q: DVector<f64>,
    /// Joint velocities (rad/s or m/s).
    pub qd: DVector<f64>,
}

impl JointState {
    pub fn zeros(n: usize) -> Self {
        Self {
            q: DVector::zeros(n),
            qd: DVector::zeros(n),
        }
    }
}

/// A wrist force/torque reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WristWrench {
    /// The wrench the tool exerts on the sensor, in the sensor frame, moment
    /// about the sensor origin.
    pub wrench_in_sensor: Wrench,
}

/// Read state and wrench, write torques: the arm as the control loop sees it.
pub trait ArmIo {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Reads the latest joint state into `state` (no allocation).
    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault>;
    /// The latest wrist force/torque reading, if the arm has a sensor.
    fn read_wrist_wrench(&mut self) -> Option<WristWrench>;
    /// Commands joint torques (N·m or N). A non-finite entry rejects the whole command.
    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault>;
    /// Stops the arm safely without the controller: brakes, or the drives'
    /// own safe stop. Called when no valid state or torque can be had; the
    /// arm stays stopped until the program restarts.
    fn stop(&mut self) -> Result<(), ArmFault>;
}
