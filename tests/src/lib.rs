//! The lock-step harness: the operator site, the remote site, both simulated
//! arms and the operator's hand stepped on one simulated clock, with an
//! in-memory link that carries the same messages the network carries (and
//! can delay them by whole ticks). The sites do not depend on each other;
//! only this crate sees both.

pub mod pairs;
pub mod ros2_peer;
pub mod tick_rig;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::DVector;
use operator_site::config::{check_coupling, Coupling};
use operator_site::{OperatorConfig, OperatorNode};
use remote_site::node::RemoteNode;
use remote_site::RemoteConfig;
use serde::Serialize;
use teleop_core::arm_io::JointState;
use teleop_core::opspace::{operational_space, OpSpaceSettings};
use teleop_core::{pose_error, ChainSpec, Data, Model};
use teleop_link::delay::{DelayLine, DelaySettings};
use teleop_link::messages::{MasterCommand, SlaveState};
use teleop_link::site_clock::{LinkFaults, SiteClock};
use teleop_link::stream_filter::Arrival;
use teleop_link::wire::{
    decode_master, decode_slave, encode_master, encode_slave, StreamFilter, MASTER_LEN, SLAVE_LEN,
};
use teleop_sim::{Environment, FtSensorSettings, Scenario, SimArm, SimArmSettings, SimMaster};

/// The repository's root folder.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A program of this workspace built next to the running test
/// (`target/<profile>/deps/<test>` → `target/<profile>/<name>`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let p = dir.join(name);
    assert!(p.is_file(), "{p:?} is built by `cargo test --workspace`");
    p
}

/// Holds the test binary's one lock while a test that starts programs runs:
/// those tests run one at a time, since each starts 1 kHz loops and two
/// cores shared by all of them would make timing assertions measure the
/// machine instead of the code. (Each test binary has its own lock.)
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// What an `operator-site demo` run left: the summary of both sites
/// (`--summary`), and what the program printed.
#[derive(Debug)]
pub struct DemoRun {
    pub summary: serde_json::Value,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `operator-site demo ARGS --summary FILE` from the repository and
/// reads the summary back; panics with the program's output when it fails.
pub fn run_demo<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> DemoRun {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let summary = std::env::temp_dir().join(format!("demo-{}-{n}.json", std::process::id()));
    let out = std::process::Command::new(bin("operator-site"))
        .current_dir(repo())
        .arg("demo")
        .args(args)
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let text = std::fs::read_to_string(&summary).unwrap();
    let _ = std::fs::remove_file(&summary);
    DemoRun {
        summary: serde_json::from_str(&text).unwrap(),
        stdout,
        stderr,
    }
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
pub fn hand_tracking(o: &serde_json::Value) -> f64 {
    o["tracking_rms_m"].as_f64().expect("tracking_rms_m")
        / o["position_scale"].as_f64().expect("position_scale")
}

/// Start configuration of master6: handle in front, wrist level.
pub fn master_home() -> DVector<f64> {
    DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
}

/// One direction of the in-memory link: the encoded bytes the network would
/// carry, through the inserted delay/jitter/loss, decoded and checked on
/// arrival (malformed, duplicate, out-of-order and stale messages rejected
/// and counted); the receiver keeps the newest accepted message.
#[derive(Debug)]
pub struct Link<const N: usize> {
    pub line: DelayLine<[u8; N]>,
    pub filter: StreamFilter,
    /// From this time on (s, the harness clock) the receiver drops everything (`--cut-after`).
    pub cut_after: Option<f64>,
    /// Messages dropped by the cut.
    pub cut: u64,
}

impl<const N: usize> Link<N> {
    pub fn new(settings: DelaySettings) -> Self {
        Self {
            line: DelayLine::new(settings, 8192),
            filter: StreamFilter::new(0.05 + 1e-3 * (settings.jitter_ms * 2.0)),
            cut_after: None,
            cut: 0,
        }
    }

    /// The messages due at harness time `t`, decoded with `decode` (which
    /// also gives the sender session, sequence number and send time) and
    /// checked by the filter at the receiver's time `now`; the newest one
    /// accepted, as the program's one-slot mailbox keeps it.
    fn deliver<T: Copy>(
        &mut self,
        t: f64,
        now: f64,
        decode: impl Fn(&[u8]) -> Result<(T, u32, u64, f64), teleop_link::wire::Reject>,
    ) -> Option<Arrival<T>> {
        let (filter, cut, cut_after) = (&mut self.filter, &mut self.cut, self.cut_after);
        let mut newest = None;
        self.line.drain_due(t, |_, bytes| {
            if cut_after.is_some_and(|c| t >= c) {
                *cut += 1;
                return;
            }
            match decode(&bytes) {
                Ok((msg, session, seq, sent)) => {
                    if let Ok(age) = filter.check(session, seq, sent, now) {
                        newest = Some(Arrival { msg, at: now, age });
                    }
                }
                Err(_) => filter.counts.malformed += 1,
            }
        });
        newest
    }
}

/// What a run reports.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    pub scenario: String,
    /// Position tracking error |x_m − x_s| in the task frame while engaged (m).
    pub tracking_rms: f64,
    pub tracking_max: f64,
    /// Peak contact force on the slave tool (N).
    pub contact_peak: f64,
    /// Mean over the scenario's measuring window, in contact: force felt at the
    /// handle along the wall normal, and σ times the wall's force (N).
    pub felt_force: f64,
    pub expected_felt_force: f64,
    /// The felt force's predicted ratio to σF: (σ + α s)/σ, the coupling
    /// spring K_pm = α s² K_ps adding α s F at the handle in static contact.
    pub predicted_felt_ratio: f64,
    /// Adaptive impedance (report §3.3), when the operator runs it: per phase
    /// of the hand's stiffness, its true value, the estimate, the slave's.
    pub adaptive: Option<operator_site::adaptive::AdaptiveSummary>,
    /// The remote's translational stiffness at the end (N/m).
    pub slave_stiffness_end: f64,
    /// The Liapunov function of eq. 3.12 over time (every 10 ticks).
    pub liapunov: Vec<(f64, f64)>,
    /// The largest increase of L between samples after the hand's release (J).
    pub liapunov_max_increase: f64,
    /// L just after the hand's release (J), if it released.
    pub liapunov_at_release: Option<f64>,
    /// |x_m − x_s| in the task frame at the end of the run (m).
    pub final_error: f64,
    /// Whether the boundary clipped the target at some point.
    pub reached_boundary: bool,
    /// Smallest distance of a slave joint to its limit over the run (rad).
    pub slave_joint_margin: f64,
    /// The coupling check of eq. 3.15: None when it holds, else why not.
    pub coupling_violation: Option<String>,
    /// Largest force the master put on the handle (N).
    pub master_force_max: f64,
    /// Round-trip times seen by the operator each tick: now − the echoed send time of the
    /// last command the slave applied (s).
    #[serde(skip)]
    pub round_trip: Vec<f64>,
    /// Median round trip (s).
    pub round_trip_p50: f64,
    /// Both ports' passivity books at the end of the run.
    pub passivity_master: teleop_link::passivity::PortEnergy,
    pub passivity_slave: teleop_link::passivity::PortEnergy,
    /// Net energy the channel created, at the end and its largest value over the run (J).
    pub channel_created: f64,
    pub channel_created_max: f64,
    /// |F| of the contact on the slave tool every 10 ticks (t, N).
    #[serde(skip)]
    pub contact_series: Vec<(f64, f64)>,
    /// Ticks at which the slave controller's torque reached a joint's limit.
    pub slave_saturated_ticks: u64,
    /// Largest |τ_i| / τ_max,i the slave controller commanded (after its clamp: ≤ 1).
    pub slave_torque_peak_fraction: f64,
    /// The run stopped early: an arm's simulation diverged (the message names the joint).
    pub failure: Option<String>,
}

/// A slave plant other than the project's simulator (MuJoCo) for a
/// [`CoupledRun`].
pub struct SlavePlant(pub Box<dyn teleop_core::arm_io::ArmIo>);

impl std::fmt::Debug for SlavePlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SlavePlant")
    }
}

/// One coupled run.
#[derive(Debug)]
pub struct CoupledRun {
    pub scenario: Scenario,
    /// The master arm with the simulated operator's hand on it (as the program runs it).
    pub master: SimMaster,
    pub slave_arm: SimArm,
    /// Another plant for the slave (MuJoCo): the remote ticks it instead of
    /// `slave_arm`, and the contact is its own. `slave_arm` then stays at
    /// the start and still gives the scenario's environment, the
    /// session-start pose and a restart's joints ([`CoupledRun::restart_remote`]):
    /// runs with a plant do not restart the remote.
    pub slave_plant: Option<SlavePlant>,
    pub operator: OperatorNode,
    pub remote: RemoteNode,
    pub to_remote: Link<MASTER_LEN>,
    pub to_operator: Link<SLAVE_LEN>,
    pub tick: usize,
    pub period: f64,
    master_state: JointState,
    slave_state: JointState,
    alpha: f64,
    master_data: Data,
    slave_data: Data,
    pub summary: Summary,
    last_l: Option<f64>,
    track_sq: f64,
    track_n: f64,
    felt_acc: (f64, f64, f64),
    phases: Option<operator_site::adaptive::PhaseLog>,
    pub last_command: Option<MasterCommand>,
    /// Each site's clock (only [`SiteClock::at`] is used: the harness time is simulated).
    pub operator_clock: SiteClock,
    pub remote_clock: SiteClock,
    /// False while the remote site is down (its process gone): what reaches
    /// it is lost, it sends nothing, and the slave's brakes hold the arm.
    pub remote_running: bool,
    /// The last state the remote sent.
    pub last_state: Option<SlaveState>,
    setup: Setup,
}

/// How to build a run.
#[derive(Clone, Debug)]
pub struct Setup {
    pub master: Arc<Model>,
    pub slave: Arc<Model>,
    pub master_q0: DVector<f64>,
    pub slave_q0: DVector<f64>,
    pub operator: OperatorConfig,
    pub remote: RemoteConfig,
    /// Replace the master gains (unchecked) to break eq. 3.15 on purpose.
    pub master_gains: Option<([f64; 6], [f64; 6])>,
    /// Delay, jitter and loss inserted in each receive path (the remote's seed + 1 for the other way).
    pub delay: DelaySettings,
    /// Each site's clock offset and drift, and a cut of what it receives.
    pub operator_faults: LinkFaults,
    pub remote_faults: LinkFaults,
}

impl Setup {
    /// The default pair: master6 → slave7, shipped configurations.
    pub fn default_pair() -> Self {
        Self {
            master: load("robots/master6.urdf"),
            slave: load("robots/slave7.urdf"),
            master_q0: master_home(),
            slave_q0: remote_site::lockstep::slave_home(),
            operator: OperatorConfig::from_file(&repo().join("config/operator.toml"))
                .expect("config/operator.toml"),
            remote: RemoteConfig::from_file(&repo().join("config/remote.toml"))
                .expect("config/remote.toml"),
            master_gains: None,
            delay: DelaySettings::default(),
            operator_faults: LinkFaults::default(),
            remote_faults: LinkFaults::default(),
        }
    }

    /// Any pair with the shipped configurations and nothing tuned: each
    /// start, the slave's elbow, sensor and gains, the scale and the
    /// boundary chosen from the two arms as the programs choose them.
    pub fn from_arms(master: Arc<Model>, slave: Arc<Model>) -> Result<Self, String> {
        let mut operator = OperatorConfig::from_file(&repo().join("config/operator.toml"))
            .map_err(|e| e.to_string())?;
        let remote = RemoteConfig::from_file(&repo().join("config/remote.toml"))
            .map_err(|e| e.to_string())?;
        let slave_setup = remote_site::arm_setup::SlaveSetup::resolve(&slave, &remote, None)
            .and_then(|s| s.check_start(&slave, &remote).map(|()| s))
            .map_err(|e| format!("slave {}: {e}", slave.name))?;
        let master_arm = operator_site::arm_setup::MasterArm::resolve(&master, &operator)
            .map_err(|e| format!("master {}: {e}", master.name))?;
        let mut data = Data::new(&slave);
        teleop_core::kinematics::forward_kinematics(&slave, &mut data, &slave_setup.start);
        let geometry = operator_site::arm_setup::SlaveGeometry {
            workspace: slave_setup.workspace,
            tool_start: data.base_from_tip.translation.vector,
        };
        operator_site::arm_setup::map_to_slave(
            &mut operator,
            &master_arm.workspace,
            Some(&geometry),
        );
        operator_site::arm_setup::check_engageable(&operator, &geometry)
            .map_err(|e| format!("operator: {e}"))?;
        let g = &slave_setup.gains.impedance;
        operator_site::arm_setup::limit_alpha(
            &mut operator,
            &master,
            &master_arm.start,
            &g.stiffness,
            &g.damping,
        );
        Ok(Self {
            master,
            slave,
            master_q0: master_arm.start,
            slave_q0: slave_setup.start,
            operator,
            remote,
            master_gains: None,
            delay: DelaySettings::default(),
            operator_faults: LinkFaults::default(),
            remote_faults: LinkFaults::default(),
        })
    }

    /// The slave arm used as its own master (identical kinematics), scale 1.
    pub fn identical_pair() -> Self {
        let mut s = Self::default_pair();
        s.master = s.slave.clone();
        s.master_q0 = s.slave_q0.clone();
        s.operator.mapping.position_scale = Some(1.0);
        s.operator.boundary.stiffness = 300.0;
        s
    }
}

impl CoupledRun {
    pub fn new(setup: Setup, scenario: Scenario) -> Result<Self, String> {
        let period = setup.operator.period.0;
        let mut remote =
            RemoteNode::new(setup.slave.clone(), setup.remote.clone(), &setup.slave_q0)
                .map_err(|e| e.to_string())?;
        remote.session = 2; // deterministic runs
        let mut slave_arm = SimArm::new(
            setup.slave.clone(),
            SimArmSettings {
                sensor: Some(FtSensorSettings {
                    frame: remote.controller.setup.sensor.clone(),
                    ..Default::default()
                }),
                seed: scenario.seed,
                ..Default::default()
            },
            Environment::default(),
            &setup.slave_q0,
        )
        .map_err(|e| e.to_string())?;
        let tool_start = slave_arm.tool_pose().translation.vector;
        slave_arm.environment = scenario.environment(&tool_start, slave_arm.settings.tool_radius);
        let master_arm = SimArm::new(
            setup.master.clone(),
            SimArmSettings::default(),
            Environment::default(),
            &setup.master_q0,
        )
        .map_err(|e| e.to_string())?;
        let info = remote.info(slave_arm.tool_pose());
        let k: [f64; 6] = info.stiffness.into();
        let d: [f64; 6] = info.damping.into();
        let s = setup.operator.mapping.scale();
        let (operator, violation) = match setup.master_gains {
            None => (
                OperatorNode::new(setup.master.clone(), setup.operator.clone(), &k, &d)
                    .map_err(|e| e.to_string())?,
                None,
            ),
            Some((km, dm)) => {
                let violation = check_coupling(&km, &dm, &k, &d, s)
                    .err()
                    .map(|e| e.to_string());
                let alpha = km[0] / (s * s) / k[0];
                let node = OperatorNode::with_gains(
                    setup.master.clone(),
                    setup.operator.clone(),
                    Coupling {
                        alpha,
                        stiffness: km,
                        damping: dm,
                    },
                );
                (node, violation)
            }
        };
        let alpha = operator.coupling.alpha;
        let mut operator = operator;
        operator.session = 1; // deterministic runs
        operator.set_remote_session(remote.session);
        operator.set_gain_bounds(&info.gain_bounds);
        operator.expected_round_trip = 2e-3 * setup.delay.delay_ms;
        let n_m = setup.master.nv();
        let n_s = setup.slave.nv();
        Ok(Self {
            summary: Summary {
                scenario: scenario.name.clone(),
                coupling_violation: violation,
                ..Default::default()
            },
            master: SimMaster::new(master_arm, Some(scenario.clone())),
            scenario,
            master_data: Data::new(&setup.master),
            slave_data: Data::new(&setup.slave),
            slave_arm,
            slave_plant: None,
            operator,
            remote,
            to_remote: Link {
                cut_after: setup.remote_faults.cut_after,
                ..Link::new(setup.delay)
            },
            to_operator: Link {
                cut_after: setup.operator_faults.cut_after,
                ..Link::new(DelaySettings {
                    seed: setup.delay.seed + 1,
                    ..setup.delay
                })
            },
            operator_clock: SiteClock::new(std::time::Instant::now(), &setup.operator_faults),
            remote_clock: SiteClock::new(std::time::Instant::now(), &setup.remote_faults),
            tick: 0,
            period,
            master_state: JointState::zeros(n_m),
            slave_state: JointState::zeros(n_s),
            alpha,
            last_l: None,
            track_sq: 0.0,
            track_n: 0.0,
            felt_acc: (0.0, 0.0, 0.0),
            phases: None,
            last_command: None,
            remote_running: true,
            last_state: None,
            setup,
        })
    }

    /// Restarts the remote site as a new process would: a new node and
    /// session (the arm stays where it is), a new receive filter.
    pub fn restart_remote(&mut self) -> Result<(), String> {
        let q = self.slave_arm.state.q.clone();
        let mut remote = RemoteNode::new(self.setup.slave.clone(), self.setup.remote.clone(), &q)
            .map_err(|e| e.to_string())?;
        remote.session = self.remote.session + 1;
        self.remote = remote;
        self.to_remote.filter = StreamFilter::new(self.to_remote.filter.max_age);
        Ok(())
    }

    pub fn time(&self) -> f64 {
        self.tick as f64 * self.period
    }

    /// One tick of everything: each site's own tick (the programs' code:
    /// [`OperatorNode::tick`], [`RemoteNode::tick`]), each on its own clock,
    /// the link in between.
    pub fn step(&mut self) {
        let t = self.time();
        // Operator site.
        let t_o = self.operator_clock.at(t);
        let arrival = self.to_operator.deliver(t, t_o, |b| {
            decode_slave(b).map(|s| (s, s.session, s.seq, s.time))
        });
        let out = self.operator.tick(
            t_o,
            arrival.as_ref(),
            &mut self.master,
            &mut self.master_state,
        );
        let cmd = out
            .command
            .expect("the simulated master always has a state");
        let mut bytes = [0u8; MASTER_LEN];
        encode_master(&cmd, &mut bytes);
        self.to_remote.line.push(t, bytes);
        self.last_command = Some(cmd);
        if let Some(want) = self.operator.needs_info() {
            // The session-start answer, from the remote now running.
            if want == self.remote.session {
                let i = self.remote.info(self.slave_arm.tool_pose());
                // A refusal is kept in `coupling_refused`; the slave stays disengaged.
                self.operator.set_gain_bounds(&i.gain_bounds);
                self.operator
                    .confirm_remote(i.session, &i.stiffness.into(), &i.damping.into())
                    .ok();
            }
        }
        // Remote site.
        let t_r = self.remote_clock.at(t);
        let state = if self.remote_running {
            let command = self.to_remote.deliver(t, t_r, |b| {
                decode_master(b).map(|c| (c, c.session, c.seq, c.time))
            });
            let arm: &mut dyn teleop_core::arm_io::ArmIo = match &mut self.slave_plant {
                Some(p) => p.0.as_mut(),
                None => &mut self.slave_arm,
            };
            let state = self
                .remote
                .tick(t_r, command.as_ref(), arm, &mut self.slave_state);
            let mut bytes = [0u8; SLAVE_LEN];
            encode_slave(&state, &mut bytes);
            self.to_operator.line.push(t, bytes);
            Some(state)
        } else {
            self.to_remote.line.drain_due(t, |_, _| {});
            None
        };
        if let Some(s) = self.operator.last_slave() {
            if s.last_master_seq > 0 {
                self.summary.round_trip.push(t_o - s.last_master_time);
            }
        }
        self.tick += 1;
        if let Some(state) = state {
            self.record(t, &cmd, &state);
            self.last_state = Some(state);
        }
        if let Some(a) = &self.operator.adaptive {
            let log = self.phases.get_or_insert_with(|| {
                operator_site::adaptive::PhaseLog::new(&self.scenario.hand_stiffness_phases())
            });
            log.record(t, a.estimator.stiffness(), a.acknowledged);
        }
        use teleop_core::arm_io::ArmIo;
        if self.summary.failure.is_none() {
            let failure = match &self.slave_plant {
                Some(p) => p.0.failure(),
                None => self.slave_arm.failure(),
            };
            if let Some(why) = failure {
                self.summary.failure = Some(format!("slave: {why}"));
            } else if let Some(why) = self.master.arm.failure() {
                self.summary.failure = Some(format!("master: {why}"));
            }
        }
    }

    fn record(&mut self, t: f64, cmd: &MasterCommand, state: &SlaveState) {
        self.summary.final_error =
            (cmd.pose.translation.vector - state.pose.translation.vector).norm();
        self.summary.reached_boundary |= self.operator.at_boundary;
        let model = &self.slave_arm.model;
        let margin = model
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| {
                (self.slave_state.q[i] - j.limits.lower).min(j.limits.upper - self.slave_state.q[i])
            })
            .fold(f64::MAX, f64::min);
        self.summary.slave_joint_margin = if self.tick <= 1 {
            margin
        } else {
            self.summary.slave_joint_margin.min(margin)
        };
        let c = &self.remote.controller;
        if c.status.saturated {
            self.summary.slave_saturated_ticks += 1;
        }
        for (i, j) in c.model.joints.iter().enumerate() {
            let f = c.tau[i].abs() / j.limits.effort;
            self.summary.slave_torque_peak_fraction =
                self.summary.slave_torque_peak_fraction.max(f);
        }
        let mut contact = self.slave_arm.contact;
        if let Some(p) = &self.slave_plant {
            contact.wrench_at_tool = p.0.contact_wrench().unwrap_or_default();
            contact.active = contact.wrench_at_tool.force.norm() > 0.0;
        }
        let f_env = contact.wrench_at_tool.force.norm();
        let created = teleop_link::passivity::channel_created(
            &self.operator.master.passivity,
            &self.remote.passivity,
        );
        self.summary.channel_created_max = self.summary.channel_created_max.max(created);
        if self.tick.is_multiple_of(10) {
            self.summary.contact_series.push((t, f_env));
        }
        self.summary.contact_peak = self.summary.contact_peak.max(f_env);
        let felt = self.operator.master.status.felt;
        self.summary.master_force_max = self.summary.master_force_max.max(felt.force.norm());
        if cmd.engaged && self.master.operator.hand.grasped && !state.holding && t > 0.5 {
            let e = (cmd.pose.translation.vector - state.pose.translation.vector).norm();
            self.track_sq += e * e;
            self.track_n += 1.0;
            self.summary.tracking_max = self.summary.tracking_max.max(e);
        }
        // Transparency over the scenario's window (default: the last 0.5 s), in contact.
        let [w0, w1] = self
            .scenario
            .measure_window
            .unwrap_or([self.scenario.duration - 0.5, self.scenario.duration]);
        if contact.active && t >= w0 && t < w1 {
            let n = contact.wrench_at_tool.force.normalize();
            let n_m = self.operator.map.rotation.inverse() * n;
            self.felt_acc.0 += felt.force.dot(&n_m);
            self.felt_acc.1 += self.operator.map.force_scale * contact.wrench_at_tool.force.norm();
            self.felt_acc.2 += 1.0;
        }
        if self.tick.is_multiple_of(10) {
            let l = self.liapunov(cmd, state);
            self.summary.liapunov.push((t, l));
            if self
                .master
                .operator
                .released_at
                .is_some_and(|r| t > r + 0.05)
            {
                if let Some(prev) = self.last_l {
                    self.summary.liapunov_max_increase =
                        self.summary.liapunov_max_increase.max(l - prev);
                } else {
                    self.summary.liapunov_at_release = Some(l);
                }
                self.last_l = Some(l);
            }
        }
    }

    /// L = ½α ẋ_sᵀ M_d ẋ_s + ½ ẋ_mᵀ Λ_m ẋ_m + ½ eᵀ K_pm e (eq. 3.12 with the
    /// slave's desired inertia; see operator_site::config::check_coupling);
    /// for a slave without M_d, α ½ q̇ᵀ M q̇ of the slave arm instead.
    pub fn liapunov(&mut self, _cmd: &MasterCommand, state: &SlaveState) -> f64 {
        let model = self.operator.master.model.clone();
        operational_space(
            &model,
            &mut self.master_data,
            &self.master.arm.state.q,
            &self.master.arm.state.qd,
            &OpSpaceSettings {
                sigma_min: false,
                ..Default::default()
            },
        );
        let xd_m = self.operator.master.status.handle_twist.to_vector();
        let master_ke = 0.5 * xd_m.dot(&(self.master_data.lambda * xd_m));
        let info = self.remote.info(state.pose);
        let xd_s = state.twist.to_vector();
        // The slave's kinetic term: M_d for the laws that shape it
        // (impedance, ROIC), else the arm's own ½ q̇ᵀ M q̇ (eq. 5.3's).
        let slave_ke = if info.inertia.iter().all(|m| *m > 0.0) {
            0.5 * self.alpha
                * (0..6)
                    .map(|i| info.inertia[i] * xd_s[i] * xd_s[i])
                    .sum::<f64>()
        } else {
            let arm = &self.slave_arm;
            self.alpha
                * teleop_core::kinetic_energy::kinetic_energy(
                    &arm.model,
                    &mut self.slave_data,
                    &arm.state.q,
                    &arm.state.qd,
                )
        };
        let x_sm = self.operator.map.pose_to_master(&state.pose);
        let e = pose_error(&self.operator.master.status.handle_pose, &x_sm);
        let k = self.operator.coupling.stiffness;
        let pe = 0.5 * (0..6).map(|i| k[i] * e[i] * e[i]).sum::<f64>();
        master_ke + slave_ke + pe
    }

    /// Runs the whole scenario and returns the summary; a diverged arm ends it early.
    pub fn run(mut self) -> Summary {
        let ticks = (self.scenario.duration / self.period).round() as usize;
        for _ in 0..ticks {
            self.step();
            if self.summary.failure.is_some() {
                break;
            }
        }
        self.finish()
    }

    pub fn finish(mut self) -> Summary {
        let mut rt = self.summary.round_trip.clone();
        rt.sort_by(|a, b| a.total_cmp(b));
        self.summary.round_trip_p50 = rt.get(rt.len() / 2).copied().unwrap_or(0.0);
        self.summary.tracking_rms = if self.track_n > 0.0 {
            (self.track_sq / self.track_n).sqrt()
        } else {
            0.0
        };
        if self.felt_acc.2 > 0.0 {
            self.summary.felt_force = self.felt_acc.0 / self.felt_acc.2;
            self.summary.expected_felt_force = self.felt_acc.1 / self.felt_acc.2;
        }
        let m = &self.operator.map;
        self.summary.predicted_felt_ratio =
            (m.force_scale + self.alpha * m.position_scale) / m.force_scale;
        if let (Some(log), Some(a)) = (&self.phases, &self.operator.adaptive) {
            self.summary.adaptive = Some(log.summary(
                self.setup.operator.adaptive.mode,
                a.scheduler.paid,
                a.scheduler.cut_rises,
            ));
        }
        let g = &self.remote.controller.setup.gains;
        self.summary.slave_stiffness_end = match self.remote.controller.kind {
            remote_site::ControllerKind::Impedance | remote_site::ControllerKind::Roic => {
                g.impedance.stiffness[0]
            }
            _ => g.task_stiffness[0],
        };
        self.summary.passivity_master = self.operator.master.passivity;
        self.summary.passivity_slave = self.remote.passivity;
        self.summary.channel_created = teleop_link::passivity::channel_created(
            &self.operator.master.passivity,
            &self.remote.passivity,
        );
        self.summary
    }
}

/// One run of the delay sweep (`examples/delay_sweep.rs`, the passivity tests).
#[derive(Clone, Debug, Serialize)]
pub struct DelayRun {
    pub scenario: String,
    pub round_trip_ms: f64,
    pub jitter_ms: f64,
    pub loss: f64,
    pub passivity: &'static str,
    pub contact_peak: f64,
    /// Peak-to-peak contact force over the last 0.5 s before the hand lets go (N).
    pub late_oscillation: f64,
    /// The same over 0.5 s one second earlier (N): growth shows as late > early.
    pub early_oscillation: f64,
    /// Net energy the channel created, at the end and at its largest (J).
    pub created: f64,
    pub created_max: f64,
    pub dissipated_master: f64,
    pub master_gain_max: f64,
    pub slave_gain_max: f64,
    pub master_books: teleop_link::passivity::PortEnergy,
    pub slave_books: teleop_link::passivity::PortEnergy,
    pub tracking_rms: f64,
    pub stable: bool,
    /// |F| every 10 ms (t, N).
    #[serde(skip)]
    pub contact_series: Vec<(f64, f64)>,
}

/// Peak-to-peak of `series` over [t0, t1).
fn peak_to_peak(series: &[(f64, f64)], t0: f64, t1: f64) -> f64 {
    let (lo, hi) = series
        .iter()
        .filter(|(t, _)| *t >= t0 && *t < t1)
        .fold((f64::MAX, f64::MIN), |(lo, hi), (_, f)| {
            (lo.min(*f), hi.max(*f))
        });
    if hi >= lo {
        hi - lo
    } else {
        0.0
    }
}

/// Contact-force oscillation above which a hold against the wall counts as
/// unstable (N peak to peak over the scenario's measuring window; the
/// undelayed hold peaks at 4.7 N and holds still).
pub const OSCILLATION_LIMIT: f64 = 8.0;

/// Energy the channel may create before a run counts as unstable (J).
pub const CREATED_LIMIT: f64 = 0.01;

/// The wall scenario (or another) with the shipped pair, the given delay in
/// both directions and both sites' passivity mode.
pub fn delay_run(
    name: &str,
    mode: teleop_link::passivity::PassivityMode,
    delay: DelaySettings,
) -> DelayRun {
    let mut setup = Setup::default_pair();
    setup.delay = delay;
    setup.operator.passivity.mode = mode;
    setup.remote.passivity.mode = mode;
    let mut r = coupled_delay_run(CoupledRun::new(setup, scenario(name)).expect("shipped setup"));
    r.scenario = name.to_string();
    r.jitter_ms = delay.jitter_ms;
    r.loss = delay.loss;
    r
}

/// The wall scenario with `setup`'s pair (its delay ignored), the wall's
/// stiffness `wall` (N/m), both sites' passivity mode, and each
/// direction's delay on its own: `up` ticks before the remote reads a command, `down` before the
/// operator reads a state. The round trip at use is `1 + up + down` ticks:
/// one tick is the loop's own (a command sent at tick k is answered for
/// tick k + 1), as with the remote's tick locked to the commands' phase; a
/// free-running remote adds a tick half the time (docs/MEASUREMENTS.md).
pub fn loop_run(
    mut setup: Setup,
    mode: teleop_link::passivity::PassivityMode,
    wall: f64,
    up: u32,
    down: u32,
) -> DelayRun {
    setup.operator.passivity.mode = mode;
    setup.remote.passivity.mode = mode;
    let period = setup.operator.period.0;
    let mut sc = scenario("wall");
    sc.walls[0].stiffness = wall;
    let mut run = CoupledRun::new(setup, sc).expect("shipped setup");
    // A tick less a microsecond: the delay line compares times in floating point.
    let ticks = |n: u32| (n as f64 * period * 1e3 - 1e-3).max(0.0);
    run.to_remote.line.settings.delay_ms = ticks(up);
    run.to_operator.line.settings.delay_ms = ticks(down);
    let mut r = coupled_delay_run(run);
    r.scenario = format!("wall {wall} N/m");
    r.round_trip_ms = (1 + up + down) as f64 * period * 1e3;
    r
}

/// Runs `run` to its end and judges its hold against the wall, as a
/// [`DelayRun`] (its scenario's name left empty): [`delay_run`] on a run
/// built by hand (another plant).
pub fn coupled_delay_run(run: CoupledRun) -> DelayRun {
    let delay = run.to_remote.line.settings;
    let mode = run.operator.config.passivity.mode;
    let sc = &run.scenario;
    let [w0, w1] = sc
        .measure_window
        .unwrap_or([sc.duration - 0.5, sc.duration]);
    let s = run.run();
    // The hold: the scenario's measuring window (late) and 0.8 s before it (early).
    let late = peak_to_peak(&s.contact_series, w0, w1);
    let early = peak_to_peak(&s.contact_series, w0 - 0.8, w1 - 0.8);
    DelayRun {
        scenario: String::new(),
        round_trip_ms: 2.0 * delay.delay_ms,
        jitter_ms: delay.jitter_ms,
        loss: delay.loss,
        passivity: mode.name(),
        contact_peak: s.contact_peak,
        late_oscillation: late,
        early_oscillation: early,
        created: s.channel_created,
        created_max: s.channel_created_max,
        dissipated_master: s.passivity_master.dissipated,
        master_gain_max: s.passivity_master.gain_max,
        master_books: s.passivity_master,
        slave_books: s.passivity_slave,
        slave_gain_max: s.passivity_slave.gain_max,
        tracking_rms: s.tracking_rms,
        stable: late < OSCILLATION_LIMIT
            && s.channel_created_max <= CREATED_LIMIT
            && s.contact_peak.is_finite(),
        contact_series: s.contact_series,
    }
}

/// The round-trip delay (s) above which the plain probe method is expected
/// to go unstable against the wall scenario's wall (Colgate–Brown: a
/// sampled and delayed spring K felt at the handle needs damping
/// b > K (T/2 + d)), returned with the bound the operator's arm damping
/// would give if it acted on the handle directly. K = σ s (K_ps ∥ K_wall);
/// b = the handle's damping D_h + K_vm: the operator's arm damping B_a acts
/// on the hand, which holds the handle through the grip spring, and at the
/// bounce frequency (≈ 5 Hz) that spring passes little of it — the sweep
/// agrees with the handle-only bound, not with the one that counts B_a.
pub fn colgate_brown_round_trip() -> (f64, f64) {
    let setup = Setup::default_pair();
    let sc = scenario("wall");
    let k_wall = sc.walls[0].stiffness;
    let slave = remote_site::arm_setup::SlaveSetup::resolve(
        &setup.slave,
        &setup.remote,
        Some(&setup.slave_q0),
    )
    .expect("the shipped slave");
    let k_ps = slave.gains.impedance.stiffness[0];
    let k_eff = k_ps * k_wall / (k_ps + k_wall);
    let m = &setup.operator.mapping;
    let k = m.force_scale * m.scale() * k_eff;
    let k_vm =
        setup.operator.master.alpha * m.scale() * m.scale() * slave.gains.impedance.damping[0];
    let b = setup.operator.master.handle_damping[0] + k_vm;
    let half = setup.operator.period.0 / 2.0;
    (b / k - half, (b + sc.hand.arm_damping) / k - half)
}

/// A site program started by a test. Dropping it kills and reaps the
/// process, so a failing test leaves nothing running.
#[derive(Debug)]
pub struct SiteProcess {
    child: Option<std::process::Child>,
    /// Where the program writes its JSON summary (`--summary`).
    pub summary: PathBuf,
    /// Its standard error, kept for the failure message.
    pub stderr: PathBuf,
    name: String,
}

impl SiteProcess {
    /// Starts `program` (`remote-site` or `operator-site`) with `args`, a
    /// `--summary` file of its own, standard output discarded and standard
    /// error kept; `tag` names the files.
    pub fn start(program: &str, args: &[String], tag: &str) -> Self {
        let dir = std::env::temp_dir();
        let stem = format!("{program}-{tag}-{}", std::process::id());
        let summary = dir.join(format!("{stem}.json"));
        let stderr = dir.join(format!("{stem}.err"));
        let _ = std::fs::remove_file(&summary);
        let child = std::process::Command::new(bin(program))
            .current_dir(repo())
            .args(args)
            .arg("--summary")
            .arg(&summary)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&stderr).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("starting {program}: {e}"));
        Self {
            child: Some(child),
            summary,
            stderr,
            name: format!("{program} {}", args.join(" ")),
        }
    }

    pub fn id(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    /// Kills the process now (SIGKILL), as a crash or a pulled plug would.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Waits for a clean exit and returns the summary; panics with the
    /// program's standard error otherwise.
    pub fn finish(mut self) -> serde_json::Value {
        let status = self.child.take().expect("running").wait().expect("wait");
        let err = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        assert!(status.success(), "{} exited {status}:\n{err}", self.name);
        let text = std::fs::read_to_string(&self.summary)
            .unwrap_or_else(|e| panic!("{}: no summary ({e}):\n{err}", self.name));
        let _ = std::fs::remove_file(&self.summary);
        let _ = std::fs::remove_file(&self.stderr);
        serde_json::from_str(&text).expect("summary JSON")
    }

    /// Waits for the exit and returns its status and standard error.
    pub fn exit(mut self) -> (std::process::ExitStatus, String) {
        let status = self.child.take().expect("running").wait().expect("wait");
        let err = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let _ = std::fs::remove_file(&self.stderr);
        (status, err)
    }
}

impl Drop for SiteProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Arguments as owned strings.
pub fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// A TCP forwarder on loopback between an operator site and a remote site
/// that adds a latency step to one direction: from `step_after` on, what the
/// client (the operator) sends reaches the server (the remote) `step` later.
/// The kernel here has no netem; this delays the bytes on the wire, outside
/// the sites' own receive paths.
#[derive(Debug)]
pub struct LatencyStepProxy {
    pub port: u16,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl LatencyStepProxy {
    pub fn start(
        upstream: u16,
        step_after: std::time::Duration,
        step: std::time::Duration,
    ) -> Self {
        use std::io::{Read, Write};
        use std::sync::atomic::{AtomicBool, Ordering};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("proxy bind");
        let port = listener.local_addr().unwrap().port();
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let stop_accept = stop.clone();
        let t0 = std::time::Instant::now();
        std::thread::spawn(move || {
            for client in listener.incoming() {
                if stop_accept.load(Ordering::Relaxed) {
                    return;
                }
                let Ok(client) = client else { continue };
                let Ok(server) = std::net::TcpStream::connect(("127.0.0.1", upstream)) else {
                    continue;
                };
                let _ = client.set_nodelay(true);
                let _ = server.set_nodelay(true);
                // Server → client: as is.
                let (mut sr, mut cw) = (server.try_clone().unwrap(), client.try_clone().unwrap());
                std::thread::spawn(move || {
                    let mut buf = [0u8; 65536];
                    while let Ok(n) = sr.read(&mut buf) {
                        if n == 0 || cw.write_all(&buf[..n]).is_err() {
                            break;
                        }
                    }
                    let _ = cw.shutdown(std::net::Shutdown::Both);
                });
                // Client → server: through a queue that holds each chunk until it is due.
                let (tx, rx) = std::sync::mpsc::channel::<(std::time::Instant, Vec<u8>)>();
                let mut cr = client;
                std::thread::spawn(move || {
                    let mut buf = [0u8; 65536];
                    while let Ok(n) = cr.read(&mut buf) {
                        if n == 0 {
                            break;
                        }
                        let now = std::time::Instant::now();
                        let delay = if now - t0 >= step_after {
                            step
                        } else {
                            std::time::Duration::ZERO
                        };
                        if tx.send((now + delay, buf[..n].to_vec())).is_err() {
                            break;
                        }
                    }
                });
                let mut sw = server;
                std::thread::spawn(move || {
                    while let Ok((due, bytes)) = rx.recv() {
                        let now = std::time::Instant::now();
                        if due > now {
                            std::thread::sleep(due - now);
                        }
                        if sw.write_all(&bytes).is_err() {
                            break;
                        }
                    }
                    let _ = sw.shutdown(std::net::Shutdown::Both);
                });
            }
        });
        Self { port, stop }
    }
}

impl Drop for LatencyStepProxy {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        // Wake the accept loop so it sees the flag.
        let _ = std::net::TcpStream::connect(("127.0.0.1", self.port));
    }
}

/// A test that cannot run here (a missing tool or privilege): under
/// `CI=true` that is a failure, elsewhere a printed skip. Returns so the
/// test can `return` after it.
pub fn skip(reason: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{reason}; CI=true requires it (.ci/run installs and starts what the tests need)");
    }
    println!("skipped: {reason}");
}

/// A TCP endpoint on loopback at a port free now (`tcp/127.0.0.1:PORT`).
pub fn loopback_endpoint() -> String {
    format!(
        "tcp/127.0.0.1:{}",
        teleop_link::transport::free_port().unwrap()
    )
}

/// Whether `python3` imports every module in `modules` (`"rosbags, zenoh"`).
pub fn python_has(modules: &str) -> bool {
    std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A helper program started by a test in its own process group, killed as
/// a group when dropped (panics included). A launcher such as pyenv's
/// `rerun` shim starts the real program as its child: killing the launcher
/// alone leaves the server running.
#[derive(Debug)]
pub struct ProcessGroup(Option<std::process::Child>);

impl ProcessGroup {
    pub fn spawn(cmd: &mut std::process::Command) -> std::io::Result<Self> {
        use std::os::unix::process::CommandExt;
        cmd.process_group(0).spawn().map(|c| Self(Some(c)))
    }

    /// Stops every process of the group: SIGINT (a server flushes what it
    /// writes), then SIGKILL for whatever is left after 5 s; reaps the leader.
    pub fn kill(&mut self) {
        let Some(mut c) = self.0.take() else { return };
        let group = format!("-{}", c.id());
        let signal = |s: &str| {
            std::process::Command::new("kill")
                .args([s, "--", &group])
                .stderr(std::process::Stdio::null())
                .status()
                .is_ok_and(|st| st.success())
        };
        signal("-INT");
        let t0 = std::time::Instant::now();
        while signal("-0") && t0.elapsed() < std::time::Duration::from_secs(5) {
            let _ = c.try_wait();
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        signal("-KILL");
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for ProcessGroup {
    fn drop(&mut self) {
        self.kill();
    }
}
