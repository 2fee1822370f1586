//! The operator site as a Zenoh node: the master arm behind [`ArmIo`] (the
//! simulated one with the simulated operator's hand on it), the site loop at
//! a fixed rate, commands to `<prefix>/master`, slave state from
//! `<prefix>/slave`, presence as `<prefix>/presence/operator/<session>`. At start it
//! asks the remote site's `<prefix>/info` for the slave's gains (eq. 3.15 is
//! checked against them).
//!
//! Each period: [`OperatorNode::tick`] (the only copy of the tick), the
//! send, then [`Telemetry::observe`] (the bookkeeping).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use nalgebra::DVector;
use serde::Serialize;
use teleop_core::arm_io::{ArmIo, HandleState, HapticDevice, JointState};
use teleop_core::{ChainSpec, Model};
use teleop_link::delay::DelaySettings;
use teleop_link::messages::SlaveInfo;
use teleop_link::site_clock::SiteClock;
use teleop_link::transport::{self, ReceivePath, Receiver, Sender, SessionSettings};
use teleop_link::wire::{decode_info, decode_slave, encode_master, RejectCounts, MASTER_LEN};
use teleop_sim::{Environment, Scenario, SimArm, SimArmSettings, SimMaster};
use teleop_site::phase_lock::Distribution;
use teleop_site::ros2::{Ros2, Ros2Sample, Ros2Topics};
use teleop_site::site_loop::{LoopSummary, SiteLoop};

use crate::device::{Device, DeviceStatus};

use crate::arm_setup::{
    check_engageable, limit_alpha, limit_alpha_device, map_to_slave, MasterArm, SlaveGeometry,
};
use crate::config::{ArmDriver, OperatorConfig};
use crate::node::OperatorNode;
use crate::telemetry::{OperatorPlots, Telemetry, LIAPUNOV_TOTAL, MASTER_KINETIC};
use teleop_core::arm_defaults::Workspace;

#[derive(Clone, Debug)]
pub struct RunOptions {
    pub config: OperatorConfig,
    pub urdf: PathBuf,
    pub chain: ChainSpec,
    /// The slave's task gains K_ps, K_vs (for eq. 3.15), when given locally;
    /// None: asked from the remote site's `<prefix>/info` at session start.
    pub slave_gains: Option<([f64; 6], [f64; 6])>,
    /// How long to wait for the remote site's answer at start (s).
    pub info_timeout: f64,
    /// What the simulated operator does [a hand at rest on the handle].
    pub scenario: Option<Scenario>,
    /// Where and how to connect; its `prefix` is taken from `prefix` below.
    pub session: SessionSettings,
    pub prefix: String,
    /// Run length (s) [the scenario's; none: until killed].
    pub duration: Option<f64>,
    pub delay: DelaySettings,
    /// Rerun logging (off by default).
    pub viz: teleop_site::viz::VizSettings,
    /// Per-interval statistics (soak runs): `--stats FILE --stats-every S`.
    pub stats: teleop_site::interval_stats::StatsArgs,
    /// Scheduling of the control thread (`--realtime`, default: SCHED_FIFO when allowed).
    pub realtime: teleop_site::realtime::RealtimeArgs,
    /// Injected clock offset and drift, and a one-way cut of what this site receives.
    pub faults: teleop_link::site_clock::LinkFaults,
    /// A person's input moving the simulated hand (`--device`).
    pub device: crate::device::Device,
    pub twist_scale: f64,
    pub key_step: f64,
    /// How fast a device moves the hand's intent (m/s).
    pub intent_speed: f64,
}

/// The master: an arm behind [`ArmIo`], or a Cartesian haptic device.
enum Front {
    Arm(Box<dyn ArmIo + Send>),
    Haptic(Box<crate::haptic::Ros2Device>, HandleState),
}

impl Front {
    fn failure(&self) -> Option<&str> {
        match self {
            Front::Arm(a) => a.failure(),
            Front::Haptic(d, _) => d.failure(),
        }
    }

    fn clutch_open(&mut self) -> bool {
        match self {
            Front::Arm(a) => a.read_switches().is_some_and(|s| !s.clutch_closed),
            Front::Haptic(d, _) => d.read_switches().is_some_and(|s| !s.clutch_closed),
        }
    }
}

/// The master arm the configuration names.
fn open_arm(
    o: &RunOptions,
    model: &Arc<Model>,
    start: &DVector<f64>,
    input: Option<Box<dyn teleop_sim::HandInput>>,
) -> Result<Box<dyn ArmIo + Send>> {
    match o.config.arm.driver {
        ArmDriver::Sim => {
            let arm = SimArm::new(
                model.clone(),
                SimArmSettings::default(),
                Environment::default(),
                start,
            )?;
            let (h, why) = arm.physics_step_limit();
            tracing::info!(
                "operator site: simulated master, physics step ≤ {:.1} µs ({})",
                h * 1e6,
                why.describe()
            );
            let master = SimMaster::new(arm, o.scenario.clone());
            Ok(Box::new(match input {
                Some(i) => master.with_input(i, o.intent_speed),
                None => master,
            }))
        }
        ArmDriver::Mujoco => anyhow::bail!(
            "arm.driver = \"mujoco\": the MuJoCo plant is the remote site's slave; the master is `sim` or a device (`--device`)"
        ),
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct RunSummary {
    /// The loop: scheduling, ticks, late ticks.
    #[serde(flatten)]
    pub run: LoopSummary,
    /// Ticks with a fresh slave state.
    pub linked_ticks: u64,
    pub tracking_rms_m: f64,
    pub tracking_max_m: f64,
    pub contact_peak_n: f64,
    pub felt_peak_n: f64,
    /// The force loop's round trip: from a command's tick to the tick that
    /// uses the state answering it (this site's clock), p50 and p99 of
    /// `round_trip` below.
    pub round_trip_p50_ms: f64,
    pub round_trip_p99_ms: f64,
    pub round_trip: Distribution,
    /// From a command's tick to the answering state's arrival here.
    pub round_trip_at_arrival: Distribution,
    /// How long each new state waited here for this site's tick (the
    /// operator's phase to the remote's).
    pub state_wait: Distribution,
    /// How long each command waited at the remote for its tick, as the
    /// remote's states echo it (the remote's phase lock, seen from here).
    pub remote_command_wait: Distribution,
    pub rejected: RejectCounts,
    /// Rerun: frames posed and samples the logging queue dropped.
    pub viz_frames: u64,
    pub viz_dropped: u64,
    /// ROS 2 publishing (`--ros2`): samples published and dropped.
    pub ros2: teleop_site::ros2::Ros2Report,
    /// The slave gains the master's were derived from and checked against
    /// (eq. 3.15), and where they came from (`remote` or a file).
    pub slave_stiffness: [f64; 6],
    pub slave_damping: [f64; 6],
    pub slave_gains_from: String,
    /// s in use (task metres per master metre) and α of eq. 3.15.
    pub position_scale: f64,
    pub alpha: f64,
    /// The master port's passivity books (task joules) and the mode it ran in.
    pub passivity: teleop_link::passivity::PortEnergy,
    pub passivity_mode: &'static str,
    /// Ticks on which the passivity controllers were requested.
    pub passivity_active_ticks: u64,
    /// Remote restarts noticed (a new remote session), each re-checked
    /// against eq. 3.15 and re-indexed before the slave followed again.
    pub remote_restarts: u64,
    /// The remote session followed at the end, and why a new session's gains
    /// were refused, if they were.
    pub remote_session: Option<u32>,
    pub coupling_refused: Option<String>,
    /// The oldest slave state an engaged command was based on (s), its age
    /// from its send time on the remote's clock, mapped onto this site's.
    pub engaged_state_age_max_s: f64,
    /// What the slave-state stream saw: counts, the remote clock's offset and
    /// drift as estimated here, restarts, messages cut.
    pub link: teleop_link::transport::StreamReport,
    /// The four-timestamp estimate of the remote's clock offset and both one-way delays.
    pub clock_sync: crate::node::ClockSync,
    /// Times the map was indexed on the slave's pose: each after a silence
    /// keeps whatever tracking error the slave had then as an offset.
    pub reindexes: u64,
    /// With `--cut-after`: when commands stopped engaging the slave.
    pub cut: Option<teleop_link::site_clock::CutReport>,
    /// What the master's interface reported (a tick without a state sends
    /// no command), and the stop if there was one.
    pub arm: teleop_core::arm_io::ArmReport,
    /// Adaptive impedance (report §3.3), when it ran: per phase of the
    /// scenario's hand stiffness, the true value, the estimate, the slave's.
    pub adaptive: Option<crate::adaptive::AdaptiveSummary>,
    /// A Cartesian haptic device as the master (`--device ros2`): its streams and what the ticks saw.
    pub device: Option<crate::haptic::DeviceReport>,
    /// Remote sessions other than the followed one that appeared on the
    /// prefix during the run (each refuses this operator's commands).
    pub other_remotes_seen: u64,
    /// `--device ros2-twist`: Twists refused (not finite, or beyond `device::MAX_TWIST`).
    pub twists_refused: Option<u64>,
    /// The link's security, and whether it ran `--insecure`.
    pub security: String,
    pub insecure: bool,
}

/// Fetches `<prefix>/info` off the control thread: the loop hands a session
/// over and later takes the answer with `try_recv` (it never waits).
fn info_worker(
    session: transport::Session,
    key: String,
    timeout: std::time::Duration,
) -> (
    std::sync::mpsc::Sender<u32>,
    std::sync::mpsc::Receiver<Result<SlaveInfo>>,
) {
    let (ask, asked) = std::sync::mpsc::channel::<u32>();
    let (reply, replies) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("info".into())
        .spawn(move || {
            while let Ok(want) = asked.recv() {
                // Answers of an older session are skipped: ask until the wanted one replies.
                let start = std::time::Instant::now();
                let answer = loop {
                    match transport::fetch(&session, &key, timeout, decode_info) {
                        Ok(i) if i.session == want => break Ok(i),
                        Ok(_) if start.elapsed() < timeout => {
                            std::thread::sleep(std::time::Duration::from_millis(50))
                        }
                        Ok(i) => {
                            break Err(anyhow::anyhow!(
                                "`{key}` answered for session {:08x}, not {want:08x}",
                                i.session
                            ))
                        }
                        Err(e) => break Err(e.into()),
                    }
                };
                if reply.send(answer).is_err() {
                    return;
                }
            }
        })
        .expect("spawn the info thread");
    (ask, replies)
}

/// Runs the site until the duration ends.
pub fn run(mut o: RunOptions) -> Result<RunSummary> {
    let model = Arc::new(teleop_site::shipped::load_model(&o.urdf, &o.chain)?);
    let haptic = o.device == Device::Ros2;
    let master = MasterArm::resolve(&model, &o.config)
        .map_err(|e| anyhow::anyhow!("{}: {e}", o.urdf.display()))?;
    let master_workspace = if haptic {
        let d = &o.config.device;
        tracing::info!(
            "operator site: the master is a haptic device (ROS 2), workspace centre {:?} m, radius {} m, force ≤ {} N, moment ≤ {} N·m",
            d.workspace_center,
            d.workspace_radius,
            d.force_limit,
            d.torque_limit
        );
        Workspace {
            shoulder: d.workspace_center.into(),
            reach: d.workspace_radius,
        }
    } else {
        tracing::info!(
            "operator site: master `{}`, {} joints from {} to {}:\n{master}",
            model.name,
            model.nv(),
            model.base_link,
            model.tip_link
        );
        master.workspace
    };
    // The access-control policy covers this run's keys, whatever the settings say.
    let mut settings = SessionSettings {
        prefix: o.prefix.clone(),
        ..o.session.clone()
    };
    settings.security.grants = ros2_grants(&o)?;
    let session = transport::open(&settings)?;
    // The slave's desired inertia M_d (for the Liapunov plot): known when
    // the remote site says it at session start.
    let (stiffness, damping, slave_inertia, slave_workspace, gain_bounds) = match o.slave_gains {
        Some((k, d)) => (k, d, None, None, Default::default()),
        None => {
            let key = format!("{}/info", o.prefix);
            let info = transport::fetch(
                &session,
                &key,
                std::time::Duration::from_secs_f64(o.info_timeout),
                decode_info,
            )?;
            tracing::info!(
                "operator site: slave gains from `{key}` (remote session {:08x}): K_ps {}, K_vs {}",
                info.session,
                numbers(info.stiffness.as_slice()),
                numbers(info.damping.as_slice())
            );
            (
                info.stiffness.into(),
                info.damping.into(),
                Some((<[f64; 6]>::from(info.inertia), info.session)),
                Some(SlaveGeometry {
                    workspace: Workspace {
                        shoulder: info.shoulder,
                        reach: info.reach,
                    },
                    tool_start: info.start_pose.translation.vector,
                }),
                info.gain_bounds,
            )
        }
    };
    if o.config.adaptive.mode == crate::adaptive::AdaptiveMode::Apply && !gain_bounds.accepts {
        anyhow::bail!(
            "adaptive.mode apply: the remote's slave law takes no gain requests (position_position and hybrid derive their joint gains once); use `--adaptive estimate`, or run the remote with `--controller impedance`"
        );
    }
    let pair = map_to_slave(&mut o.config, &master_workspace, slave_workspace.as_ref());
    tracing::info!(
        "operator site: map to the slave:\n{}",
        pair.describe(&o.config)
    );
    if let Some(g) = &slave_workspace {
        check_engageable(&o.config, g).map_err(|e| anyhow::anyhow!("operator site: {e}"))?;
    }
    let limited = match haptic {
        true => limit_alpha_device(&mut o.config, &stiffness, &damping),
        false => limit_alpha(&mut o.config, &model, &master.start, &stiffness, &damping),
    };
    match limited {
        (alpha, Some(configured)) => tracing::info!(
            "operator site: α = {alpha:.5} (the configured {configured} would make the master's coupling chatter on this arm)"
        ),
        (alpha, None) => tracing::info!("operator site: α = {alpha}"),
    }
    // Eq. 3.15 is checked here against the slave's own gains: a mismatch is refused.
    let mut node = OperatorNode::new(model.clone(), o.config.clone(), &stiffness, &damping)?;
    node.set_gain_bounds(&gain_bounds);
    if let Some((_, remote_session)) = slave_inertia {
        node.set_remote_session(remote_session);
    }
    let expected_remote = slave_inertia.map(|(_, s)| s);
    let slave_inertia = slave_inertia.map(|(m, _)| m);
    let (ask_info, infos) = info_worker(
        session.clone(),
        format!("{}/info", o.prefix),
        std::time::Duration::from_secs_f64(o.info_timeout),
    );
    let mut info_asked: Option<u32> = None;
    let mut keyboard = None;
    let mut twist_refused = None;
    let input: Option<Box<dyn teleop_sim::HandInput>> = match o.device {
        Device::Sim | Device::Ros2 => None,
        Device::Ros2Twist => {
            let t = crate::device::TwistInput::start(&session, &o.config.ros2, o.twist_scale)?;
            twist_refused = Some(t.refused());
            Some(Box::new(t))
        }
        Device::Keyboard => {
            let (input, ui) = crate::device::KeyboardUi::start(o.key_step)?;
            keyboard = Some(ui);
            Some(Box::new(input))
        }
    };
    let mut front = match haptic {
        true => Front::Haptic(
            Box::new(crate::haptic::Ros2Device::start(
                &session,
                &o.config.ros2,
                &o.config.device,
                o.config.period.0,
            )?),
            HandleState::default(),
        ),
        false => Front::Arm(open_arm(&o, &model, &master.start, input)?),
    };
    // A haptic device has no arm to draw: the scene keeps the frames, not the meshes.
    let drawn = match haptic {
        true => {
            let mut m = (*model).clone();
            m.visuals.clear();
            Arc::new(m)
        }
        false => model.clone(),
    };
    let viz = teleop_site::viz::Viz::start(
        &o.viz,
        teleop_site::viz::SiteScene {
            site: "operator".into(),
            arm: "master".into(),
            model: drawn,
            base_scale: o.config.mapping.scale(),
            rgba: [90, 140, 230, 200],
            scalar_names: OperatorPlots::names(),
            arrow_names: vec!["reflected_force", "felt_force"],
            boxes: Vec::new(),
            elbow_frame: None,
            kinetic_energy: OperatorPlots::index(MASTER_KINETIC)
                .filter(|_| !haptic)
                .map(|index| teleop_site::viz::KineticEnergyPlot {
                    index,
                    add_to: OperatorPlots::index(LIAPUNOV_TOTAL),
                }),
        },
    )?;
    let _presence = transport::declare_presence(
        &session,
        &transport::presence_key(&o.prefix, "operator", node.session),
    )?;
    // One remote per prefix: a second is refused at start, watched after.
    let remotes = transport::present(
        &session,
        &o.prefix,
        "remote",
        std::time::Duration::from_millis(500),
    )?;
    if remotes.len() > 1 {
        let list: Vec<String> = remotes.iter().map(|s| format!("{s:08x}")).collect();
        anyhow::bail!(
            "{} remote sites are on prefix `{}` (sessions {}): an operator drives one; give each cell its own --prefix",
            remotes.len(),
            o.prefix,
            list.join(", ")
        );
    }
    let remote_watch = transport::PresenceWatch::start(
        &session,
        &o.prefix,
        "remote",
        expected_remote.or(remotes.first().copied()),
    )?;
    let clock = SiteClock::new(Instant::now(), &o.faults);
    let rx = Receiver::new(
        &session,
        &format!("{}/slave", o.prefix),
        ReceivePath {
            cut_after: o.faults.cut_after,
            ..ReceivePath::new(o.delay, clock)
        },
        |b| decode_slave(b).map(|s| (s, s.session, s.seq, s.time)),
    )?;
    let tx = Sender::new(&session, &format!("{}/master", o.prefix))?;
    let ros2 = Ros2::start(
        &session,
        &o.config.ros2,
        Ros2Topics {
            node: "teleop_operator".into(),
            arm: "master".into(),
            model: model.clone(),
            pose_topic: "master/handle_pose".into(),
            wrench_topic: "operator/felt_wrench".into(),
            joints: !haptic,
        },
    )?;
    let mut ros2_sample = Ros2Sample::default();
    node.expected_round_trip = 2e-3 * o.delay.delay_ms;
    let mut state = JointState::zeros(model.nv());
    let mut telemetry = Telemetry::new(
        RunSummary {
            position_scale: o.config.mapping.scale(),
            alpha: o.config.master.alpha,
            slave_stiffness: stiffness,
            slave_damping: damping,
            slave_gains_from: if o.slave_gains.is_some() {
                "file"
            } else {
                "remote"
            }
            .into(),
            security: o.session.security.describe(),
            insecure: o.session.security.insecure,
            cut: teleop_link::site_clock::CutReport::for_faults(&o.faults),
            ..Default::default()
        },
        slave_inertia,
    );
    let mut bytes = [0u8; MASTER_LEN];
    let duration = o.duration.or(o.scenario.as_ref().map(|s| s.duration));
    let period = o.config.period.0;
    let mut site = SiteLoop::start("operator", period, clock, duration, &o.stats, &o.realtime)?;
    let mut phases = crate::adaptive::PhaseLog::new(
        &o.scenario
            .as_ref()
            .map(|s| s.hand_stiffness_phases())
            .unwrap_or_default(),
    );
    // The status line's 10 Hz, and the last tick a slave state arrived.
    let (mut shown, mut last_state) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    while let Some(tick) = site.wait_tick() {
        // The tick.
        let arrival = rx.take(tick.now);
        let out = match &mut front {
            Front::Arm(arm) => node.tick(tick.now, arrival.as_ref(), arm.as_mut(), &mut state),
            Front::Haptic(device, handle) => {
                device.at(tick.t);
                node.tick_device(tick.now, arrival.as_ref(), device.as_mut(), handle)
            }
        };
        if let Some(cmd) = &out.command {
            encode_master(cmd, &mut bytes);
            tx.send(&bytes);
        }
        if let Some(why) = front.failure() {
            anyhow::bail!("master ({}): {why}", model.name);
        }
        if let Some(a) = &node.adaptive {
            phases.record(tick.t, a.estimator.stiffness(), a.acknowledged);
        }
        // A new remote session: its gains are fetched off this thread and checked here.
        match (node.needs_info(), o.slave_gains) {
            (Some(want), Some((k, d))) => {
                // Refused gains are kept in `coupling_refused`: the slave stays disengaged.
                node.confirm_remote(want, &k, &d).ok();
            }
            (Some(want), None) if info_asked != Some(want) && ask_info.send(want).is_ok() => {
                info_asked = Some(want);
                tracing::info!("operator site: new remote session {want:08x}; asking its gains");
            }
            _ => {}
        }
        if let Ok(answer) = infos.try_recv() {
            info_asked = None;
            confirm(&mut node, answer);
        }
        // The bookkeeping.
        let tracking = telemetry.observe(
            tick,
            out.command.as_ref(),
            arrival.is_some(),
            out.echo.as_ref(),
            &node,
            &state,
            site.rate.late_ticks,
            &viz,
            || rx.try_counts().map(|c| c.rejected()),
        );
        if let Some(e) = tracking {
            site.track(e);
        }
        if let Some(k) = &keyboard {
            if k.quit() {
                break;
            }
            if arrival.is_some() {
                last_state = tick.t;
            }
            if tick.t - shown >= 0.1 {
                shown = tick.t;
                k.show(&DeviceStatus {
                    t: tick.t,
                    felt_n: node.master.status.felt.force.norm(),
                    linked: tick.t - last_state < 0.1,
                    engaged: out.command.as_ref().is_some_and(|c| c.engaged),
                    clutch_open: front.clutch_open(),
                });
            }
        }
        if ros2.wants(tick.t) {
            let m = &node.master;
            ros2_sample.set(
                tick.t,
                &state.q,
                &state.qd,
                &m.tau,
                &m.status.handle_pose,
                &m.status.felt,
            );
            ros2.offer(&ros2_sample);
        }
        site.observed(tick.t, telemetry.holding_ticks, || rx.try_counts());
    }
    telemetry.finish();
    let holding_ticks = telemetry.holding_ticks;
    let mut summary = telemetry.summary;
    summary.link = rx.report();
    summary.rejected = summary.link.counts;
    summary.run = site.finish(holding_ticks, summary.rejected);
    summary.remote_restarts = node.remote_restarts;
    summary.remote_session = node.last_slave().map(|s| s.session);
    summary.coupling_refused = node.coupling_refused.clone();
    summary.clock_sync = node.clock;
    summary.reindexes = node.reindexes;
    summary.arm = node.arm;
    summary.ros2 = ros2.finish();
    summary.other_remotes_seen = remote_watch.others();
    summary.twists_refused = twist_refused.map(|c| c.load(std::sync::atomic::Ordering::Relaxed));
    if let Front::Haptic(device, _) = front {
        summary.device = Some(device.finish(node.device));
    }
    drop(keyboard);
    summary.viz_dropped = viz.dropped();
    summary.viz_frames = viz.finish()?;
    summary.passivity = node.master.passivity;
    summary.passivity_mode = node.config.passivity.mode.name();
    summary.adaptive = node.adaptive.as_ref().map(|a| {
        phases.summary(
            node.config.adaptive.mode,
            a.scheduler.paid,
            a.scheduler.cut_rises,
        )
    });
    Ok(summary)
}

/// The keys outside the prefix this run uses, for the access-control policy
/// (`--peer-identity`): the site's ROS 2 topics (watched), and a device's or
/// a Twist stream's topics (published by `[device] identity` alone). Without
/// that identity a device is refused here, naming the setting: under access
/// control it would never be heard.
fn ros2_grants(o: &RunOptions) -> Result<Vec<teleop_link::security::Grant>> {
    let security = &o.session.security;
    if security.peer_identity.is_none() {
        return Ok(Vec::new());
    }
    let ros2 = &o.config.ros2;
    let mut grants = Vec::new();
    if ros2.enabled {
        anyhow::ensure!(
            security.observers,
            "--ros2 with --no-observers: under access control nobody could watch the ROS 2 topics; drop one of them"
        );
        grants.push(ros2.watch_grant());
    }
    let topics: Vec<String> = match o.device {
        Device::Ros2 => ["pose", "twist", "enable", "wrench_command"]
            .iter()
            .map(|t| format!("{}/{t}", o.config.device.topics))
            .collect(),
        Device::Ros2Twist => vec!["cmd_vel".into()],
        Device::Sim | Device::Keyboard => Vec::new(),
    };
    if !topics.is_empty() {
        let Some(id) = &o.config.device.identity else {
            anyhow::bail!(
                "--device {} under --peer-identity: access control lets only the remote site publish here, so the device's driver would never be heard; set `[device] identity` to the driver's certificate common name (or user name), e.g. `remote-site certs --observer driver` makes one",
                if o.device == Device::Ros2 { "ros2" } else { "ros2-twist" }
            );
        };
        let names: Vec<&str> = topics.iter().map(String::as_str).collect();
        grants.push(ros2.input_grant(id, &names));
    }
    Ok(grants)
}

/// Checks a new remote session's gains against eq. 3.15 (the worker's answer).
fn confirm(node: &mut OperatorNode, answer: Result<SlaveInfo>) {
    match answer {
        Ok(i) => {
            node.set_gain_bounds(&i.gain_bounds);
            let checked = node.confirm_remote(i.session, &i.stiffness.into(), &i.damping.into());
            match checked {
                Ok(()) => tracing::info!(
                    "operator site: remote session {:08x} checked (eq. 3.15); re-indexing",
                    i.session
                ),
                Err(e) => tracing::warn!(
                    "operator site: remote session {:08x} refused, the slave stays disengaged: {e}",
                    i.session
                ),
            }
        }
        Err(e) => tracing::warn!("operator site: {e:#}"),
    }
}

/// Numbers as `[a, b, c]`, for messages.
fn numbers(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    format!("[{}]", items.join(", "))
}
