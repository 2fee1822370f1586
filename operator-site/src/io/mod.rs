//! What the operator site talks to: the master ([`master_io`]: a
//! joint-space arm or a Cartesian device, behind one type), a haptic device
//! through its ROS 2 driver ([`haptic`]), and a person's input moving the
//! simulated hand ([`hand`]: keys, a ROS 2 Twist stream).

#[cfg(feature = "site")]
pub mod hand;
#[cfg(feature = "site")]
pub mod haptic;
pub mod master_io;

pub use master_io::{ArmMaster, DeviceMaster, DeviceTicks, MasterIo};
