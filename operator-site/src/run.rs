//! The operator site as a Zenoh node: the master (simulated, with the
//! operator's hand following a scenario) on a fixed-rate loop, commands to
//! `<prefix>/master`, slave state from `<prefix>/slave`, presence as
//! `<prefix>/presence/operator`. At start it asks the remote site's
//! `<prefix>/info` for the slave's gains (eq. 3.15 is checked against them).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use nalgebra::DVector;
use serde::Serialize;
use teleop_core::arm_io::{ArmIo, JointState};
use teleop_core::{ChainSpec, Model};
use teleop_link::delay::DelaySettings;
use teleop_link::site_clock::SiteClock;
use teleop_link::transport::{self, ReceivePath, Receiver, Sender, SessionSettings};
use teleop_link::wire::{decode_info, decode_slave, encode_master, RejectCounts, MASTER_LEN};
use teleop_sim::{Environment, Hand, Scenario, SimArm, SimArmSettings};

use crate::config::OperatorConfig;
use crate::node::{OperatorInput, OperatorNode};

#[derive(Clone, Debug)]
pub struct RunOptions {
    pub config: OperatorConfig,
    pub urdf: PathBuf,
    pub base: Option<String>,
    pub tip: Option<String>,
    /// The slave's task gains K_ps, K_vs (for eq. 3.15), when given locally;
    /// None: asked from the remote site's `<prefix>/info` at session start.
    pub slave_gains: Option<([f64; 6], [f64; 6])>,
    /// How long to wait for the remote site's answer at start (s).
    pub info_timeout: f64,
    pub scenario: Option<Scenario>,
    /// Where and how to connect; its `prefix` is taken from `prefix` below.
    pub session: SessionSettings,
    pub prefix: String,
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
}

/// Names of the operator site's plots, in [`teleop_site::viz::Sample::scalars`] order.
const PLOTS: [&str; 17] = [
    "forces/felt_force_n",
    "forces/reflected_force_n",
    "link/round_trip_ms",
    "link/slave_state_age_ms",
    "link/late_ticks",
    "link/rejected_messages",
    "tracking/tracking_error_mm",
    "passivity/passivity_observed_j",
    "passivity/passivity_energy_in_j",
    "passivity/passivity_energy_out_j",
    "passivity/passivity_dissipated_j",
    "passivity/passivity_damping",
    "passivity/passivity_active",
    // The Liapunov function of eq. 3.12, term by term:
    // L = ½ ẋ_mᵀ Λ_m ẋ_m + ½ α ẋ_sᵀ M_d ẋ_s + ½ eᵀ K_pm e. The master's kinetic
    // energy is taken in joint space, ½ q̇ᵀ M q̇, by the logger thread: equal to
    // the task-space form for a square master away from singularities, and the
    // arm's true kinetic energy for any master. Without M_d (gains from
    // `--remote-config`) the slave's term and the total are not plotted.
    "liapunov/master_kinetic_j",
    "liapunov/slave_kinetic_j",
    "liapunov/coupling_potential_j",
    "liapunov/total_j",
];

/// Where [`PLOTS`] has the master's kinetic energy and the Liapunov total.
const MASTER_KINETIC: usize = 13;
const LIAPUNOV_TOTAL: usize = 16;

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
    /// Ticks with a fresh slave state.
    pub linked_ticks: u64,
    pub tracking_rms_m: f64,
    pub tracking_max_m: f64,
    pub contact_peak_n: f64,
    pub felt_peak_n: f64,
    pub round_trip_p50_ms: f64,
    pub round_trip_p99_ms: f64,
    pub rejected: RejectCounts,
    /// Rerun: frames posed and samples the logging queue dropped.
    pub viz_frames: u64,
    pub viz_dropped: u64,
    /// The slave gains the master's were derived from and checked against
    /// (eq. 3.15), and where they came from (`remote` or a file).
    pub slave_stiffness: [f64; 6],
    pub slave_damping: [f64; 6],
    pub slave_gains_from: String,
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
    /// Arm reads and writes that failed (a tick without a state sends no command).
    pub arm_read_failures: u64,
    pub arm_write_failures: u64,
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
    std::sync::mpsc::Receiver<Result<teleop_link::messages::SlaveInfo>>,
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
                        Err(e) => break Err(e),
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

pub fn run(o: RunOptions) -> Result<RunSummary> {
    let model = Arc::new(
        Model::from_urdf_file(
            &o.urdf,
            &ChainSpec::new(o.base.as_deref(), o.tip.as_deref()),
        )
        .with_context(|| format!("loading {:?}", o.urdf))?,
    );
    let period = o.config.period.0;
    // The access-control policy covers this run's keys, whatever the settings say.
    let session = transport::open(&SessionSettings {
        prefix: o.prefix.clone(),
        ..o.session.clone()
    })?;
    // The slave's desired inertia M_d (for the Liapunov plot): known when
    // the remote site says it at session start.
    let (stiffness, damping, slave_inertia) = match o.slave_gains {
        Some((k, d)) => (k, d, None),
        None => {
            let key = format!("{}/info", o.prefix);
            let info = transport::fetch(
                &session,
                &key,
                std::time::Duration::from_secs_f64(o.info_timeout),
                decode_info,
            )?;
            eprintln!(
                "operator site: slave gains from `{key}` (remote session {:08x}): K_ps {:?}, K_vs {:?}",
                info.session,
                info.stiffness.as_slice(),
                info.damping.as_slice()
            );
            (
                info.stiffness.into(),
                info.damping.into(),
                Some((<[f64; 6]>::from(info.inertia), info.session)),
            )
        }
    };
    // Eq. 3.15 is checked here against the slave's own gains: a mismatch is refused.
    let mut node = OperatorNode::new(model.clone(), o.config.clone(), &stiffness, &damping)
        .map_err(anyhow::Error::msg)?;
    if let Some((_, remote_session)) = slave_inertia {
        node.set_remote_session(remote_session);
    }
    let slave_inertia = slave_inertia.map(|(m, _)| m);
    let (ask_info, infos) = info_worker(
        session.clone(),
        format!("{}/info", o.prefix),
        std::time::Duration::from_secs_f64(o.info_timeout),
    );
    let mut info_asked: Option<u32> = None;
    let q0 = DVector::zeros(model.nv());
    let mut arm = SimArm::new(
        model.clone(),
        SimArmSettings::default(),
        Environment::default(),
        &q0,
    )
    .map_err(anyhow::Error::msg)?;
    let handle0 = arm.tool_pose();
    let scenario = o.scenario.clone();
    let mut hand = Hand::new(
        scenario
            .as_ref()
            .map(|s| s.hand.clone())
            .unwrap_or_default(),
        &handle0,
    );
    let viz = teleop_site::viz::Viz::start(
        &o.viz,
        teleop_site::viz::SiteScene {
            site: "operator".into(),
            arm: "master".into(),
            model: model.clone(),
            base_scale: o.config.mapping.position_scale,
            rgba: [90, 140, 230, 200],
            scalar_names: PLOTS.to_vec(),
            arrow_names: vec!["reflected_force", "felt_force"],
            boxes: Vec::new(),
            elbow_frame: None,
            kinetic_energy: Some(teleop_site::viz::KineticEnergyPlot {
                index: MASTER_KINETIC,
                add_to: Some(LIAPUNOV_TOTAL),
            }),
        },
    )?;
    let mut sample = teleop_site::viz::Sample::default();
    let mut rejected_seen = 0u64;
    let _presence =
        transport::declare_presence(&session, &format!("{}/presence/operator", o.prefix))?;
    let epoch = Instant::now();
    let clock = SiteClock::new(epoch, &o.faults);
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
    node.expected_round_trip = 2e-3 * o.delay.delay_ms;
    let mut state = JointState::zeros(model.nv());
    let mut summary = RunSummary {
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
    };
    let (mut sq, mut n) = (0.0, 0.0);
    let mut rtt = Vec::with_capacity(1 << 16);
    let mut bytes = [0u8; MASTER_LEN];
    let duration = o.duration.or(scenario.as_ref().map(|s| s.duration));
    // Last, so that every thread made above stays time-shared (threads
    // inherit their creator's policy; see teleop_site::realtime).
    summary.scheduling = teleop_site::realtime::enter(&o.realtime)?.label();
    eprintln!("operator site: control thread {}", summary.scheduling);
    let mut rate = teleop_site::rate_loop::RateLoop::new(epoch, period);
    let mut viz_samples = 0u64;
    let mut stats = teleop_site::interval_stats::IntervalStats::open("operator", &o.stats)?;
    let mut holding_ticks = 0u64;
    loop {
        let t = rate.wait_next();
        if duration.is_some_and(|d| t >= d) {
            break;
        }
        let now = clock.at(t);
        if let Some(a) = rx.take(now) {
            let sample = node.receive(&a.msg, a.sent_here(), a.at);
            if let Some(r) = sample.filter(|_| rtt.len() < rtt.capacity()) {
                rtt.push(r);
            }
            summary.linked_ticks += 1;
        }
        // A new remote session: its gains are fetched off this thread and checked here.
        match (node.needs_info(), o.slave_gains) {
            (Some(want), Some((k, d))) => {
                let _ = node.confirm_remote(want, &k, &d);
            }
            (Some(want), None) if info_asked != Some(want) && ask_info.send(want).is_ok() => {
                info_asked = Some(want);
                eprintln!("operator site: new remote session {want:08x}; asking its gains");
            }
            _ => {}
        }
        if let Ok(answer) = infos.try_recv() {
            info_asked = None;
            match answer {
                Ok(i) => match node.confirm_remote(i.session, &i.stiffness.into(), &i.damping.into())
                {
                    Ok(()) => eprintln!(
                        "operator site: remote session {:08x} checked (eq. 3.15); re-indexing",
                        i.session
                    ),
                    Err(e) => eprintln!(
                        "operator site: remote session {:08x} refused, the slave stays disengaged: {e}",
                        i.session
                    ),
                },
                Err(e) => eprintln!("operator site: {e:#}"),
            }
        }
        if arm.read_state(&mut state).is_err() {
            // No state, no command: the remote's watchdog holds the slave.
            summary.arm_read_failures += 1;
            continue;
        }
        let input = OperatorInput {
            engaged: !scenario.as_ref().is_some_and(|s| s.clutch_open_at(t)),
            ..Default::default()
        };
        let cmd = node.step(now, &state.q, &state.qd, &input);
        if arm.write_torques(&node.master.tau).is_err() {
            summary.arm_write_failures += 1;
        }
        if cmd.engaged {
            summary.engaged_state_age_max_s = summary
                .engaged_state_age_max_s
                .max(now - node.last_slave_sent_here());
        }
        if let Some(c) = &mut summary.cut {
            let contact = node.last_slave().map_or(0.0, |s| s.wrench.force.norm());
            c.tick(t, !cmd.engaged, contact);
        }
        let handle = arm.tool_pose();
        let twist = arm.tool_twist();
        let intent = handle0.translation.vector
            + scenario
                .as_ref()
                .map(|s| s.intent_offset(t))
                .unwrap_or_default();
        arm.external_wrench = hand.step(period, &intent, &handle, &twist);
        arm.step(period);
        encode_master(&cmd, &mut bytes);
        tx.send(&bytes);
        if let Some(s) = node.last_slave() {
            if cmd.engaged && !s.holding {
                let e = (cmd.pose.translation.vector - s.pose.translation.vector).norm();
                sq += e * e;
                n += 1.0;
                summary.tracking_max_m = summary.tracking_max_m.max(e);
                if let Some(st) = &mut stats {
                    st.track(e);
                }
            }
            holding_ticks += s.holding as u64;
            summary.contact_peak_n = summary.contact_peak_n.max(s.wrench.force.norm());
        }
        summary.passivity_active_ticks += cmd.passivity as u64;
        if viz.wants(t) {
            viz_samples += 1;
            if viz_samples % 20 == 1 {
                if let Some(c) = rx.try_counts() {
                    rejected_seen = c.rejected();
                }
            }
            let map = &node.map;
            sample.sim_time = t;
            let q = nalgebra::UnitQuaternion::from_rotation_matrix(&map.rotation);
            sample.base = Some([map.offset.x, map.offset.y, map.offset.z, q.w, q.i, q.j, q.k]);
            for i in 0..model.nv() {
                sample.q[i] = state.q[i];
                sample.qd[i] = state.qd[i];
            }
            sample.target = Some(teleop_site::viz::pose7(&cmd.pose));
            let st = &node.master.status;
            let at: [f64; 3] = cmd.pose.translation.vector.into();
            let to_task =
                |f: &nalgebra::Vector3<f64>| -> [f64; 3] { (map.rotation * f * 0.02).into() };
            sample.arrows[0] = teleop_site::viz::Arrow {
                origin: at,
                vector: to_task(&st.reflected.force),
                shown: st.reflected.force.norm() > 0.05,
            };
            sample.arrows[1] = teleop_site::viz::Arrow {
                origin: at,
                vector: to_task(&st.felt.force),
                shown: st.felt.force.norm() > 0.05,
            };
            let e = node
                .last_slave()
                .map(|s| 1e3 * (cmd.pose.translation.vector - s.pose.translation.vector).norm())
                .unwrap_or(f64::NAN);
            let pe = &node.master.passivity;
            let slave_kinetic = match (node.last_slave(), &slave_inertia) {
                (Some(s), Some(m_d)) => {
                    let v = s.twist.to_vector();
                    0.5 * node.coupling.alpha * (0..6).map(|i| m_d[i] * v[i] * v[i]).sum::<f64>()
                }
                _ => f64::NAN,
            };
            let coupling_potential = st.coupling_potential;
            let values = [
                st.felt.force.norm(),
                st.reflected.force.norm(),
                1e3 * node.round_trip,
                if node.last_slave_sent_here().is_finite() {
                    1e3 * (now - node.last_slave_sent_here())
                } else {
                    f64::NAN
                },
                rate.late_ticks as f64,
                rejected_seen as f64,
                e,
                pe.observed(),
                pe.energy_in,
                pe.energy_out,
                pe.dissipated,
                pe.gain,
                cmd.passivity as u8 as f64,
                f64::NAN, // the logger's: ½ q̇ᵀ M q̇
                slave_kinetic,
                coupling_potential,
                slave_kinetic + coupling_potential, // + the master's, by the logger
            ];
            sample.scalars[..values.len()].copy_from_slice(&values);
            viz.offer(&sample);
        }
        summary.felt_peak_n = summary
            .felt_peak_n
            .max(node.master.status.felt.force.norm());
        summary.ticks += 1;
        if let Some(st) = stats.as_mut().filter(|st| st.due(t)) {
            st.emit_run(t, summary.ticks, holding_ticks, &mut rate, rx.try_counts());
        }
    }
    summary.tracking_rms_m = if n > 0.0 { (sq / n).sqrt() } else { 0.0 };
    rtt.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| {
        rtt.get(((rtt.len() as f64 * p) as usize).min(rtt.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0.0)
            * 1e3
    };
    summary.round_trip_p50_ms = pct(0.5);
    summary.round_trip_p99_ms = pct(0.99);
    summary.link = rx.report();
    summary.rejected = summary.link.counts;
    summary.remote_restarts = node.remote_restarts;
    summary.remote_session = node.last_slave().map(|s| s.session);
    summary.coupling_refused = node.coupling_refused.clone();
    summary.clock_sync = node.clock;
    summary.reindexes = node.reindexes;
    if let Some(st) = &mut stats {
        // The last, partial interval.
        let now = epoch.elapsed().as_secs_f64();
        st.emit_run(
            now,
            summary.ticks,
            holding_ticks,
            &mut rate,
            Some(summary.rejected),
        );
    }
    summary.viz_dropped = viz.dropped();
    summary.viz_frames = viz.finish()?;
    summary.passivity = node.master.passivity;
    summary.passivity_mode = node.config.passivity.mode.name();
    summary.late_ticks = rate.late_ticks;
    summary.max_consecutive_late = rate.max_consecutive_late;
    summary.worst_lateness_ms = rate.worst_lateness * 1e3;
    summary.worst_lateness_at_s = rate.worst_lateness_at;
    Ok(summary)
}
