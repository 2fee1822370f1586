//! The operator site: the probe-method master controller of report §3.2,
//! the map between dissimilar arms with clutch, and the node that ties them
//! to the messages exchanged with the remote site.

pub mod adaptive;
pub mod arm_setup;
#[cfg(feature = "site")]
pub mod cli;
pub mod config;
pub mod coupling;
#[cfg(feature = "site")]
pub mod demo;
#[cfg(feature = "site")]
pub mod device;
#[cfg(feature = "site")]
pub mod haptic;
pub mod mapping;
pub mod master;
pub mod node;
#[cfg(feature = "site")]
pub mod run;
#[cfg(feature = "site")]
pub mod telemetry;

pub use config::{check_coupling, OperatorConfig};
pub use mapping::TaskMap;
pub use master::{MappedSlave, ProbeMaster};
pub use node::{OperatorInput, OperatorNode, OperatorTick};
