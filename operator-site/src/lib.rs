//! The operator site: the probe-method master controller of report §3.2,
//! the map between dissimilar arms with clutch, and the node that ties them
//! to the messages exchanged with the remote site.
//!
//! - [`master`]: the control laws (probe, mapping, coupling, adaptive);
//! - [`io`]: the master as one type over an arm or a device, and the inputs;
//! - [`node`]: the tick, and the remote-session handshake;
//! - the program: [`config`], [`arm_setup`], [`cli`], [`run`], [`demo`],
//!   [`telemetry`].

pub mod arm_setup;
#[cfg(feature = "site")]
pub mod cli;
pub mod config;
#[cfg(feature = "site")]
pub mod demo;
pub mod io;
pub mod master;
pub mod node;
pub mod progress;
#[cfg(feature = "site")]
pub mod run;
#[cfg(feature = "site")]
pub mod telemetry;

pub use config::{check_coupling, OperatorConfig};
pub use io::MasterIo;
pub use master::{MappedSlave, ProbeMaster, TaskMap};
pub use node::{OperatorInput, OperatorNode, OperatorTick};
