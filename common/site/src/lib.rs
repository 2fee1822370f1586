//! The site runtime of the teleoperation stack: what both site programs
//! run on, and nothing the control laws need.
//!
//! - [`cli`]: the command-line groups both programs flatten, each flag once.
//! - [`config_file`]: reading and checking TOML configuration.
//! - [`shipped`]: the repository's configuration and robots, found on disk
//!   or embedded, so the programs run from any folder.
//! - [`site_loop`]: the fixed-rate loop of both programs, tick then
//!   bookkeeping; [`rate_loop`]: its clock; [`realtime`]: SCHED_FIFO
//!   for the control thread.
//! - [`phase_lock`]: the remote's tick locked to the commands' arrival,
//!   and the allocation-free duration histograms of the summaries.
//! - [`handover`]: the control thread's schedule and bounded queue to the
//!   threads that publish what it computed (the viewer, ROS 2).
//! - [`ros2`]: the sites' ROS 2 topics (`--ros2`), published off the
//!   control thread in rmw_zenoh's format.
//! - [`interval_stats`]: per-interval statistics of long runs.
//! - [`logging`]: diagnostics through `tracing` (`RUST_LOG`).
//! - [`viz`] (feature `viz`): the Rerun logger of both arms.

pub mod cli;
pub mod config_file;
pub mod handover;
pub mod interval_stats;
pub mod logging;
pub mod phase_lock;
pub mod rate_loop;
pub mod realtime;
pub mod ros2;
pub mod shipped;
pub mod site_loop;
#[cfg(feature = "viz")]
pub mod viz;
