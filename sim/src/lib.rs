//! Stand-ins for hardware: simulated arms with contact, a wrist force/torque
//! sensor, the operator's hand, and the joint-level analysis of report §6.

pub mod arm;
pub mod environment;
pub mod ft_sensor;
pub mod hand;
pub mod joint;
pub mod scenario;

pub use arm::{SimArm, SimArmSettings};
pub use environment::{Environment, Obstacle, Shape};
pub use ft_sensor::{FtSensor, FtSensorSettings};
pub use hand::{Hand, HandSettings};
pub use scenario::Scenario;
