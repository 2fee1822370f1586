//! The slave in MuJoCo (feature `mujoco`): a physics engine the controllers
//! do not share, behind [`ArmIo`] like [`crate::SimArm`].
//!
//! MuJoCo 3.17 (through `mujoco-rs`) compiles the arm's URDF itself, with
//! static bodies kept apart (`fusestatic` off) so that the wrist sensor can
//! sit between the flange and the tool. The scene is added with MuJoCo's
//! model-editing API:
//!
//! ```text
//! links      a capsule along each link, origin to the next joint's origin
//!            (radius `link_radius`; the last one's cap ends at the wrist sensor,
//!            or at the tool centre without one), a rod of half the tool's
//!            radius from the sensor to the tool, and the tool's sphere (`tool_radius`)
//! obstacles  the environment's planes, boxes and spheres (the scenario's walls),
//!            touched by the tool's sphere alone, as in the project's simulator
//!            (a vertical wall would otherwise meet the wrist before the tool),
//!            contact as MuJoCo's soft constraint of impedance 0.01, solref
//!            direct scaled towards K_E and B_E (see `new`; what MuJoCo renders
//!            is measured), friction μ
//! bodies     the environment's scene bodies (a free box to push, a table, a
//!            sphere by the elbow), touched by every link; MuJoCo's default contact
//! floor      a plane at z = `floor` when set, touched by every link
//! sensor     MuJoCo `force` and `torque` sensors at a site on the tool body at
//!            the sensor frame: the wrench the flange side exerts on the tool;
//!            the reading reported is its opposite, the wrench the tool exerts
//!            on the sensor (the convention of [`crate::ft_sensor`])
//! ```
//! Collisions: the arm's links (contype 1, conaffinity 2) meet the world's
//! objects (contype 2, conaffinity 1), never each other; the tool (contype
//! 1 | 4) also meets the obstacles (contype 8, conaffinity 4). Joint torques go in as
//! `qfrc_applied` (saturated at the URDF's effort limits); joint damping,
//! friction (MuJoCo's `frictionloss`) and limits are the URDF's, as MuJoCo
//! reads them, unless the settings give the friction (Table 2's ideal
//! joints). A probe wrench at the tool centre goes in as `xfrc_applied`. Each control period is split into steps of `timestep`
//! (MuJoCo's own, the `implicitfast` integrator).
//!
//! The mapping to the project's model is by joint name; the tool is the
//! model's tool frame (its URDF link, a MuJoCo body of its own) and the
//! sensor site sits on it at the sensor frame. `tests/mujoco.rs` checks that both engines put every
//! frame in the same place and compute the same mass matrix.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_editing::MjsBody;
use nalgebra::{DVector, IsometryMatrix3, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};
use teleop_core::{Model, Twist, Wrench};

use crate::environment::{Environment, SceneBodyKind, Shape};

/// The MuJoCo this plant is built against.
pub const VERSION: &str = "3.17.0";

/// Settings of the MuJoCo plant. Units SI; defaults in brackets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MujocoSettings {
    /// Longest MuJoCo timestep (s) [0.0005]: each control period is split
    /// into the fewest equal steps no longer than this.
    pub timestep: f64,
    /// Radius of the capsule along each link (m) [0.035].
    pub link_radius: f64,
    /// Radius of the tool tip's sphere (m) [0.015, as the simulated arm's].
    pub tool_radius: f64,
    /// A floor plane at this height (m, base frame) [none].
    pub floor: Option<f64>,
    /// Link whose origin is the tool centre [the model's tip].
    pub tool_frame: Option<String>,
    /// Link of the wrist sensor's frame [none: no sensor].
    pub sensor_frame: Option<String>,
    /// Viscous joint friction (N·m·s/rad), one per joint [empty: the URDF's
    /// damping, as MuJoCo reads it].
    pub viscous_friction: Vec<f64>,
    /// Coulomb joint friction (N·m, MuJoCo's `frictionloss`), one per joint
    /// [empty: the URDF's friction].
    pub coulomb_friction: Vec<f64>,
}

impl Default for MujocoSettings {
    fn default() -> Self {
        Self {
            timestep: 0.0005,
            link_radius: 0.035,
            tool_radius: 0.015,
            floor: None,
            tool_frame: None,
            sensor_frame: None,
            viscous_friction: Vec::new(),
            coulomb_friction: Vec::new(),
        }
    }
}

/// Why a MuJoCo plant could not be built.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    #[error("MuJoCo could not read {path}: {message}")]
    Parse { path: String, message: String },
    #[error("MuJoCo could not compile the scene: {0}")]
    Compile(String),
    #[error("{0}")]
    Mismatch(String),
    #[error("mujoco.{field} = {value}: {allowed}")]
    Invalid {
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },
}

/// MuJoCo's constraint impedance d of every obstacle (solimp's d_0 = d_width):
/// constant, so that the contact is linear in the depth, and small, so that
/// the contact is a spring-damper and not a near-rigid constraint.
pub const IMPEDANCE: f64 = 0.01;

/// MuJoCo's contype / conaffinity bits: the arm's links, its tool, the
/// world's objects (every link touches them), the obstacles (the tool alone).
const ARM: (i32, i32) = (1, 2);
const TOOL: (i32, i32) = (1 | 4, 2);
const WORLD: (i32, i32) = (2, 1);
const OBSTACLE: (i32, i32) = (8, 4);
/// A box to push: it meets the links, the tool and the world's objects.
const MOVABLE: (i32, i32) = (2, 1 | 2);

/// The slave arm in MuJoCo.
#[derive(Debug)]
pub struct MujocoArm {
    pub model: Arc<Model>,
    data: MjData<Arc<MjModel>>,
    mj: Arc<MjModel>,
    pub settings: MujocoSettings,
    qpos: Vec<usize>,
    dof: Vec<usize>,
    effort: Vec<f64>,
    tau: Vec<f64>,
    /// MuJoCo steps per control period.
    steps: usize,
    /// The sensor's force and torque addresses in `sensordata`.
    sensor: Option<(usize, usize)>,
    /// The tool's MuJoCo body (its origin is the tool centre); which geoms are the arm's.
    tool_body: usize,
    arm_geom: Vec<bool>,
    stopped: bool,
    failure: Option<String>,
    /// MuJoCo's bodies of the scene's free boxes, in the scene's order.
    free_bodies: Vec<usize>,
    /// A wrench applied at the tool centre (base frame), as a probe.
    external_wrench: Wrench,
    /// Simulated time (s) since the plant was built.
    time: f64,
    /// The contact forces on the arm and on the tool (base frame), summed
    /// once per state ([`MujocoArm::contact_forces`]).
    contacts: (Vector3<f64>, Vector3<f64>),
}

fn isometry(pos: &[f64; 3], quat: &[f64; 4]) -> IsometryMatrix3<f64> {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        quat[0], quat[1], quat[2], quat[3],
    ));
    IsometryMatrix3::from_parts(
        nalgebra::Translation3::new(pos[0], pos[1], pos[2]),
        q.to_rotation_matrix(),
    )
}

fn quat_of(r: &Rotation3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(r);
    [q.w, q.i, q.j, q.k]
}

/// Finds a body of the spec by name (mutable), anywhere in the tree.
fn body_mut<'a>(spec: &'a mut MjSpec, name: &str) -> Result<&'a mut MjsBody, MujocoError> {
    spec.body_mut(name).ok_or_else(|| {
        MujocoError::Mismatch(format!("MuJoCo's model of the URDF has no link `{name}`"))
    })
}

impl MujocoArm {
    /// Compiles `urdf` (the text `model` was read from; `origin` names it
    /// in errors) with the scene of `environment` for a control `period`
    /// (s) and sets the joints to `q0`, at rest.
    pub fn new(
        model: Arc<Model>,
        urdf: &str,
        origin: &str,
        settings: MujocoSettings,
        environment: &Environment,
        q0: &DVector<f64>,
        period: f64,
    ) -> Result<Self, MujocoError> {
        let s = &settings;
        let d = IMPEDANCE;
        for (field, v) in [
            ("timestep", s.timestep),
            ("link_radius", s.link_radius),
            ("tool_radius", s.tool_radius),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(MujocoError::Invalid {
                    field,
                    value: v,
                    allowed: "must be finite and > 0",
                });
            }
        }
        let n = model.nv();
        for (field, v) in [
            ("viscous_friction", &s.viscous_friction),
            ("coulomb_friction", &s.coulomb_friction),
        ] {
            if !(v.is_empty() || v.len() == n) || !v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return Err(MujocoError::Invalid {
                    field,
                    value: v.len() as f64,
                    allowed: "must be empty or one finite value ≥ 0 per joint",
                });
            }
        }
        let mut spec = MjSpec::from_xml_string(urdf).map_err(|e| MujocoError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        spec.compiler_mut().set_fusestatic(false);
        let steps = (period / s.timestep).ceil().max(1.0);
        spec.option_mut().timestep = period / steps;
        spec.option_mut().integrator = MjtIntegrator::mjINT_IMPLICITFAST as i32;
        // A capsule along each link: from its joint to the next joint (or the tool).
        let tool_frame = match &s.tool_frame {
            Some(f) => model
                .frame_index(f)
                .ok_or_else(|| MujocoError::Mismatch(format!("no link `{f}` for the tool")))?,
            None => model.frame_index(&model.tip_link).unwrap_or(0),
        };
        let tool = &model.frames[tool_frame];
        // Where the wrist ends: at the sensor when it is on the last body
        // (a tool sticks out beyond it, drawn as a thin rod), else at the tool.
        let sensor_end = s
            .sensor_frame
            .as_ref()
            .and_then(|f| model.frame_index(f))
            .map(|k| &model.frames[k])
            .filter(|f| f.body == tool.body)
            .map(|f| f.body_from_frame.translation.vector);
        for i in 0..n {
            let next = if i + 1 < n {
                model.joints[i + 1].parent_from_joint.translation.vector
            } else {
                // The last link's capsule ends where its cap meets the wrist's
                // end (the sensor) or the tool's centre.
                let t = sensor_end.unwrap_or(tool.body_from_frame.translation.vector);
                t * (1.0 - s.link_radius / t.norm()).max(0.0)
            };
            let body = body_mut(&mut spec, &model.joints[i].child_link)?;
            if next.norm() > 1e-6 {
                body.add_geom()
                    .with_type(MjtGeomBase::mjGEOM_CAPSULE)
                    .with_size([s.link_radius, 0.0, 0.0])
                    .with_fromto([0.0, 0.0, 0.0, next.x, next.y, next.z])
                    .with_contype(ARM.0)
                    .with_conaffinity(ARM.1)
                    .with_mass(0.0)
                    .with_density(0.0);
            }
        }
        // The tool's sphere and the sensor site sit on the tool's own link;
        // from the sensor to the sphere, a rod of half the sphere's radius.
        let tool_link = tool.name.clone();
        {
            let body = body_mut(&mut spec, &tool_link)?;
            if let Some(e) = sensor_end {
                let from = tool.body_from_frame.inverse() * nalgebra::Point3::from(e);
                let a = from.coords * (1.0 - 0.5 * s.tool_radius / from.coords.norm().max(1e-9));
                if from.coords.norm() > s.tool_radius {
                    body.add_geom()
                        .with_type(MjtGeomBase::mjGEOM_CAPSULE)
                        .with_size([0.5 * s.tool_radius, 0.0, 0.0])
                        .with_fromto([a.x, a.y, a.z, 0.0, 0.0, 0.0])
                        .with_contype(ARM.0)
                        .with_conaffinity(ARM.1)
                        .with_mass(0.0)
                        .with_density(0.0);
                }
            }
            body.add_geom()
                .with_type(MjtGeomBase::mjGEOM_SPHERE)
                .with_size([s.tool_radius, 0.0, 0.0])
                .with_contype(TOOL.0)
                .with_conaffinity(TOOL.1)
                .with_mass(0.0)
                .with_density(0.0)
                .with_name("tool_tip");
        }
        if let Some(f) = &s.sensor_frame {
            let k = model
                .frame_index(f)
                .ok_or_else(|| MujocoError::Mismatch(format!("no link `{f}` for the sensor")))?;
            let sensor = &model.frames[k];
            // The sensor's frame seen from the tool link (both fixed in one body).
            let tool_from_sensor = tool.body_from_frame.inverse() * sensor.body_from_frame;
            let body = body_mut(&mut spec, &tool_link)?;
            let p = tool_from_sensor.translation.vector;
            body.add_site()
                .with_name("ft_sensor")
                .with_pos([p.x, p.y, p.z])
                .with_quat(quat_of(&tool_from_sensor.rotation));
            for ty in [MjtSensor::mjSENS_FORCE, MjtSensor::mjSENS_TORQUE] {
                spec.add_sensor()
                    .with_type(ty)
                    .with_objtype(MjtObjBase::mjOBJ_SITE)
                    .with_objname("ft_sensor");
            }
        }
        // The world: the environment's obstacles and the floor. MuJoCo's
        // contact is a soft constraint whose impedance d is the share of the
        // unconstrained acceleration it cancels at once. The scenario's
        // walls are springs (K_E, B_E): with d small the contact is one,
        // with its force k r + b ṙ over MuJoCo's regulariser (1 − d)/d · A
        // (A its approximate inverse mass: the `body_invweight0` of the
        // tool's weld body). So solref's direct k = K_E (1 − d) A and
        // b = B_E (1 − d) A are set once the model is compiled; the
        // stiffness MuJoCo renders is measured by the tests. (With d = 0.9
        // a change of the slave's push reached the sensor within the step,
        // and the coupled wall bounced: docs/MEASUREMENTS.md.)
        let world = spec.world_body_mut();
        for (k, o) in environment.obstacles.iter().enumerate() {
            let geom = world
                .add_geom()
                .with_name(&format!("obstacle{k}"))
                .with_contype(OBSTACLE.0)
                .with_conaffinity(OBSTACLE.1)
                .with_solref([-o.stiffness, -o.damping]) // scaled once compiled, below
                .with_solimp([d, d, 0.001, 0.5, 2.0])
                .with_friction([o.friction, 0.005, 0.0001]);
            match &o.shape {
                Shape::Plane { point, normal } => {
                    // MuJoCo's plane is the half-space below its local z.
                    let nz = Vector3::from(*normal).normalize();
                    let r = Rotation3::rotation_between(&Vector3::z(), &nz).unwrap_or_else(|| {
                        Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                    });
                    geom.set_type(MjtGeomBase::mjGEOM_PLANE);
                    *geom.size_mut() = [2.0, 2.0, 0.01];
                    *geom.pos_mut() = *point;
                    *geom.quat_mut() = quat_of(&r);
                }
                Shape::Box {
                    center,
                    half_extents,
                    rpy,
                } => {
                    geom.set_type(MjtGeomBase::mjGEOM_BOX);
                    *geom.size_mut() = *half_extents;
                    *geom.pos_mut() = *center;
                    *geom.quat_mut() =
                        quat_of(&Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]));
                }
                Shape::Sphere { center, radius } => {
                    geom.set_type(MjtGeomBase::mjGEOM_SPHERE);
                    *geom.size_mut() = [*radius, 0.0, 0.0];
                    *geom.pos_mut() = *center;
                }
            }
        }
        // The scene's bodies: every link touches them, and a box its table.
        for (k, b) in environment.bodies.iter().enumerate() {
            let friction = [b.friction, 0.005, 0.0001];
            let size = match b.kind {
                SceneBodyKind::Sphere => [b.size[0], 0.0, 0.0],
                _ => b.size,
            };
            let ty = match b.kind {
                SceneBodyKind::Sphere => MjtGeomBase::mjGEOM_SPHERE,
                _ => MjtGeomBase::mjGEOM_BOX,
            };
            match b.kind {
                SceneBodyKind::Box => {
                    let body = world
                        .add_body()
                        .with_name(&format!("scene{k}"))
                        .with_pos(b.center);
                    body.add_free_joint();
                    body.add_geom()
                        .with_type(ty)
                        .with_size(size)
                        .with_mass(b.mass)
                        .with_friction(friction)
                        .with_contype(MOVABLE.0)
                        .with_conaffinity(MOVABLE.1);
                }
                SceneBodyKind::Block | SceneBodyKind::Sphere => {
                    world
                        .add_geom()
                        .with_name(&format!("scene{k}"))
                        .with_type(ty)
                        .with_size(size)
                        .with_pos(b.center)
                        .with_friction(friction)
                        .with_contype(WORLD.0)
                        .with_conaffinity(WORLD.1);
                }
            }
        }
        if let Some(z) = s.floor {
            world
                .add_geom()
                .with_type(MjtGeomBase::mjGEOM_PLANE)
                .with_size([2.0, 2.0, 0.01])
                .with_pos([0.0, 0.0, z])
                .with_contype(WORLD.0)
                .with_conaffinity(WORLD.1);
        }
        let mut mj = spec
            .compile()
            .map_err(|e| MujocoError::Compile(e.to_string()))?;
        let tool_body = mj
            .name_to_id(MjtObjBase::mjOBJ_BODY, &tool_link)
            .ok_or_else(|| MujocoError::Mismatch(format!("MuJoCo has no body `{tool_link}`")))?;
        let weld = mj.body_weldid()[tool_body] as usize;
        let inverse_mass = mj.body_invweight0()[weld][0];
        let scale = (1.0 - d) * inverse_mass; // k = K_E (1 − d) A, b = B_E (1 − d) A
        for (k, o) in environment.obstacles.iter().enumerate() {
            if let Some(g) = mj.name_to_id(MjtObjBase::mjOBJ_GEOM, &format!("obstacle{k}")) {
                mj.geom_solref_mut()[g] = [-o.stiffness * scale, -o.damping * scale];
            }
        }
        let mut qpos = Vec::with_capacity(n);
        let mut dof = Vec::with_capacity(n);
        for j in &model.joints {
            let id = mj
                .name_to_id(MjtObjBase::mjOBJ_JOINT, &j.name)
                .ok_or_else(|| {
                    MujocoError::Mismatch(format!("MuJoCo has no joint `{}`", j.name))
                })?;
            qpos.push(mj.jnt_qposadr()[id] as usize);
            dof.push(mj.jnt_dofadr()[id] as usize);
        }
        for (i, &a) in dof.iter().enumerate() {
            if !s.viscous_friction.is_empty() {
                mj.dof_damping_mut()[a] = s.viscous_friction[i];
            }
            if !s.coulomb_friction.is_empty() {
                mj.dof_frictionloss_mut()[a] = s.coulomb_friction[i];
            }
        }
        let mj = Arc::new(mj);
        let sensor = match &s.sensor_frame {
            Some(_) => {
                let adr = mj.sensor_adr();
                // The force and torque sensors are the model's only ones.
                Some((adr[0] as usize, adr[1] as usize))
            }
            None => None,
        };
        let arm_geom = mj
            .geom_contype()
            .iter()
            .map(|&c| c == ARM.0 || c == TOOL.0)
            .collect();
        let free_bodies = environment
            .bodies
            .iter()
            .enumerate()
            .filter(|(_, b)| b.kind == SceneBodyKind::Box)
            .filter_map(|(k, _)| mj.name_to_id(MjtObjBase::mjOBJ_BODY, &format!("scene{k}")))
            .collect();
        let mut data = MjData::new(mj.clone());
        for i in 0..n {
            data.qpos_mut()[qpos[i]] = q0[i];
        }
        data.forward();
        let effort = model.joints.iter().map(|j| j.limits.effort).collect();
        let mut arm = Self {
            data,
            mj,
            qpos,
            dof,
            effort,
            tau: vec![0.0; n],
            steps: steps as usize,
            sensor,
            tool_body,
            arm_geom,
            stopped: false,
            failure: None,
            free_bodies,
            external_wrench: Wrench::default(),
            time: 0.0,
            contacts: (Vector3::zeros(), Vector3::zeros()),
            settings,
            model,
        };
        arm.contacts = arm.sum_contacts();
        Ok(arm)
    }

    /// MuJoCo's model and data (for a viewer, a test).
    pub fn mujoco(&self) -> (&MjModel, &MjData<Arc<MjModel>>) {
        (&self.mj, &self.data)
    }

    /// The pose of a MuJoCo body (base frame).
    pub fn body_pose(&self, body: usize) -> IsometryMatrix3<f64> {
        isometry(&self.data.xpos()[body], &self.data.xquat()[body])
    }

    /// The tool centre's pose (base frame), from MuJoCo.
    pub fn tool_pose(&self) -> IsometryMatrix3<f64> {
        self.body_pose(self.tool_body)
    }

    /// The tool centre's twist (base frame), from MuJoCo.
    pub fn tool_twist(&self) -> Twist {
        // MuJoCo's body frame velocity: angular then linear, at the body's origin.
        let v = self
            .data
            .object_velocity(MjtObjBase::mjOBJ_XBODY, self.tool_body, false);
        Twist::new(
            Vector3::new(v[3], v[4], v[5]),
            Vector3::new(v[0], v[1], v[2]),
        )
    }

    /// Applies `wrench` (base frame) at the tool centre from the next step
    /// on, as a probe pressing on the tool; the sensor feels it.
    pub fn set_external_wrench(&mut self, wrench: Wrench) {
        self.external_wrench = wrench;
    }

    /// Simulated time (s) since the plant was built.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The pose of the scene's `k`-th body (base frame), if it is a free box.
    pub fn scene_body_pose(&self, k: usize) -> Option<IsometryMatrix3<f64>> {
        self.body_index(&format!("scene{k}"))
            .map(|b| self.body_pose(b))
    }

    /// A MuJoCo body's index by the URDF link's name.
    pub fn body_index(&self, link: &str) -> Option<usize> {
        self.mj.name_to_id(MjtObjBase::mjOBJ_BODY, link)
    }

    /// MuJoCo's timestep in use (s) and its steps per control period.
    pub fn timestep(&self) -> (f64, usize) {
        (self.mj.opt().timestep, self.steps)
    }

    /// The joint-space mass matrix MuJoCo computes at the current state.
    pub fn mass_matrix(&mut self) -> nalgebra::DMatrix<f64> {
        let nv = self.mj.ffi().nv as usize;
        let mut full = vec![0.0; nv * nv];
        self.data.full_m(&mut full).expect("a buffer of nv × nv");
        let n = self.qpos.len();
        nalgebra::DMatrix::from_fn(n, n, |i, j| full[self.dof[i] * nv + self.dof[j]])
    }

    /// Sets the joints (and zero velocity) and recomputes positions.
    pub fn set_state(&mut self, q: &DVector<f64>, qd: &DVector<f64>) {
        for i in 0..self.qpos.len() {
            self.data.qpos_mut()[self.qpos[i]] = q[i];
            self.data.qvel_mut()[self.dof[i]] = qd[i];
        }
        self.data.forward();
        self.contacts = self.sum_contacts();
    }

    /// The total contact force the world exerts on the arm (N, base frame)
    /// and on the tool's body alone, from MuJoCo's contacts at the current
    /// state (summed once per tick).
    pub fn contact_forces(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.contacts
    }

    fn sum_contacts(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (mut all, mut tool) = (Vector3::zeros(), Vector3::zeros());
        let bodies = self.mj.geom_bodyid();
        for (k, c) in self.data.contact().iter().enumerate() {
            let f = self.data.contact_force(k);
            // The contact frame's rows: the normal (geom1 → geom2) first.
            let fr = Matrix3::from_row_slice(&c.frame);
            let world = fr.transpose() * Vector3::new(f[0], f[1], f[2]); // on geom2, from geom1
            let (g1, g2) = (c.geom[0] as usize, c.geom[1] as usize);
            for (g, sign) in [(g1, -1.0), (g2, 1.0)] {
                if self.arm_geom[g] {
                    all += world * sign;
                    if bodies[g] as usize == self.tool_body {
                        tool += world * sign;
                    }
                }
            }
        }
        (all, tool)
    }
}

impl ArmIo for MujocoArm {
    fn dof(&self) -> usize {
        self.qpos.len()
    }

    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
        let (q, v) = (self.data.qpos(), self.data.qvel());
        for i in 0..self.qpos.len() {
            state.q[i] = q[self.qpos[i]];
            state.qd[i] = v[self.dof[i]];
        }
        Ok(())
    }

    fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
        let (f, t) = self.sensor?;
        let d = self.data.sensordata();
        // MuJoCo: what the flange side exerts on the tool; the sensor reports the opposite.
        Some(WristWrench {
            wrench_in_sensor: Wrench::new(
                -Vector3::new(d[f], d[f + 1], d[f + 2]),
                -Vector3::new(d[t], d[t + 1], d[t + 2]),
            ),
        })
    }

    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault> {
        if self.stopped {
            return Err(ArmFault::Stopped);
        }
        if tau.len() != self.qpos.len() {
            return Err(ArmFault::DofMismatch {
                expected: self.qpos.len(),
                found: tau.len(),
            });
        }
        if !tau.iter().all(|t| t.is_finite()) {
            return Err(ArmFault::NonFiniteCommand);
        }
        for i in 0..self.tau.len() {
            let l = self.effort[i];
            self.tau[i] = if l > 0.0 { tau[i].clamp(-l, l) } else { tau[i] };
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<(), ArmFault> {
        self.stopped = true;
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        Ok(())
    }

    /// MuJoCo's steps for one control period (the period the plant was built for).
    fn finish_tick(&mut self, _period: f64) {
        if self.failure.is_some() {
            return;
        }
        for _ in 0..self.steps {
            {
                let applied = self.data.qfrc_applied_mut();
                for i in 0..self.tau.len() {
                    applied[self.dof[i]] = if self.stopped { 0.0 } else { self.tau[i] };
                }
            }
            {
                // The probe at the tool centre, as MuJoCo's Cartesian force
                // at the body's centre of mass: the moment moved there.
                let b = self.tool_body;
                let p = Vector3::from(self.data.xpos()[b]);
                let c = Vector3::from(self.data.xipos()[b]);
                let w = self.external_wrench;
                let torque = w.torque + (p - c).cross(&w.force);
                let x = &mut self.data.xfrc_applied_mut()[b];
                x[..3].copy_from_slice(w.force.as_slice());
                x[3..].copy_from_slice(torque.as_slice());
            }
            if self.stopped {
                // The brakes: the joints held where they are.
                for i in 0..self.dof.len() {
                    self.data.qvel_mut()[self.dof[i]] = 0.0;
                }
            }
            self.data.step();
        }
        self.time += self.steps as f64 * self.mj.opt().timestep;
        self.contacts = self.sum_contacts();
        let (q, v) = (self.data.qpos(), self.data.qvel());
        for (i, j) in self.model.joints.iter().enumerate() {
            let (x, xd) = (q[self.qpos[i]], v[self.dof[i]]);
            let limit = 10.0 * j.limits.velocity.max(2.0);
            if !(x.is_finite() && xd.is_finite() && xd.abs() < limit) {
                self.failure = Some(format!(
                    "MuJoCo diverged at joint {} (q {x}, q̇ {xd})",
                    j.name
                ));
                self.stopped = true;
                return;
            }
        }
    }

    fn contact_wrench(&self) -> Option<Wrench> {
        let (_, tool) = self.contact_forces();
        Some(Wrench::new(tool, Vector3::zeros()))
    }

    fn link_contact_force(&self) -> Option<f64> {
        let (all, tool) = self.contact_forces();
        Some((all - tool).norm())
    }

    /// The scene's free boxes, where MuJoCo has moved them.
    fn moving_bodies(&self, out: &mut [IsometryMatrix3<f64>]) -> usize {
        let n = self.free_bodies.len().min(out.len());
        for (slot, &b) in out.iter_mut().zip(&self.free_bodies) {
            *slot = self.body_pose(b);
        }
        n
    }

    fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }
}
