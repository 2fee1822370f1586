//! The remote site as a Zenoh node: the control loop on its own thread at a
//! fixed rate, the simulated slave standing in for the robot, commands from
//! `<prefix>/master`, state to `<prefix>/slave`, presence as a liveliness
//! token `<prefix>/presence/remote`, and the slave's gains and start pose
//! answered on `<prefix>/info` (the session-start exchange).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use nalgebra::DVector;
use serde::Serialize;
use teleop_common::arm_io::{ArmIo, JointState};
use teleop_common::delay::DelaySettings;
use teleop_common::transport::{self, Receiver, Sender, SessionSettings};
use teleop_common::wire::{
    decode_master, encode_info, encode_slave, RejectCounts, INFO_LEN, SLAVE_LEN,
};
use teleop_common::{ChainSpec, Model};
use teleop_sim::{Environment, FtSensorSettings, Scenario, SimArm, SimArmSettings};

use crate::config::{ControllerKind, RemoteConfig};
use crate::node::RemoteNode;

/// Everything the remote node needs to start.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub config: RemoteConfig,
    pub urdf: PathBuf,
    pub base: Option<String>,
    pub tip: Option<String>,
    pub controller: Option<ControllerKind>,
    pub session: SessionSettings,
    pub prefix: String,
    /// Run length (s); None: until killed.
    pub duration: Option<f64>,
    pub delay: DelaySettings,
    /// Scenario whose walls stand in front of the simulated slave.
    pub scenario: Option<PathBuf>,
    /// Start configuration [slave7's home for the shipped slave, else mid-range].
    pub start: Option<DVector<f64>>,
}

/// What a run reports.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunSummary {
    pub ticks: u64,
    pub late_ticks: u64,
    pub max_consecutive_late: u64,
    /// The largest lateness of a tick (ms) and when it happened (s into the run).
    pub worst_lateness_ms: f64,
    pub worst_lateness_at_s: f64,
    pub holding_ticks: u64,
    pub contact_peak_n: f64,
    pub rejected: RejectCounts,
    /// Times a new operator session was accepted after silence.
    pub operator_restarts: u64,
    /// Largest tool displacement while holding, measured from 0.2 s into each
    /// hold (after the arm has stopped) to its end (m).
    pub hold_drift_max_m: f64,
    /// Largest distance the tool travelled after a hold began while it stopped (m).
    pub hold_stopping_max_m: f64,
    /// Longest time from the last fresh command to the first holding tick (s).
    pub hold_reaction_max_s: f64,
    /// Largest tool speed over the run (m/s): a jump shows here.
    pub tool_speed_max: f64,
    pub final_tool_position: [f64; 3],
    /// The slave port's passivity books (task joules) and the mode it ran in.
    pub passivity: teleop_common::passivity::PortEnergy,
    pub passivity_mode: &'static str,
    /// The largest reference offset the passivity controller accumulated (m).
    pub passivity_offset_max_m: f64,
}

/// Runs the node until the duration ends.
pub fn run(o: RunOptions) -> Result<RunSummary> {
    let model = Arc::new(
        Model::from_urdf_file(
            &o.urdf,
            &ChainSpec::new(o.base.as_deref(), o.tip.as_deref()),
        )
        .with_context(|| format!("loading {:?}", o.urdf))?,
    );
    let mut config = o.config.clone();
    if let Some(k) = o.controller {
        config.controller.kind = k;
    }
    let period = config.controller.period;
    let start = o.start.clone().unwrap_or_else(|| {
        if model.name == "slave7" {
            crate::lockstep::slave_home()
        } else {
            model.neutral_configuration()
        }
    });
    let mut node = RemoteNode::new(model.clone(), config, &start).map_err(anyhow::Error::msg)?;
    let settings = SimArmSettings {
        sensor: model
            .frame_index("slave_ft_sensor")
            .map(|_| FtSensorSettings::default()),
        ..Default::default()
    };
    let mut arm = SimArm::new(model.clone(), settings, Environment::default(), &start)
        .map_err(anyhow::Error::msg)?;
    if let Some(path) = &o.scenario {
        let sc = Scenario::from_file(path).map_err(anyhow::Error::msg)?;
        let tool = arm.tool_pose().translation.vector;
        arm.environment = sc.environment(&tool, arm.settings.tool_radius);
    }
    let session = transport::open(&o.session)?;
    let _presence =
        transport::declare_presence(&session, &format!("{}/presence/remote", o.prefix))?;
    let mut info = [0u8; INFO_LEN];
    encode_info(&node.info(arm.tool_pose()), &mut info);
    let _info = transport::serve(&session, &format!("{}/info", o.prefix), info.to_vec())?;
    let epoch = Instant::now();
    let clock = move || epoch.elapsed().as_secs_f64();
    let rx = Receiver::new(
        &session,
        &format!("{}/master", o.prefix),
        o.delay,
        0.05,
        clock,
        |b| decode_master(b).map(|m| (m, m.session, m.seq, m.time)),
    )?;
    let tx = Sender::new(&session, &format!("{}/slave", o.prefix))?;
    let mut state = JointState::zeros(model.nv());
    let mut summary = RunSummary::default();
    let mut bytes = [0u8; SLAVE_LEN];
    let mut hold_start: Option<(nalgebra::Vector3<f64>, f64)> = None;
    let mut hold_settled: Option<nalgebra::Vector3<f64>> = None;
    let mut last_fresh = f64::NEG_INFINITY;
    let mut was_holding = true;
    let mut rate = transport::RateLoop::new(epoch, period);
    loop {
        let now = rate.wait_next();
        if o.duration.is_some_and(|d| now >= d) {
            break;
        }
        if let Some((cmd, at)) = rx.take(now) {
            node.receive(&cmd, at);
            last_fresh = at;
        }
        let _ = arm.read_state(&mut state);
        let w = arm.read_wrist_wrench();
        let s = node.step(now, &state.q, &state.qd, w.as_ref());
        let _ = arm.write_torques(&node.controller.tau);
        arm.step(period);
        encode_slave(&s, &mut bytes);
        tx.send(&bytes);
        summary.ticks += 1;
        summary.holding_ticks += s.holding as u64;
        let p = s.pose.translation.vector;
        if s.holding {
            if !was_holding && last_fresh.is_finite() {
                summary.hold_reaction_max_s = summary.hold_reaction_max_s.max(now - last_fresh);
            }
            let (start_p, start_t) = *hold_start.get_or_insert((p, now));
            if now - start_t < 0.2 {
                summary.hold_stopping_max_m = summary.hold_stopping_max_m.max((p - start_p).norm());
            } else {
                let from = *hold_settled.get_or_insert(p);
                summary.hold_drift_max_m = summary.hold_drift_max_m.max((p - from).norm());
            }
        } else {
            hold_start = None;
            hold_settled = None;
        }
        was_holding = s.holding;
        summary.tool_speed_max = summary.tool_speed_max.max(s.twist.linear.norm());
        let d = &node.passivity_offset;
        summary.passivity_offset_max_m = summary
            .passivity_offset_max_m
            .max((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
        summary.contact_peak_n = summary
            .contact_peak_n
            .max(arm.contact.wrench_at_tool.force.norm());
    }
    summary.rejected = rx.counts();
    summary.late_ticks = rate.late_ticks;
    summary.max_consecutive_late = rate.max_consecutive_late;
    summary.worst_lateness_ms = rate.worst_lateness * 1e3;
    summary.worst_lateness_at_s = rate.worst_lateness_at;
    summary.operator_restarts = rx.mailbox.lock().map(|m| m.filter.restarts).unwrap_or(0);
    summary.final_tool_position = arm.tool_pose().translation.vector.into();
    summary.passivity = node.passivity;
    summary.passivity_mode = node.controller.config.passivity.mode.name();
    Ok(summary)
}
