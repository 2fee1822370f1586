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
use teleop_common::arm_io::{ArmIo, JointState};
use teleop_common::delay::DelaySettings;
use teleop_common::transport::{self, Receiver, Sender, SessionSettings};
use teleop_common::wire::{decode_info, decode_slave, encode_master, RejectCounts, MASTER_LEN};
use teleop_common::{ChainSpec, Model};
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
    pub viz: teleop_common::viz::VizSettings,
    /// Per-interval statistics (soak runs): `--stats FILE --stats-every S`.
    pub stats: teleop_common::interval_stats::StatsArgs,
    /// Scheduling of the control thread (`--realtime`, default: SCHED_FIFO when allowed).
    pub realtime: teleop_common::realtime::RealtimeArgs,
}

/// Names of the operator site's plots, in [`teleop_common::viz::Sample::scalars`] order.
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
    pub passivity: teleop_common::passivity::PortEnergy,
    pub passivity_mode: &'static str,
    /// Ticks on which the passivity controllers were requested.
    pub passivity_active_ticks: u64,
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
                "operator site: slave gains from `{key}`: K_ps {:?}, K_vs {:?}",
                info.stiffness.as_slice(),
                info.damping.as_slice()
            );
            (
                info.stiffness.into(),
                info.damping.into(),
                Some(<[f64; 6]>::from(info.inertia)),
            )
        }
    };
    // Eq. 3.15 is checked here against the slave's own gains: a mismatch is refused.
    let mut node = OperatorNode::new(model.clone(), o.config.clone(), &stiffness, &damping)
        .map_err(anyhow::Error::msg)?;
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
    let viz = teleop_common::viz::Viz::start(
        &o.viz,
        teleop_common::viz::SiteScene {
            site: "operator".into(),
            arm: "master".into(),
            model: model.clone(),
            base_scale: o.config.mapping.position_scale,
            rgba: [90, 140, 230, 200],
            scalar_names: PLOTS.to_vec(),
            arrow_names: vec!["reflected_force", "felt_force"],
            boxes: Vec::new(),
            elbow_frame: None,
            kinetic_energy: Some(teleop_common::viz::KineticEnergyPlot {
                index: MASTER_KINETIC,
                add_to: Some(LIAPUNOV_TOTAL),
            }),
        },
    )?;
    let mut sample = teleop_common::viz::Sample::default();
    let mut rejected_seen = 0u64;
    let _presence =
        transport::declare_presence(&session, &format!("{}/presence/operator", o.prefix))?;
    let epoch = Instant::now();
    let clock = move || epoch.elapsed().as_secs_f64();
    let rx = Receiver::new(
        &session,
        &format!("{}/slave", o.prefix),
        o.delay,
        0.05,
        clock,
        |b| decode_slave(b).map(|s| (s, 0, s.seq, s.time)),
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
        ..Default::default()
    };
    let (mut sq, mut n) = (0.0, 0.0);
    let mut rtt = Vec::with_capacity(1 << 16);
    let mut bytes = [0u8; MASTER_LEN];
    let duration = o.duration.or(scenario.as_ref().map(|s| s.duration));
    // Last, so that every thread made above stays time-shared (threads
    // inherit their creator's policy; see teleop_common::realtime).
    summary.scheduling = teleop_common::realtime::enter(&o.realtime)?.label();
    eprintln!("operator site: control thread {}", summary.scheduling);
    let mut rate = transport::RateLoop::new(epoch, period);
    let mut viz_samples = 0u64;
    let mut stats = teleop_common::interval_stats::IntervalStats::open("operator", &o.stats)?;
    let mut holding_ticks = 0u64;
    loop {
        let now = rate.wait_next();
        if duration.is_some_and(|d| now >= d) {
            break;
        }
        if let Some((s, at)) = rx.take(now) {
            node.receive(&s, at);
            if s.last_master_seq > 0 && rtt.len() < rtt.capacity() {
                rtt.push(now - s.last_master_time);
            }
            summary.linked_ticks += 1;
        }
        let _ = arm.read_state(&mut state);
        let t = now;
        let input = OperatorInput {
            engaged: !scenario.as_ref().is_some_and(|s| s.clutch_open_at(t)),
            ..Default::default()
        };
        let cmd = node.step(now, &state.q, &state.qd, &input);
        let _ = arm.write_torques(&node.master.tau);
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
        if viz.wants(now) {
            viz_samples += 1;
            if viz_samples % 20 == 1 {
                if let Some(c) = rx.try_counts() {
                    rejected_seen = c.rejected();
                }
            }
            let map = &node.map;
            sample.sim_time = now;
            let q = nalgebra::UnitQuaternion::from_rotation_matrix(&map.rotation);
            sample.base = Some([map.offset.x, map.offset.y, map.offset.z, q.w, q.i, q.j, q.k]);
            for i in 0..model.nv() {
                sample.q[i] = state.q[i];
                sample.qd[i] = state.qd[i];
            }
            sample.target = Some(teleop_common::viz::pose7(&cmd.pose));
            let st = &node.master.status;
            let at: [f64; 3] = cmd.pose.translation.vector.into();
            let to_task =
                |f: &nalgebra::Vector3<f64>| -> [f64; 3] { (map.rotation * f * 0.02).into() };
            sample.arrows[0] = teleop_common::viz::Arrow {
                origin: at,
                vector: to_task(&st.reflected.force),
                shown: st.reflected.force.norm() > 0.05,
            };
            sample.arrows[1] = teleop_common::viz::Arrow {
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
                if node.last_slave_received().is_finite() {
                    1e3 * (now - node.last_slave_received())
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
        if let Some(st) = stats.as_mut().filter(|st| st.due(now)) {
            st.emit_run(
                now,
                summary.ticks,
                holding_ticks,
                &mut rate,
                rx.try_counts(),
            );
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
    summary.rejected = rx.counts();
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
