//! The test-support crate: the lock-step harness (both sites' own ticks,
//! both simulated arms and the operator's hand stepped on one simulated
//! clock, with an in-memory link that carries the same messages the network
//! carries), the delay study built on it, the process helpers the cross-site
//! tests start the programs with, and a latency-stepping TCP proxy. The
//! sites do not depend on each other; only this crate sees both.
//!
//! - [`harness`]: [`CoupledRun`], its [`Setup`], the in-memory [`Link`] and
//!   the run's [`Summary`];
//! - [`delay_study`]: the wall held against delay ([`delay_run`], [`loop_run`]);
//! - [`transparency`]: what the operator feels (Z_t against Z_e, side effects);
//! - [`process`]: [`SiteProcess`], the demo runner, skips, free endpoints;
//! - [`latency_proxy`]: the [`LatencyStepProxy`];
//! - [`pairs`], [`ros2_peer`], [`tick_rig`]: the pair matrix, a ROS 2
//!   driver peer, the remote tick's benchmark rig;
//! - [`pki`]: certificates made at test time.

pub mod delay_study;
pub mod franka_sim;
pub mod harness;
pub mod latency_proxy;
pub mod pairs;
pub mod pki;
pub mod process;
pub mod ros2_peer;
pub mod tick_rig;
pub mod transparency;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::DVector;
use remote_site::RemoteConfig;
use teleop_core::{ChainSpec, Model};
use teleop_sim::Scenario;

pub use delay_study::*;
pub use harness::*;
pub use latency_proxy::LatencyStepProxy;
pub use process::*;

/// The repository's root folder.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn load(urdf: &str) -> Arc<Model> {
    Arc::new(Model::from_urdf_file(repo().join(urdf), &ChainSpec::default()).expect("shipped URDF"))
}

pub fn scenario(name: &str) -> Scenario {
    Scenario::from_file(&repo().join("config/scenarios").join(format!("{name}.toml")))
        .expect("shipped scenario")
}

/// The impedance stiffness the remote-site program serves for the shipped
/// slave and configuration: derived at its chosen start, as the program does.
pub fn served_slave_stiffness() -> [f64; 6] {
    let remote =
        RemoteConfig::from_file(&repo().join("config/remote.toml")).expect("config/remote.toml");
    remote_site::arm_setup::SlaveSetup::resolve(&load("robots/slave7.urdf"), &remote, None)
        .expect("the shipped slave")
        .gains
        .impedance
        .stiffness
}

/// The tracking bound the program tests hold at the operator's hand: the
/// task-frame error over the position scale s (which the operator now
/// derives from the two reaches, 2.24 for the shipped pair), against the
/// 5 mm these tests held in the task frame at the hand-set s = 1.5.
pub const HAND_TRACKING_BOUND: f64 = 5e-3 / 1.5;

/// An operator summary's tracking error at the hand (m): its task-frame
/// RMS over its position scale.
pub fn hand_tracking(o: &OperatorSummary) -> f64 {
    o.tracking_rms_m / o.position_scale
}

/// Start configuration of master6: handle in front, wrist level.
pub fn master_home() -> DVector<f64> {
    DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
}
