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
use teleop_core::arm_io::JointState;
use teleop_core::{ChainSpec, Model};
use teleop_link::delay::DelaySettings;
use teleop_link::site_clock::SiteClock;
use teleop_link::transport::{self, ReceivePath, Receiver, Sender, SessionSettings};
use teleop_link::wire::{
    decode_master, encode_info, encode_slave, RejectCounts, INFO_LEN, SLAVE_LEN,
};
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
    /// Where and how to connect; its `prefix` is taken from `prefix` below.
    pub session: SessionSettings,
    pub prefix: String,
    /// Run length (s); None: until killed.
    pub duration: Option<f64>,
    pub delay: DelaySettings,
    /// Scenario whose walls stand in front of the simulated slave.
    pub scenario: Option<PathBuf>,
    /// Start configuration [slave7's home for the shipped slave, else mid-range].
    pub start: Option<DVector<f64>>,
    /// Rerun logging (off by default).
    pub viz: teleop_site::viz::VizSettings,
    /// Per-interval statistics (soak runs): `--stats FILE --stats-every S`.
    pub stats: teleop_site::interval_stats::StatsArgs,
    /// Scheduling of the control thread (`--realtime`, default: SCHED_FIFO when allowed).
    pub realtime: teleop_site::realtime::RealtimeArgs,
    /// Injected clock offset and drift, and a one-way cut of what this site receives.
    pub faults: teleop_link::site_clock::LinkFaults,
}

/// Names of the remote site's plots, in [`Sample::scalars`] order.
const PLOTS: [&str; 19] = [
    "tracking/position_error_mm",
    "tracking/orientation_error_deg",
    "forces/contact_force_n",
    "link/command_age_ms",
    "link/late_ticks",
    "link/rejected_messages",
    "link/holding",
    "passivity/passivity_observed_j",
    "passivity/passivity_energy_in_j",
    "passivity/passivity_energy_out_j",
    "passivity/passivity_yield_mm",
    "passivity/passivity_active",
    "tracking/tool_speed_mm_s",
    "redundancy/joint_limit_potential",
    "redundancy/elbow_tracking_potential",
    "redundancy/elbow_error_mm",
    "redundancy/elbow_obstacle_potential",
    "redundancy/force_transmission_ratio",
    "redundancy/velocity_transmission_ratio",
];

/// The environment's shapes as boxes for the viewer.
fn scene_boxes(env: &Environment) -> Vec<teleop_site::viz::SceneBox> {
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};
    use teleop_sim::environment::Shape;
    let quat = |r: &Rotation3<f64>| {
        let q = UnitQuaternion::from_rotation_matrix(r);
        [q.w, q.i, q.j, q.k]
    };
    env.obstacles
        .iter()
        .enumerate()
        .map(|(k, o)| match &o.shape {
            Shape::Plane { point, normal } => {
                let n = Vector3::from(*normal).normalize();
                let r = Rotation3::rotation_between(&Vector3::x(), &n).unwrap_or_else(|| {
                    Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
                });
                let c = Vector3::from(*point) - n * 0.005;
                teleop_site::viz::SceneBox {
                    name: format!("wall {k}"),
                    center: c.into(),
                    half_size: [0.005, 0.25, 0.25],
                    rotation: quat(&r),
                }
            }
            Shape::Box {
                center,
                half_extents,
                rpy,
            } => teleop_site::viz::SceneBox {
                name: format!("box {k}"),
                center: *center,
                half_size: *half_extents,
                rotation: quat(&Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2])),
            },
            Shape::Sphere { center, radius } => teleop_site::viz::SceneBox {
                name: format!("sphere {k}"),
                center: *center,
                half_size: [*radius; 3],
                rotation: [1.0, 0.0, 0.0, 0.0],
            },
        })
        .collect()
}

/// What a run reports.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunSummary {
    /// How the control thread was scheduled: `fifo 80`, `normal`, `normal (refused: …)`.
    pub scheduling: String,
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
    /// Longest time from the last fresh command to the first holding tick (s), on the wall
    /// clock: it includes any stall of this process at the moment the watchdog fires.
    pub hold_reaction_max_s: f64,
    /// The oldest command a following tick used (s): its age from its send
    /// time on the operator's clock, mapped onto this site's by the stream
    /// filter's offset estimate.
    pub followed_command_age_max_s: f64,
    /// This remote session's identity (the operator follows it).
    pub session: u32,
    /// What the command stream saw: counts, the operator clock's offset and
    /// drift as estimated here, operator restarts, messages cut.
    pub link: teleop_link::transport::StreamReport,
    /// With `--cut-after`: the cut's run time, the run time of the first
    /// holding tick and of the last following tick after it (s), and the
    /// contact force at the cut and its largest value after (N).
    pub cut: Option<teleop_link::site_clock::CutReport>,
    /// Arm I/O faults and the stop, if there was one.
    pub arm: crate::node::ArmReport,
    /// Ticks per controller fault (each held the slave, or ignored a reading).
    pub faults: crate::node::FaultCounts,
    /// The link's security, and whether it ran `--insecure`.
    pub security: String,
    pub insecure: bool,
    /// Largest tool speed over the run (m/s): a jump shows here.
    pub tool_speed_max: f64,
    /// Largest tool displacement from its start position in the run's first second (m):
    /// a restarted remote that moved toward an operator's old target shows here.
    pub start_displacement_max_m: f64,
    /// Largest rise of the contact force during a hold over its value when the
    /// hold began (N): a hold never pushes harder.
    pub hold_contact_rise_max_n: f64,
    pub final_tool_position: [f64; 3],
    /// Rerun: frames posed and samples the logging queue dropped.
    pub viz_frames: u64,
    pub viz_dropped: u64,
    /// The slave port's passivity books (task joules) and the mode it ran in.
    pub passivity: teleop_link::passivity::PortEnergy,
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
    let viz = teleop_site::viz::Viz::start(
        &o.viz,
        teleop_site::viz::SiteScene {
            site: "remote".into(),
            arm: "slave".into(),
            model: model.clone(),
            base_scale: 1.0,
            rgba: [230, 230, 235, 255],
            scalar_names: PLOTS.to_vec(),
            arrow_names: vec!["contact_force", "contact_torque"],
            boxes: scene_boxes(&arm.environment),
            elbow_frame: Some(node.controller.redundancy.elbow_frame),
            kinetic_energy: None,
        },
    )?;
    let mut sample = teleop_site::viz::Sample::default();
    let mut rejected_seen = 0u64;
    // The access-control policy covers this run's keys, whatever the settings say.
    let session = transport::open(&SessionSettings {
        prefix: o.prefix.clone(),
        ..o.session.clone()
    })?;
    let _presence =
        transport::declare_presence(&session, &format!("{}/presence/remote", o.prefix))?;
    let mut info = [0u8; INFO_LEN];
    encode_info(&node.info(arm.tool_pose()), &mut info);
    let _info = transport::serve(&session, &format!("{}/info", o.prefix), info.to_vec())?;
    let epoch = Instant::now();
    let clock = SiteClock::new(epoch, &o.faults);
    let rx = Receiver::new(
        &session,
        &format!("{}/master", o.prefix),
        ReceivePath {
            cut_after: o.faults.cut_after,
            ..ReceivePath::new(o.delay, clock)
        },
        |b| decode_master(b).map(|m| (m, m.session, m.seq, m.time)),
    )?;
    let tx = Sender::new(&session, &format!("{}/slave", o.prefix))?;
    let mut state = JointState::zeros(model.nv());
    let mut summary = RunSummary {
        session: node.session,
        security: o.session.security.describe(),
        insecure: o.session.security.insecure,
        cut: teleop_link::site_clock::CutReport::for_faults(&o.faults),
        ..Default::default()
    };
    let mut bytes = [0u8; SLAVE_LEN];
    let mut hold_start: Option<(nalgebra::Vector3<f64>, f64)> = None;
    let mut hold_settled: Option<nalgebra::Vector3<f64>> = None;
    let mut last_fresh = f64::NEG_INFINITY;
    let mut was_holding = true;
    let start_position = arm.tool_pose().translation.vector;
    let mut hold_contact_start = 0.0;
    // Last, so that every thread made above stays time-shared (threads
    // inherit their creator's policy; see teleop_site::realtime).
    summary.scheduling = teleop_site::realtime::enter(&o.realtime)?.label();
    eprintln!("remote site: control thread {}", summary.scheduling);
    let mut rate = teleop_site::rate_loop::RateLoop::new(epoch, period);
    let mut viz_samples = 0u64;
    let mut stats = teleop_site::interval_stats::IntervalStats::open("remote", &o.stats)?;
    loop {
        let t = rate.wait_next();
        if o.duration.is_some_and(|d| t >= d) {
            break;
        }
        let now = clock.at(t);
        if let Some(a) = rx.take(now) {
            node.receive(&a.msg, a.sent_here(), a.at);
            last_fresh = a.sent_here();
        }
        let s = node.tick(now, &mut arm, &mut state);
        arm.step(period);
        if !s.holding {
            summary.followed_command_age_max_s = summary
                .followed_command_age_max_s
                .max(node.command_age(now));
        }
        if let Some(c) = &mut summary.cut {
            c.tick(t, s.holding, arm.contact.wrench_at_tool.force.norm());
        }
        encode_slave(&s, &mut bytes);
        tx.send(&bytes);
        summary.ticks += 1;
        summary.holding_ticks += s.holding as u64;
        let p = s.pose.translation.vector;
        if t < 1.0 {
            summary.start_displacement_max_m = summary
                .start_displacement_max_m
                .max((p - start_position).norm());
        }
        let contact = arm.contact.wrench_at_tool.force.norm();
        if s.holding {
            if !was_holding {
                hold_contact_start = contact;
            }
            summary.hold_contact_rise_max_n = summary
                .hold_contact_rise_max_n
                .max(contact - hold_contact_start);
        }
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
        if let Some(st) = &mut stats {
            if !s.holding {
                let e = &node.controller.status.pose_error;
                st.track((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
            }
            if st.due(t) {
                st.emit_run(
                    t,
                    summary.ticks,
                    summary.holding_ticks,
                    &mut rate,
                    rx.try_counts(),
                );
            }
        }
        summary.tool_speed_max = summary.tool_speed_max.max(s.twist.linear.norm());
        let d = &node.passivity_offset;
        summary.passivity_offset_max_m = summary
            .passivity_offset_max_m
            .max((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
        summary.contact_peak_n = summary
            .contact_peak_n
            .max(arm.contact.wrench_at_tool.force.norm());
        if viz.wants(t) {
            viz_samples += 1;
            if viz_samples % 20 == 1 {
                if let Some(c) = rx.try_counts() {
                    rejected_seen = c.rejected() + c.other_sender;
                }
            }
            let st = &node.controller.status;
            sample.sim_time = t;
            sample.base = Some([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
            for i in 0..model.nv() {
                sample.q[i] = state.q[i];
            }
            let e = &st.pose_error;
            sample.target = (!s.holding).then(|| {
                let mut t = teleop_site::viz::pose7(&s.pose);
                for i in 0..3 {
                    t[i] += e[i];
                }
                t
            });
            let f = arm.contact.wrench_at_tool;
            let origin: [f64; 3] = p.into();
            sample.arrows[0] = teleop_site::viz::Arrow {
                origin,
                vector: (f.force * 0.01).into(),
                shown: arm.contact.active,
            };
            sample.arrows[1] = teleop_site::viz::Arrow {
                origin,
                vector: (f.torque * 0.1).into(),
                shown: arm.contact.active,
            };
            let d = &node.passivity_offset;
            let ov = &node.controller.redundancy.values;
            sample.elbow_target = node.elbow_target().map(|e| e.into());
            let values = [
                1e3 * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
                (e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
                    .sqrt()
                    .to_degrees(),
                f.force.norm(),
                if last_fresh.is_finite() {
                    1e3 * (now - last_fresh)
                } else {
                    f64::NAN
                },
                rate.late_ticks as f64,
                rejected_seen as f64,
                s.holding as u8 as f64,
                node.passivity.observed(),
                node.passivity.energy_in,
                node.passivity.energy_out,
                1e3 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
                s.passivity as u8 as f64,
                1e3 * s.twist.linear.norm(),
                ov.joint_limit_potential,
                ov.elbow_tracking_potential,
                1e3 * ov.elbow_error,
                ov.elbow_obstacle_potential,
                ov.force_transmission_ratio,
                ov.velocity_transmission_ratio,
            ];
            sample.scalars[..values.len()].copy_from_slice(&values);
            viz.offer(&sample);
        }
    }
    summary.link = rx.report();
    summary.rejected = summary.link.counts;
    summary.arm = node.arm;
    summary.faults = node.faults;
    if let Some(st) = &mut stats {
        // The last, partial interval.
        let now = epoch.elapsed().as_secs_f64();
        st.emit_run(
            now,
            summary.ticks,
            summary.holding_ticks,
            &mut rate,
            Some(summary.rejected),
        );
    }
    summary.viz_dropped = viz.dropped();
    summary.viz_frames = viz.finish()?;
    summary.late_ticks = rate.late_ticks;
    summary.max_consecutive_late = rate.max_consecutive_late;
    summary.worst_lateness_ms = rate.worst_lateness * 1e3;
    summary.worst_lateness_at_s = rate.worst_lateness_at;
    summary.operator_restarts = summary.link.restarts;
    summary.final_tool_position = arm.tool_pose().translation.vector.into();
    summary.passivity = node.passivity;
    summary.passivity_mode = node.controller.config.passivity.mode.name();
    Ok(summary)
}
