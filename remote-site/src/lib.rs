//! The remote site: the slave controllers of report §4, the redundancy
//! resolution of report §2 (Table 1), safety checks, and the Table 2 analysis.

pub mod arm_setup;
#[cfg(feature = "site")]
pub mod cli;
pub mod config;
pub mod controller;
mod faults;
#[cfg(feature = "site")]
pub mod franka;
pub mod lockstep;
pub mod node;
pub mod redundancy;
#[cfg(feature = "site")]
pub mod run;
pub mod table2;
#[cfg(feature = "site")]
pub mod telemetry;

pub use config::{ControllerKind, RemoteConfig};
pub use controller::{ControllerStatus, Fault, SlaveController, SlaveReference};
