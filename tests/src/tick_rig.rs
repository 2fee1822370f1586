//! The remote site's tick on its own ([`RemoteNode::tick`], the program's
//! code), for the benchmarks and diagnostics that measure it: impedance with
//! every redundancy objective, a command arriving each tick, an arm that
//! reports a constant joint state and wrist wrench, and, when logging is on,
//! the sample the remote site's loop fills.

use nalgebra::{DVector, Vector3};
use remote_site::lockstep::{default_slave, every_objective, slave_home};
use remote_site::node::RemoteNode;
use remote_site::RemoteConfig;
use teleop_core::arm_io::{JointState, WristWrench};
use teleop_core::{Twist, Wrench};
use teleop_link::messages::{MasterCommand, SlaveState};
use teleop_link::stream_filter::Arrival;
use teleop_sim::StillArm;
use teleop_site::viz::{Sample, SiteScene, Viz};

#[derive(Debug)]
pub struct Rig {
    pub node: RemoteNode,
    cmd: MasterCommand,
    arm: StillArm,
    state: JointState,
    k: u64,
}

impl Default for Rig {
    fn default() -> Self {
        Self::new()
    }
}

impl Rig {
    pub fn new() -> Self {
        let q = slave_home();
        let config = RemoteConfig {
            redundancy: every_objective(),
            ..Default::default()
        };
        let mut node = RemoteNode::new(default_slave(), config, &q).unwrap();
        let s = node.step(0.0, &q, &DVector::zeros(7), None);
        let remote = node.session;
        Self {
            node,
            cmd: MasterCommand {
                seq: 0,
                time: 0.0,
                pose: s.pose,
                twist: Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros()),
                elbow: None,
                engaged: true,
                enabled: true,
                session: 1,
                energy_in: 0.0,
                passivity: false,
                gains: None,
                remote,
                wave: None,
            },
            arm: StillArm {
                qd: DVector::from_element(7, 0.02),
                q,
                wrench: Some(WristWrench {
                    wrench_in_sensor: Wrench::new(Vector3::new(1.0, -2.0, 3.0), Vector3::zeros()),
                }),
            },
            state: JointState::zeros(7),
            k: 0,
        }
    }

    /// The scene the rig's samples belong to (the slave, 13 plots, one arrow).
    pub fn scene() -> SiteScene {
        SiteScene {
            site: "remote".into(),
            arm: "slave".into(),
            model: default_slave(),
            base_scale: 1.0,
            rgba: [230, 230, 235, 255],
            scalar_names: (0..13).map(|_| "value").collect(),
            arrow_names: vec!["contact_force"],
            extent: 1.0,
            boxes: Vec::new(),
            elbow_frame: None,
            kinetic_energy: None,
        }
    }

    /// The next tick's time (s) and the control step itself.
    pub fn step(&mut self) -> (f64, SlaveState) {
        self.k += 1;
        let now = self.k as f64 * 0.001;
        self.cmd.seq = self.k;
        self.cmd.time = now;
        let arrival = Arrival {
            msg: self.cmd,
            at: now,
            age: 0.0,
        };
        let s = self
            .node
            .tick(now, Some(&arrival), &mut self.arm, &mut self.state);
        (now, s)
    }

    /// What the remote site's loop does with logging on, when the logger
    /// wants a sample at `now`: fill it and hand it over. Whether it did.
    pub fn hand_over(&self, now: f64, s: &SlaveState, viz: &Viz, sample: &mut Sample) -> bool {
        if !viz.wants(now) {
            return false;
        }
        sample.sim_time = now;
        sample.base = Some([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        for i in 0..7 {
            sample.q[i] = self.state.q[i];
        }
        sample.target = Some(teleop_site::viz::pose7(&s.pose));
        sample.arrows[0].vector = (s.wrench.force * 0.01).into();
        sample.arrows[0].shown = true;
        let e = &self.node.controller.status.pose_error;
        for i in 0..13 {
            sample.scalars[i] = e[i % 6];
        }
        viz.offer(sample);
        true
    }

    /// One tick, logging off (None) or on; whether it handed a sample over.
    pub fn tick(&mut self, viz: Option<(&Viz, &mut Sample)>) -> bool {
        let (now, s) = self.step();
        let carried = viz.is_some_and(|(viz, sample)| self.hand_over(now, &s, viz, sample));
        std::hint::black_box(&s);
        carried
    }
}
