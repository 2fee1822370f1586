//! The lock-step harness: the operator site, the remote site, both
//! simulated arms and the operator's hand stepped on one simulated clock,
//! with an in-memory link ([`Link`]) that carries the same bytes the
//! network carries (and can delay them by whole ticks). Each site runs its
//! own tick, the one the programs run.

mod link;
mod setup;
mod summary;

pub use link::Link;
pub use setup::Setup;
pub use summary::Summary;

use operator_site::config::{check_coupling, Coupling};
use operator_site::io::{ArmMaster, MasterIo};
use operator_site::OperatorNode;
use remote_site::node::RemoteNode;
use teleop_core::arm_io::JointState;
use teleop_core::opspace::{operational_space, OpSpaceSettings};
use teleop_core::{pose_error, Data};
use teleop_link::delay::DelaySettings;
use teleop_link::messages::{MasterCommand, SlaveState};
use teleop_link::site_clock::SiteClock;
use teleop_link::wire::{
    decode_master, decode_slave, encode_master, encode_slave, StreamFilter, MASTER_LEN, SLAVE_LEN,
};
use teleop_sim::{Environment, FtSensorSettings, Scenario, SimArm, SimArmSettings, SimMaster};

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
    /// The simulated master with the scenario's hand, behind the operator
    /// site's master type (as the program holds its master).
    pub master: MasterIo<SimMaster>,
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
    slave_state: JointState,
    alpha: f64,
    master_data: Data,
    slave_data: Data,
    pub summary: Summary,
    last_l: Option<f64>,
    /// The adaptive layer's dither work at the first L sample after the release (J).
    dither_work_at_release: Option<f64>,
    track_sq: f64,
    track_n: f64,
    felt_acc: (f64, f64, f64),
    phases: Option<operator_site::master::adaptive::PhaseLog>,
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

impl CoupledRun {
    /// The simulated master (the arm and the hand on it).
    pub fn sim_master(&self) -> &SimMaster {
        match &self.master {
            MasterIo::Arm(m) => &m.io,
            MasterIo::Device(_) => unreachable!("the harness drives an arm master"),
        }
    }

    pub fn sim_master_mut(&mut self) -> &mut SimMaster {
        match &mut self.master {
            MasterIo::Arm(m) => &mut m.io,
            MasterIo::Device(_) => unreachable!("the harness drives an arm master"),
        }
    }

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
            master: MasterIo::Arm(ArmMaster::new(
                SimMaster::new(master_arm, Some(scenario.clone())),
                n_m,
            )),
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
            slave_state: JointState::zeros(n_s),
            alpha,
            last_l: None,
            dither_work_at_release: None,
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
        let out = self.operator.tick(t_o, arrival.as_ref(), &mut self.master);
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
                // A refusal is kept in `remote.refused`; the slave stays disengaged.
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
                operator_site::master::adaptive::PhaseLog::new(
                    &self.scenario.hand_stiffness_phases(),
                )
            });
            log.record(t, a);
        }
        use teleop_core::arm_io::ArmIo;
        if self.summary.failure.is_none() {
            let failure = match &self.slave_plant {
                Some(p) => p.0.failure(),
                None => self.slave_arm.failure(),
            };
            if let Some(why) = failure {
                self.summary.failure = Some(format!("slave: {why}"));
            } else if let Some(why) = self.sim_master().arm.failure() {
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
        if cmd.engaged && self.sim_master().operator.hand.grasped && !state.holding && t > 0.5 {
            let e = (cmd.pose.translation.vector - state.pose.translation.vector).norm();
            self.track_sq += e * e;
            self.track_n += 1.0;
            self.summary.tracking_max = self.summary.tracking_max.max(e);
            if !contact.active {
                self.summary.tracking_max_free = self.summary.tracking_max_free.max(e);
            }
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
            let released = self
                .sim_master()
                .operator
                .released_at
                .is_some_and(|r| t > r + 0.05);
            // With adaptive impedance, its tank less the dither's work since
            // the release joins L: what pays gain rises, and what the
            // dither put in.
            let adaptive = match &self.operator.adaptive {
                Some(a) if released => {
                    let from = *self.dither_work_at_release.get_or_insert(a.dither_work);
                    a.scheduler.tank - (a.dither_work - from)
                }
                Some(a) => a.scheduler.tank,
                None => 0.0,
            };
            let l = self.liapunov(cmd, state) + adaptive;
            self.summary.liapunov.push((t, l));
            if released {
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
        let MasterIo::Arm(m) = &self.master else {
            unreachable!("the harness drives an arm master")
        };
        operational_space(
            &model,
            &mut self.master_data,
            &m.io.arm.state.q,
            &m.io.arm.state.qd,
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
