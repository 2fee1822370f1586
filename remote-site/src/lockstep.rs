//! Running a slave controller against a simulated slave on one simulated
//! clock (no network): the harness of the tests and of `remote-site table2`.

use std::sync::Arc;

use nalgebra::{DVector, IsometryMatrix3};
use teleop_core::arm_io::{ArmIo, JointState};
use teleop_core::{ChainSpec, Model, Twist, Wrench};
use teleop_sim::{Environment, FtSensorSettings, SimArm, SimArmSettings};

use crate::config::{ControllerKind, RemoteConfig};
use crate::controller::{SlaveController, SlaveReference};

/// The shipped 7-DOF slave.
pub fn default_slave() -> Arc<Model> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");
    Arc::new(Model::from_urdf_file(path, &ChainSpec::default()).expect("robots/slave7.urdf loads"))
}

/// A comfortable start configuration of slave7: elbow up, tool pointing down.
pub fn slave_home() -> DVector<f64> {
    DVector::from_vec(vec![0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
}

/// An engaged, enabled operator command holding `pose` still: number
/// `seq`, sent at `time`, for the remote session `remote` (what a test's
/// operator sends a node each tick).
pub fn still_command(
    seq: u64,
    time: f64,
    pose: IsometryMatrix3<f64>,
    remote: u32,
) -> teleop_link::messages::MasterCommand {
    teleop_link::messages::MasterCommand {
        seq,
        time,
        pose,
        twist: Twist::default(),
        elbow: None,
        engaged: true,
        enabled: true,
        session: 3,
        energy_in: 0.0,
        passivity: false,
        gains: None,
        remote,
        wave: None,
    }
}

/// One sample of a run.
#[derive(Clone, Debug)]
pub struct Sample {
    pub time: f64,
    pub tool_pose: IsometryMatrix3<f64>,
    pub tool_twist: Twist,
    pub q: DVector<f64>,
    pub qd: DVector<f64>,
    /// The controller's F_s estimate.
    pub wrench_estimate: Wrench,
    /// The true contact wrench at the tool (simulation).
    pub contact: Wrench,
    pub holding: bool,
}

/// A plant the lock-step harness runs: the arm's [`ArmIo`] and the
/// simulation's view of it.
pub trait Plant: ArmIo {
    /// Simulated time (s).
    fn time(&self) -> f64;
    /// The tool centre's pose (base frame), from the plant's own physics.
    fn tool_pose(&mut self) -> IsometryMatrix3<f64>;
    /// The tool centre's twist (base frame).
    fn tool_twist(&mut self) -> Twist;
    /// A wrench (base frame) pressing on the tool centre from now on.
    fn set_probe(&mut self, wrench: Wrench);
}

impl Plant for SimArm {
    fn time(&self) -> f64 {
        self.time
    }
    fn tool_pose(&mut self) -> IsometryMatrix3<f64> {
        SimArm::tool_pose(self)
    }
    fn tool_twist(&mut self) -> Twist {
        SimArm::tool_twist(self)
    }
    fn set_probe(&mut self, wrench: Wrench) {
        self.external_wrench = wrench;
    }
}

#[cfg(feature = "mujoco")]
impl Plant for teleop_sim::mujoco::MujocoArm {
    fn time(&self) -> f64 {
        teleop_sim::mujoco::MujocoArm::time(self)
    }
    fn tool_pose(&mut self) -> IsometryMatrix3<f64> {
        teleop_sim::mujoco::MujocoArm::tool_pose(self)
    }
    fn tool_twist(&mut self) -> Twist {
        teleop_sim::mujoco::MujocoArm::tool_twist(self)
    }
    fn set_probe(&mut self, wrench: Wrench) {
        self.set_external_wrench(wrench);
    }
}

/// A slave arm and its controller on one clock: the project's simulator
/// by default, any [`Plant`] (MuJoCo) otherwise.
#[derive(Debug)]
pub struct SlaveRig<A: Plant = SimArm> {
    pub arm: A,
    pub controller: SlaveController,
    pub period: f64,
    state: JointState,
}

impl SlaveRig<SimArm> {
    /// `kind` overrides the configuration's controller. The simulated arm
    /// has the URDF's joint friction and a wrist sensor at the link the
    /// controller chose ([`crate::arm_setup::SlaveSetup`]).
    pub fn new(
        model: Arc<Model>,
        config: RemoteConfig,
        kind: ControllerKind,
        q0: &DVector<f64>,
        environment: Environment,
    ) -> Result<Self, teleop_core::Invalid> {
        let setup = crate::arm_setup::SlaveSetup::resolve(&model, &config, Some(q0))?;
        let settings = SimArmSettings {
            sensor: Some(FtSensorSettings {
                frame: setup.sensor,
                ..Default::default()
            }),
            ..Default::default()
        };
        Self::with_arm_settings(model, config, kind, q0, environment, settings)
    }

    /// As [`SlaveRig::new`] with explicit simulated-arm settings.
    pub fn with_arm_settings(
        model: Arc<Model>,
        config: RemoteConfig,
        kind: ControllerKind,
        q0: &DVector<f64>,
        environment: Environment,
        settings: SimArmSettings,
    ) -> Result<Self, teleop_core::Invalid> {
        let arm = SimArm::new(model.clone(), settings, environment, q0)?;
        let friction = (
            arm.settings.viscous_friction.clone(),
            arm.settings.coulomb_friction.clone(),
        );
        Self::on_plant(arm, model, config, kind, q0, &friction.0, &friction.1)
    }
}

impl<A: Plant> SlaveRig<A> {
    /// The controller `kind` of `config` on `arm`, started at `q0`; it
    /// cancels the plant's joint friction (`viscous`, `coulomb` per joint,
    /// or the URDF's when empty) in its configured fraction.
    pub fn on_plant(
        arm: A,
        model: Arc<Model>,
        mut config: RemoteConfig,
        kind: ControllerKind,
        q0: &DVector<f64>,
        viscous: &[f64],
        coulomb: &[f64],
    ) -> Result<Self, teleop_core::Invalid> {
        config.controller.kind = kind;
        let period = config.controller.period;
        let mut controller = SlaveController::new(model.clone(), config, q0)?;
        cancel_friction(&mut controller, viscous, coulomb);
        // Analysis steps its references on purpose (steps, perturbed starts).
        controller.reference_rate_checks = false;
        Ok(Self {
            arm,
            controller,
            period,
            state: JointState::zeros(model.nv()),
        })
    }

    /// One control tick followed by one control period of physics.
    pub fn tick(&mut self, reference: Option<&SlaveReference>) {
        control_tick(
            &mut self.controller,
            &mut self.arm,
            &mut self.state,
            reference,
            self.period,
        );
    }

    /// The current sample.
    pub fn sample(&mut self) -> Sample {
        let _ = self.arm.read_state(&mut self.state);
        Sample {
            time: self.arm.time(),
            tool_pose: self.arm.tool_pose(),
            tool_twist: self.arm.tool_twist(),
            q: self.state.q.clone(),
            qd: self.state.qd.clone(),
            wrench_estimate: self.controller.status.wrench,
            contact: self.arm.contact_wrench().unwrap_or_default(),
            holding: self.controller.status.holding,
        }
    }

    /// Runs `seconds` with a reference given by `reference(t)`, sampling every tick.
    pub fn run(
        &mut self,
        seconds: f64,
        mut reference: impl FnMut(f64) -> Option<SlaveReference>,
    ) -> Vec<Sample> {
        let ticks = (seconds / self.period).round() as usize;
        let mut out = Vec::with_capacity(ticks);
        for _ in 0..ticks {
            let r = reference(self.arm.time());
            self.tick(r.as_ref());
            out.push(self.sample());
        }
        out
    }
}

/// The shipped slave at [`slave_home`] in MuJoCo with `environment`, its
/// wrist sensor at the link its setup chose, the default configuration's
/// controller `kind`; the controller cancels the URDF's friction, which
/// MuJoCo has.
#[cfg(feature = "mujoco")]
pub fn default_mujoco_rig(
    kind: ControllerKind,
    environment: &Environment,
) -> SlaveRig<teleop_sim::mujoco::MujocoArm> {
    use teleop_sim::mujoco::{MujocoArm, MujocoSettings};
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");
    let model = default_slave();
    let config = RemoteConfig::default();
    let q0 = slave_home();
    let setup = crate::arm_setup::SlaveSetup::resolve(&model, &config, Some(&q0))
        .expect("the shipped slave's setup");
    let arm = MujocoArm::new(
        model.clone(),
        &std::fs::read_to_string(path).expect("robots/slave7.urdf"),
        path,
        MujocoSettings {
            sensor_frame: Some(setup.sensor),
            ..Default::default()
        },
        environment,
        &q0,
        config.controller.period,
    )
    .expect("MuJoCo compiles the shipped slave");
    SlaveRig::on_plant(arm, model, config, kind, &q0, &[], &[])
        .expect("a rig for the shipped slave")
}

/// The controller cancels a plant's joint friction, in its configured
/// fraction: `viscous` and `coulomb` per joint, or the URDF's when empty.
pub fn cancel_friction(controller: &mut SlaveController, viscous: &[f64], coulomb: &[f64]) {
    let model = controller.model.clone();
    let fraction = controller.config.controller.friction_compensation;
    let plant = |given: &[f64], urdf: &dyn Fn(usize) -> f64| {
        DVector::from_fn(model.nv(), |i, _| {
            fraction * if given.is_empty() { urdf(i) } else { given[i] }
        })
    };
    controller.friction = teleop_core::friction::FrictionModel {
        viscous: plant(viscous, &|i| model.joints[i].damping),
        coulomb: plant(coulomb, &|i| model.joints[i].friction),
    };
}

/// The lock-step tick over any plant: read, the controller's step, write,
/// then one control period of the plant's physics (`ArmIo::finish_tick`).
pub fn control_tick(
    controller: &mut SlaveController,
    arm: &mut dyn ArmIo,
    state: &mut JointState,
    reference: Option<&SlaveReference>,
    period: f64,
) {
    let _ = arm.read_state(state);
    let w = arm.read_wrist_wrench();
    let tau = controller.step(&state.q, &state.qd, w.as_ref(), reference, period);
    // A non-finite command never leaves the controller; if it did, the arm refuses it.
    let _ = arm.write_torques(tau);
    arm.finish_tick(period);
}

/// A reference that holds a fixed pose.
pub fn fixed(pose: IsometryMatrix3<f64>) -> SlaveReference {
    SlaveReference {
        pose,
        twist: Twist::default(),
        elbow: None,
        time: 0.0,
        received: 0.0,
    }
}

/// Every redundancy objective switched on, with an elbow obstacle in reach:
/// the worst-case configuration of the tick bench and the allocation test.
pub fn every_objective() -> crate::config::RedundancyConfig {
    crate::config::RedundancyConfig {
        elbow_tracking_weight: 1.0,
        elbow_obstacle_weight: 1.0,
        elbow_obstacles: vec![crate::config::Region {
            center: [0.3, 0.3, 0.4],
            radius: 0.1,
        }],
        elbow_obstacle_influence: 0.5,
        mechanical_advantage_weight: 1.0,
        velocity_ratio_weight: 1.0,
        joint_limit_threshold: 1.0,
        ..Default::default()
    }
}
