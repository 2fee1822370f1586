//! The five slave controllers of report §4 behind one interface, with
//! gravity compensation, a null-space term, torque saturation, input checks
//! and a hold mode.
//!
//! One [`SlaveController`] is built once (immutable gains, buffers sized for
//! the model) and stepped at the control rate; a step allocates nothing.
//!
//! Conventions: e = x_m − x_s (pose error on SE(3), report eq. 3.3), ė = ẋ_m − ẋ_s,
//! F_s the wrench the environment exerts on the tool (base frame, about the
//! tool centre), estimated from the wrist sensor with the tool's weight removed.
//!
//! | kind | law | closed loop (free space / contact) |
//! |---|---|---|
//! | `position_position` | τ = K_q (q_D − q) + D_q (q̇_D − q̇) + g, q̇_D = J⁺(ẋ_m + k e_D) (4.2–4.3) | joint-space PD; stiffness J̄ᵀ K_q J⁺ varies (4.5) |
//! | `hybrid` | τ = K_q J⁺ e + D_q J⁺ ė + (I − J⁺J)Γ₀ + g (4.7) | stiffness J̄ᵀ K_q J⁺ varies (4.9) |
//! | `stiffness` | τ = Jᵀ(K e + D ė) + (I − J⁺J)Γ₀ + g (4.10) | Λ ẍ + D ė̃ + K ẽ = F_s, constant stiffness, coupled by Λ (4.11–4.12) |
//! | `impedance` | τ = Jᵀ(Λ a* − F_s) − JᵀΛJ̇q̇ + C q̇ + g + N Γ₀, a* = ẍ_m + M_d⁻¹(K e + D ė + F_s) (4.14, errata 2–3) | M_d ë + D ė + K e = −F_s, i.e. the report's 4.15 with F_ext = −F_s |
//! | `roic` | τ = M̃ z + g + Γ₀ − Jᵀ F_s, z = J̄_M̃ (a* − J M̃⁻¹ Γ₀) (4.17–4.22, errata 5–6) | ≈ impedance, M̃ = diag(M) |

pub mod hybrid;
pub mod impedance;
pub mod position_position;
pub mod roic;
pub mod stiffness;

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, IsometryMatrix3, Matrix6, MatrixXx6, Vector3, Vector6};
use teleop_core::arm_io::WristWrench;
use teleop_core::crba::crba_pass;
use teleop_core::jacobian::compute_tip_jacobian;
use teleop_core::kinematics::{forward_kinematics, frame_pose, update_body_inertias};
use teleop_core::opspace::{operational_space, OpSpaceSettings};
use teleop_core::rnea::rnea_pass;
use teleop_core::spatial::Inertia;
use teleop_core::{pose_error, Data, Invalid, Model, Twist, Wrench};

use crate::arm_setup::SlaveSetup;
use crate::config::{ControllerKind, RemoteConfig};
use crate::redundancy::{NullDamping, Redundancy};

/// The master's command in the slave's base frame (the shared task frame mapped in).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveReference {
    /// Target pose x_m of the tool.
    pub pose: IsometryMatrix3<f64>,
    /// Target twist ẋ_m of the tool.
    pub twist: Twist,
    /// Operator's elbow position x_eᴰ for elbow tracking (eq. 2.18), if sent.
    pub elbow: Option<Vector3<f64>>,
    /// The command's send time on the operator's clock (s) and its arrival
    /// on ours (s): the step between two references is bounded over the time
    /// between their commands (`check_reference`; both 0 when unknown).
    pub time: f64,
    pub received: f64,
}

/// How far beyond its follow radius a target may lie (m): the operator's
/// boundary puts targets on that sphere, to within round-off and a tick's step.
pub const FOLLOW_TOLERANCE: f64 = 0.01;

/// How near a joint limit the limit hold acts (rad or m; at most a tenth of
/// the joint's range): [`SlaveController::hold_limits`].
pub const LIMIT_ZONE: f64 = 0.1;

/// Why the controller is holding. Small and `Copy` for the control loop;
/// the discriminant is the slave state's wire fault code (0: none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Fault {
    /// q or q̇ not finite or of the wrong length, or the arm gave no state:
    /// the last good gravity torque for `safety.invalid_state_grace`, then a stop.
    InvalidState = 1,
    /// A reference with a non-finite number.
    NonFiniteReference = 2,
    /// The target lies outside the configured workspace box, or further
    /// from the follow sphere's centre than the slave follows (`SlaveSetup::follow_radius`).
    TargetOutsideWorkspace = 3,
    /// The target is farther from the tool than `safety.max_target_distance`.
    TargetTooFar = 4,
    /// The reference twist is faster than `safety.max_reference_speed`.
    ReferenceTooFast = 5,
    /// The wrist reading is non-finite or above `safety.max_wrench_force` /
    /// `max_wrench_torque`; it is not used.
    BadWrench = 6,
    /// The computed torque was not finite: gravity compensation and joint
    /// damping instead (a stop if those are not finite either).
    NonFiniteTorque = 7,
    /// The target's orientation is farther from the tool's than `safety.max_target_angle`.
    TargetAngleTooFar = 8,
    /// The reference moved farther since the previous one than its speed
    /// limits allow over the time between them.
    ReferenceJump = 9,
    /// The first reference after a hold is farther from the tool than
    /// `safety.max_engage_distance` / `max_engage_angle`: the operator must re-index.
    EngageTooFar = teleop_link::wire::FAULT_ENGAGE_TOO_FAR,
    /// A joint moves faster than its URDF velocity limit × `safety.joint_velocity_scale`.
    JointTooFast = 11,
}

/// What the controller reports after each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerStatus {
    /// Holding the pose captured when the hold began (no reference, or a fault).
    pub holding: bool,
    /// The last fault, if this step had one.
    pub fault: Option<Fault>,
    /// Whether any joint torque was clipped to its limit.
    pub saturated: bool,
    /// Whether the joint-limit hold capped a torque this step.
    pub at_limit: bool,
    /// Pose error e = x_m − x_s used this step.
    pub pose_error: Vector6<f64>,
    /// F_s: the environment's wrench on the tool, base frame, about the tool centre.
    pub wrench: Wrench,
    /// Tool pose x_s.
    pub tool_pose: IsometryMatrix3<f64>,
    /// Tool twist ẋ_s.
    pub tool_twist: Twist,
    /// The arm must be stopped (brakes, drives' safe stop): the state has
    /// been invalid for longer than `safety.invalid_state_grace`, or no
    /// finite torque could be computed.
    pub stop: bool,
}

/// A slave controller for one arm (see the module table for the five laws).
#[derive(Clone, Debug)]
pub struct SlaveController {
    /// Bound each reference against the previous one and the first after a
    /// hold against the tool (`ReferenceJump`, `EngageTooFar`) [true]. These
    /// guard a live link; an analysis rig that steps references on purpose
    /// turns them off.
    pub reference_rate_checks: bool,
    pub kind: ControllerKind,
    pub config: RemoteConfig,
    /// What the arm runs with: the configuration's values or those chosen from the arm.
    pub setup: SlaveSetup,
    /// The joint friction the controller cancels (`controller.friction_compensation`
    /// of the URDF's); a rig whose plant has other friction sets its own.
    pub friction: teleop_core::friction::FrictionModel,
    pub model: Arc<Model>,
    pub data: Data,
    pub redundancy: Redundancy,
    /// Output torques of the last step.
    pub tau: DVector<f64>,
    pub status: ControllerStatus,
    effort: DVector<f64>,
    /// |q̇ᵢ| above this is a fault (URDF velocity × `safety.joint_velocity_scale`).
    velocity_limit: DVector<f64>,
    /// g(q) of the last tick with a valid state.
    last_gravity: DVector<f64>,
    /// Time the state has been invalid (s), while it is.
    invalid_since: Option<f64>,
    /// The last reference followed, its command's send time (operator
    /// clock, s) and arrival (ours, s).
    previous_reference: Option<(IsometryMatrix3<f64>, f64, f64)>,
    hold_pose: Option<IsometryMatrix3<f64>>,
    /// This tick entered the hold (position-position freezes q_D on it).
    hold_began: bool,
    /// k_v of the joint-space null damping −k_v q̇ (eq. 5.2, 5.33) that
    /// stiffness and hybrid control use: `redundancy.null_damping` × the
    /// self-motion inertia at q₀ (N·m·s/rad; see `self_motion_inertia`).
    null_joint_damping: f64,
    sensor_frame: Option<usize>,
    /// The tool below the wrist sensor, in its body's frame: mass, centre
    /// of mass and rotational inertia about it (formed once).
    tool: ToolBody,
    /// Spatial inertia of the tool below the sensor about the tool point,
    /// base frame (mass m, first moment m r, rotational inertia I_p about
    /// the tool point); and its velocity-product wrench, task order (force,
    /// moment). See [`impedance`] for why the feedback needs them; updated
    /// only on the ticks of the impedance law with wrench feedback, the one
    /// reader.
    pub(crate) tool_about_tip: Inertia,
    pub(crate) tool_bias: Vector6<f64>,
    // Joint gains (position-position, hybrid).
    joint_stiffness: DVector<f64>,
    joint_damping: DVector<f64>,
    // Position-position state q_D, q̇_D and its kinematics.
    q_desired: DVector<f64>,
    qd_desired: DVector<f64>,
    desired_data: Data,
    q_desired_ready: bool,
    // Scratch.
    pinv: MatrixXx6<f64>,
    projector: DMatrix<f64>,
    mass_diag: DMatrix<f64>,
    vec_a: DVector<f64>,
    vec_b: DVector<f64>,
}

pub(crate) use teleop_core::jacobian::{jacobian_times, jacobian_transpose_times};

/// How far a command's send time may run ahead of its arrival's progress
/// (s): the stream filter's future bound (`StreamFilter::max_future`).
pub const REFERENCE_TIME_SLACK: f64 = 0.02;

/// Damped least-squares pseudo-inverse J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ into `out` (n×6).
pub(crate) fn pseudo_inverse(j: &nalgebra::Matrix6xX<f64>, damping: f64, out: &mut MatrixXx6<f64>) {
    let mut jjt: Matrix6<f64> = teleop_core::manipulability::jjt(j);
    for i in 0..6 {
        jjt[(i, i)] += damping * damping;
    }
    let inv = teleop_core::ldlt::inverse6(&jjt).unwrap_or_else(Matrix6::zeros);
    let n = j.ncols();
    for r in 0..n {
        for c in 0..6 {
            let mut s = 0.0;
            for k in 0..6 {
                s += j[(k, r)] * inv[(k, c)];
            }
            out[(r, c)] = s;
        }
    }
}

/// The largest inertia of self-motion at `q`: λ_max of P M P with
/// P = I − J⁺J (the joint inertia seen moving along the null space of J),
/// so that −k_v q̇ with k_v = k × it damps self-motion at rate k there as
/// −k M q̇ would. The mean joint inertia tr M/n for an arm without self-motion.
fn self_motion_inertia(model: &Model, data: &mut Data, q: &DVector<f64>, damping: f64) -> f64 {
    let n = model.nv();
    let m = teleop_core::crba::crba(model, data, q).clone();
    if n <= 6 {
        return m.trace() / n as f64;
    }
    teleop_core::jacobian::tip_jacobian(model, data, q);
    let mut pinv = MatrixXx6::zeros(n);
    pseudo_inverse(&data.jacobian, damping, &mut pinv);
    let p = DMatrix::identity(n, n) - &pinv * &data.jacobian;
    let pmp = &p * &m * &p;
    let pmp = (&pmp + pmp.transpose()) * 0.5;
    pmp.symmetric_eigenvalues().max()
}

/// The tool below the wrist sensor: the body it rides on, and its mass
/// properties in that body's frame about its centre of mass.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ToolBody {
    body: usize,
    mass: f64,
    com: Vector3<f64>,
    about_com: nalgebra::Matrix3<f64>,
}

impl ToolBody {
    /// The links after the sensor frame on its body (`Model::distal_inertia`);
    /// nothing without a sensor.
    fn new(model: &Model, sensor_frame: Option<usize>) -> Self {
        let inertia = sensor_frame
            .map(|f| model.distal_inertia(f))
            .unwrap_or(Inertia::ZERO);
        Self {
            body: sensor_frame.and_then(|f| model.frames[f].body).unwrap_or(0),
            mass: inertia.mass,
            com: inertia.com(),
            about_com: inertia.rotational_about_com(),
        }
    }
}

impl SlaveController {
    /// Builds the controller for `model` at the start configuration `q0`.
    pub fn new(
        model: Arc<Model>,
        config: RemoteConfig,
        q0: &DVector<f64>,
    ) -> Result<Self, Invalid> {
        let n = model.nv();
        let kind = config.controller.kind;
        let setup = SlaveSetup::resolve(&model, &config, Some(q0))?;
        let redundancy = Redundancy::new(&model, config.redundancy.clone(), &setup.elbow)?;
        let sensor_frame = model.frame_index(&setup.sensor);
        let tool = ToolBody::new(&model, sensor_frame);
        if config.impedance.wrench_feedback
            && (0..3).any(|i| setup.gains.impedance.inertia[i] <= tool.mass)
        {
            return Err(Invalid::new(
                "impedance.inertia",
                format!("{:?}", setup.gains.impedance.inertia),
                format!(
                    "must exceed the mass of the tool below the wrist sensor ({} kg) on every axis",
                    tool.mass
                ),
            ));
        }
        let scale = config.safety.torque_limit_scale;
        let effort = DVector::from_fn(n, |i, _| model.joints[i].limits.effort * scale);
        let mut data = Data::new(&model);
        let null_joint_damping = match config.redundancy.null_joint_damping {
            Some(k) => k,
            None => {
                config.redundancy.null_damping
                    * self_motion_inertia(&model, &mut data, q0, config.controller.pinv_damping)
            }
        };
        // Joint gains: configured, or diag(Jᵀ K J), diag(Jᵀ D J) at q0, capped below.
        let (joint_stiffness, joint_damping) = if config.joint.stiffness.is_empty() {
            let m = teleop_core::crba::crba(&model, &mut data, q0).clone();
            teleop_core::jacobian::tip_jacobian(&model, &mut data, q0);
            let j = &data.jacobian;
            let k = Vector6::from_row_slice(&setup.gains.task_stiffness);
            let d = Vector6::from_row_slice(&setup.gains.task_damping);
            let diag = |g: &Vector6<f64>, floor: f64| {
                DVector::from_fn(n, |c, _| {
                    (0..6)
                        .map(|r| j[(r, c)] * j[(r, c)] * g[r])
                        .sum::<f64>()
                        .max(floor)
                })
            };
            // Scale the gains for the control period: a joint PD sampled at
            // period h is only well damped while every mode satisfies
            // λ(M⁻¹D) h ≲ 0.5 (and λ(M⁻¹K) h² ≲ 0.1). Near-aligned axes (the
            // Panda's joints 1 and 3 when q2 ≈ 0) make a mode of tiny inertia,
            // so the bound is taken on the eigenvalues of M⁻¹D and M⁻¹K at
            // q0, not on the diagonal of M.
            let h = config.controller.period;
            let mut kq = diag(&k, 5.0);
            let mut dq = diag(&d, 0.2);
            if let Some(chol) = m.clone().cholesky() {
                let l_inv = chol
                    .l()
                    .try_inverse()
                    .unwrap_or_else(|| DMatrix::identity(n, n));
                let modal = |g: &DVector<f64>| {
                    let s = &l_inv * DMatrix::from_diagonal(g) * l_inv.transpose();
                    s.symmetric_eigenvalues().max()
                };
                let d_scale = (0.5 / (modal(&dq) * h)).min(1.0);
                let k_scale = (0.1 / (modal(&kq) * h * h)).min(1.0);
                dq *= d_scale;
                kq *= k_scale;
            }
            (kq, dq)
        } else {
            if config.joint.stiffness.len() != n {
                return Err(Invalid::new(
                    "joint.stiffness",
                    format!("{} entries", config.joint.stiffness.len()),
                    format!("one per joint: the arm has {n}"),
                ));
            }
            (
                DVector::from_vec(config.joint.stiffness.clone()),
                DVector::from_vec(config.joint.damping.clone()),
            )
        };
        Ok(Self {
            reference_rate_checks: true,
            kind,
            desired_data: Data::new(&model),
            data,
            redundancy,
            tau: DVector::zeros(n),
            status: ControllerStatus {
                holding: true,
                fault: None,
                saturated: false,
                at_limit: false,
                pose_error: Vector6::zeros(),
                wrench: Wrench::default(),
                tool_pose: IsometryMatrix3::identity(),
                tool_twist: Twist::default(),
                stop: false,
            },
            velocity_limit: DVector::from_fn(n, |i, _| {
                let v = model.joints[i].limits.velocity;
                if v.is_finite() && v > 0.0 {
                    v * config.safety.joint_velocity_scale
                } else {
                    f64::INFINITY
                }
            }),
            last_gravity: DVector::zeros(n),
            invalid_since: None,
            previous_reference: None,
            effort,
            hold_pose: None,
            hold_began: false,
            null_joint_damping,
            sensor_frame,
            tool,
            tool_about_tip: Inertia::ZERO,
            tool_bias: Vector6::zeros(),
            joint_stiffness,
            joint_damping,
            q_desired: q0.clone(),
            qd_desired: DVector::zeros(n),
            q_desired_ready: false,
            pinv: MatrixXx6::zeros(n),
            projector: DMatrix::zeros(n, n),
            mass_diag: DMatrix::zeros(n, n),
            vec_a: DVector::zeros(n),
            vec_b: DVector::zeros(n),
            friction: teleop_core::friction::FrictionModel::from_urdf(
                &model,
                config.controller.friction_compensation,
            ),
            config,
            setup,
            model,
        })
    }

    /// Enters hold mode now: the current tool pose becomes the target, at zero velocity.
    pub fn hold(&mut self) {
        self.hold_pose = None;
        self.status.holding = true;
    }

    /// Position-position's desired joint trajectory (q_D, q̇_D).
    pub fn desired_joint_state(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.q_desired, &self.qd_desired)
    }

    /// k_v of the null damping −k_v q̇ that stiffness and hybrid use (N·m·s/rad).
    pub fn null_joint_damping(&self) -> f64 {
        self.null_joint_damping
    }

    /// Joint gains in use by position-position and hybrid (derived or configured).
    pub fn joint_gains(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.joint_stiffness, &self.joint_damping)
    }

    /// One control step: the torques land in `self.tau` (also returned).
    ///
    /// `reference` None means hold. A bad reference or wrench reading is not
    /// applied: the controller holds and reports the fault.
    pub fn step(
        &mut self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        wrench: Option<&WristWrench>,
        reference: Option<&SlaveReference>,
        dt: f64,
    ) -> &DVector<f64> {
        let n = self.model.nv();
        self.status.fault = None;
        self.status.saturated = false;
        self.status.at_limit = false;
        let finite = |v: &DVector<f64>| v.as_slice().iter().all(|x| x.is_finite());
        if q.len() != n || qd.len() != n || !finite(q) || !finite(qd) {
            return self.invalid_state(dt);
        }
        self.invalid_since = None;
        let model = self.model.clone();
        let model = &*model;
        // Kinematics and dynamics this law needs.
        if matches!(self.kind, ControllerKind::Impedance)
            || self.config.redundancy.dynamically_consistent_everywhere
        {
            // From the configuration: N itself only where the report's
            // projector is N (the impedance law applies it to Γ₀ without
            // forming it), no J̄, μ, p (the laws here are written with Λ,
            // J̇q̇, C q̇ and g), no σ_min (no law here reads it).
            let settings = OpSpaceSettings {
                lambda_threshold: self.config.controller.lambda_threshold,
                sigma_min: false,
                nullspace: self.config.redundancy.dynamically_consistent_everywhere,
                task_dynamics: false,
            };
            operational_space(model, &mut self.data, q, qd, &settings);
        } else {
            forward_kinematics(model, &mut self.data, q);
            update_body_inertias(model, &mut self.data);
            // Position-position needs no inertia (its null space is damped by the joint PD).
            if !matches!(self.kind, ControllerKind::PositionPosition) {
                crba_pass(model, &mut self.data);
            }
            compute_tip_jacobian(model, &mut self.data);
            rnea_pass(model, &mut self.data, None, None, true);
            self.data.gravity_torque.copy_from(&self.data.tau);
        }
        if self.data.gravity_torque.iter().all(|g| g.is_finite()) {
            self.last_gravity.copy_from(&self.data.gravity_torque);
        }
        let x_s = self.data.base_from_tip;
        let xd_s = jacobian_times(&self.data.jacobian, qd);
        self.status.tool_pose = x_s;
        self.status.tool_twist = Twist::from_vector(&xd_s);

        // Wrench F_s from the sensor.
        let mut f_s = Vector6::zeros();
        if let (Some(w), Some(frame)) = (wrench, self.sensor_frame) {
            match self.environment_wrench(model, frame, w) {
                Some(v) => f_s = v,
                None => self.status.fault = Some(Fault::BadWrench),
            }
        }
        self.status.wrench = Wrench::from_vector(&f_s);
        // Only the impedance law's wrench feedback reads the tool's inertia.
        let compensates_tool =
            matches!(self.kind, ControllerKind::Impedance) && self.config.impedance.wrench_feedback;
        if self.sensor_frame.is_some() && compensates_tool {
            self.update_tool_inertia(&xd_s);
        }

        // Joint speeds within the URDF's limits, whatever the reference.
        let limits = self.velocity_limit.as_slice().iter();
        if qd.as_slice().iter().zip(limits).any(|(v, l)| v.abs() > *l) {
            self.status.fault = Some(Fault::JointTooFast);
        }
        // Reference, checked; or hold.
        let checked = reference.and_then(|r| match self.check_reference(r, &x_s, dt) {
            Ok(()) => Some(*r),
            Err(f) => {
                self.status.fault = Some(f);
                None
            }
        });
        self.previous_reference = match (checked, self.status.fault) {
            (Some(r), None) => Some((r.pose, r.time, r.received)),
            _ => None,
        };
        let reference = match (checked, self.status.fault) {
            (Some(r), None) => {
                self.hold_pose = None;
                self.status.holding = false;
                r
            }
            _ => {
                self.hold_began = self.hold_pose.is_none();
                let pose = *self.hold_pose.get_or_insert(x_s);
                self.status.holding = true;
                SlaveReference {
                    pose,
                    twist: Twist::default(),
                    elbow: None,
                    time: 0.0,
                    received: 0.0,
                }
            }
        };
        let e = pose_error(&reference.pose, &x_s);
        let ed = reference.twist.to_vector() - xd_s;
        self.status.pose_error = e;

        // Null-space torques Γ₀.
        let use_diag = matches!(self.kind, ControllerKind::Roic);
        if use_diag {
            self.mass_diag.fill(0.0);
            for i in 0..n {
                self.mass_diag[(i, i)] = self.data.mass_matrix[(i, i)];
            }
        }
        let mass = if use_diag {
            &self.mass_diag
        } else {
            &self.data.mass_matrix
        };
        // Null-motion damping (eq. 2.22): −k M q̇ under the dynamically
        // consistent N (impedance, ROIC, or when set everywhere), where
        // q̇ᵀ N M q̇ = q̇ᵀ (M − JᵀΛJ) q̇ ≥ 0; −k_v q̇ under I − J⁺J (stiffness,
        // hybrid: eq. 5.2, 5.33), where q̇ᵀ (I − J⁺J) q̇ ≥ 0 (J⁺J is symmetric,
        // damped or not). −k (I − J⁺J) M q̇ is neither (D2 of the fidelity
        // review): not used. Position-position: the joint PD damps.
        let damping = match self.kind {
            ControllerKind::PositionPosition => NullDamping::Off,
            ControllerKind::Stiffness | ControllerKind::Hybrid
                if !self.config.redundancy.dynamically_consistent_everywhere =>
            {
                NullDamping::Joint(self.null_joint_damping)
            }
            _ => NullDamping::Inertial,
        };
        self.redundancy.evaluate(
            model,
            &self.data,
            mass,
            q,
            qd,
            reference.elbow.as_ref(),
            damping,
        );

        match self.kind {
            ControllerKind::PositionPosition => {
                self.position_position_torque(model, q, qd, &reference, dt)
            }
            ControllerKind::Hybrid => self.hybrid_torque(&e, &ed),
            ControllerKind::Stiffness => self.stiffness_torque(&e, &ed),
            ControllerKind::Impedance => self.impedance_torque(&e, &ed, &f_s, qd),
            ControllerKind::Roic => self.roic_torque(&e, &ed, &f_s),
        }

        // The joints' own friction, as the URDF gives it, cancelled.
        self.friction.add_to(qd, &mut self.tau);
        // The joints' limits, whatever the law, the reference and the operator.
        if self.config.safety.limit_hold {
            self.hold_limits(model, q, qd);
        }
        // Saturation and a last check.
        for (t, lim) in self
            .tau
            .as_mut_slice()
            .iter_mut()
            .zip(self.effort.as_slice())
        {
            if t.abs() > *lim {
                *t = t.clamp(-lim, *lim);
                self.status.saturated = true;
            }
        }
        if !finite(&self.tau) {
            self.status.fault = Some(Fault::NonFiniteTorque);
            self.status.holding = true;
            self.hold_pose = None;
            self.previous_reference = None;
            // Gravity compensation and joint damping: τ = g(q) − D q̇.
            let d = self.config.safety.fault_damping;
            for i in 0..n {
                let lim = self.effort[i];
                self.tau[i] = (self.data.gravity_torque[i] - d * qd[i]).clamp(-lim, lim);
            }
            if !self.tau.iter().all(|t| t.is_finite()) {
                self.tau.copy_from(&self.last_gravity);
                self.status.stop = true;
            }
        }
        &self.tau
    }

    /// The joint-limit hold: within [`LIMIT_ZONE`] of a limit, no more torque
    /// towards it than gravity's, less a spring that reaches the joint's
    /// effort at the limit and a damper that reaches it at the joint's speed
    /// limit (towards the limit only). The law's torques cannot drive a
    /// joint into its limit; the null-space potential (eq. 2.16) keeps it
    /// away first where the task allows.
    ///
    /// ```text
    /// upper: τ_i ≤ g_i − k_i (q_i − (u_i − δ_i)) − c_i max(q̇_i, 0)     while q_i > u_i − δ_i
    /// lower: τ_i ≥ g_i + k_i ((l_i + δ_i) − q_i) − c_i min(q̇_i, 0)     while q_i < l_i + δ_i
    /// δ_i = min(LIMIT_ZONE, range_i / 10),  k_i = effort_i / δ_i,  c_i = effort_i / speed_i
    /// ```
    fn hold_limits(&mut self, model: &Model, q: &DVector<f64>, qd: &DVector<f64>) {
        for (i, joint) in model.joints.iter().enumerate() {
            let (lo, hi) = (joint.limits.lower, joint.limits.upper);
            if !(lo.is_finite() && hi.is_finite()) {
                continue;
            }
            let zone = LIMIT_ZONE.min(0.1 * (hi - lo));
            let (effort, g) = (self.effort[i], self.data.gravity_torque[i]);
            let k = effort / zone;
            let c = effort / self.velocity_limit[i].max(1e-3);
            let t = &mut self.tau[i];
            if q[i] > hi - zone {
                let cap = g - k * (q[i] - (hi - zone)) - c * qd[i].max(0.0);
                if *t > cap {
                    *t = cap;
                    self.status.at_limit = true;
                }
            } else if q[i] < lo + zone {
                let floor = g + k * ((lo + zone) - q[i]) - c * qd[i].min(0.0);
                if *t < floor {
                    *t = floor;
                    self.status.at_limit = true;
                }
            }
        }
    }

    /// A tick without a valid state: the last good gravity torque while the
    /// grace lasts, then a stop (the loop calls `ArmIo::stop`).
    pub fn invalid_state(&mut self, dt: f64) -> &DVector<f64> {
        let since = self.invalid_since.get_or_insert(0.0);
        *since += dt;
        let expired = *since > self.config.safety.invalid_state_grace;
        self.tau.copy_from(&self.last_gravity);
        self.status.fault = Some(Fault::InvalidState);
        self.status.holding = true;
        self.status.saturated = false;
        self.status.stop |= expired;
        self.hold_pose = None;
        self.previous_reference = None;
        &self.tau
    }

    fn check_reference(
        &self,
        r: &SlaveReference,
        x_s: &IsometryMatrix3<f64>,
        dt: f64,
    ) -> Result<(), Fault> {
        let finite = r.pose.translation.vector.iter().all(|x| x.is_finite())
            && r.pose.rotation.matrix().iter().all(|x| x.is_finite())
            && r.twist.is_finite()
            && r.elbow.is_none_or(|e| e.iter().all(|x| x.is_finite()));
        if !finite {
            return Err(Fault::NonFiniteReference);
        }
        let s = &self.config.safety;
        let p = r.pose.translation.vector;
        if (0..3).any(|i| p[i] < s.workspace_min[i] || p[i] > s.workspace_max[i])
            || (p - self.setup.follow_center).norm() > self.setup.follow_radius + FOLLOW_TOLERANCE
        {
            return Err(Fault::TargetOutsideWorkspace);
        }
        if (p - x_s.translation.vector).norm() > s.max_target_distance {
            return Err(Fault::TargetTooFar);
        }
        if r.twist.linear.norm() > s.max_reference_speed
            || r.twist.angular.norm() > s.max_reference_angular_speed
        {
            return Err(Fault::ReferenceTooFast);
        }
        let angle = |a: &IsometryMatrix3<f64>, b: &IsometryMatrix3<f64>| {
            teleop_core::pose::rotation_angle_between(&a.rotation, &b.rotation)
        };
        if angle(&r.pose, x_s) > s.max_target_angle {
            return Err(Fault::TargetAngleTooFar);
        }
        if !self.reference_rate_checks {
            return Ok(());
        }
        match self.previous_reference {
            // Following: the step since the previous reference, at most what
            // the speed limits cover over the time between their commands:
            // the sender's, no faster than ours plus the future bound, one
            // tick at least and `max_reference_gap` at most; and never more
            // than the per-tick caps.
            Some((prev, sent, received)) => {
                let t = (r.time - sent)
                    .min(r.received - received + REFERENCE_TIME_SLACK)
                    .clamp(dt, s.max_reference_gap.max(dt));
                let dp = (r.pose.translation.vector - prev.translation.vector).norm();
                let limit = (s.max_reference_speed * t + 1e-3).min(s.max_reference_step);
                let limit_angle =
                    (s.max_reference_angular_speed * t + 1e-3).min(s.max_reference_step_angle);
                if dp > limit || angle(&r.pose, &prev) > limit_angle {
                    return Err(Fault::ReferenceJump);
                }
            }
            // Leaving a hold: the reference must start where the tool is.
            None => {
                if (p - x_s.translation.vector).norm() > s.max_engage_distance
                    || angle(&r.pose, x_s) > s.max_engage_angle
                {
                    return Err(Fault::EngageTooFar);
                }
            }
        }
        Ok(())
    }

    /// F_s in the base frame about the tool centre, from a sensor reading,
    /// with the static weight of the tool below the sensor removed:
    /// the sensor sees W_env plus the tool's weight (sim::ft_sensor), so
    /// W_env = W_sensor − W_weight. None if the reading is unusable.
    fn environment_wrench(
        &self,
        model: &Model,
        frame: usize,
        w: &WristWrench,
    ) -> Option<Vector6<f64>> {
        let ws = w.wrench_in_sensor;
        let safety = &self.config.safety;
        if !ws.is_finite()
            || ws.force.norm() > safety.max_wrench_force
            || ws.torque.norm() > safety.max_wrench_torque
        {
            return None;
        }
        let base_from_sensor = frame_pose(model, &self.data, frame);
        let r = base_from_sensor.rotation;
        let s = base_from_sensor.translation.vector;
        let f = r * ws.force;
        let tau_s = r * ws.torque; // about the sensor origin
                                   // Tool weight: force m g at the tool's centre of mass c (base frame).
        let x_body = &self.data.base_from_body[self.tool.body];
        let c = x_body * nalgebra::Point3::from(self.tool.com);
        let weight = model.gravity * self.tool.mass;
        let f_env = f - weight;
        let tau_env_about_s = tau_s - (c.coords - s).cross(&weight);
        // Moment about the tool centre.
        let p = self.data.base_from_tip.translation.vector;
        let tau_env = tau_env_about_s - (p - s).cross(&f_env);
        Some(Vector6::new(
            f_env.x, f_env.y, f_env.z, tau_env.x, tau_env.y, tau_env.z,
        ))
    }

    /// The tool's spatial inertia about the tool point and its velocity
    /// terms, so that the inertial wrench the sensor sees is
    /// I_t ẍ + b (ẍ the tool's classical acceleration, task order), into
    /// `tool_about_tip` and `tool_bias`.
    ///
    /// With R, t the pose of the tool's body, c = R c_b + t its centre of
    /// mass, r = c − p its offset from the tool point p and I_c = R I_c,b Rᵀ:
    /// ```text
    /// I_t = [ m 1     −[m r]× ]      b = I_p (−ω × v, 0) + V ×* I_p V,   V = (ω, v)
    ///       [ [m r]×   I_p    ]      I_p = I_c + m (|r|² 1 − r rᵀ)
    /// ```
    /// (task order, linear rows first; b in the spatial algebra's (angular,
    /// linear) order, returned in task order).
    fn update_tool_inertia(&mut self, xd: &Vector6<f64>) {
        let tool = &self.tool;
        let x = &self.data.base_from_body[tool.body];
        let r = x.rotation.matrix();
        let offset =
            r * tool.com + x.translation.vector - self.data.base_from_tip.translation.vector;
        let about_p = r * tool.about_com * r.transpose()
            + teleop_core::spatial::parallel_axis(tool.mass, &offset);
        let ip = Inertia {
            mass: tool.mass,
            first_moment: offset * tool.mass,
            rotational: about_p,
        };
        self.tool_about_tip = ip;
        let twist = teleop_core::spatial::Motion::from_task_vector(xd);
        let mut b = ip.mul_motion(&teleop_core::spatial::Motion::new(
            Vector3::zeros(),
            -twist.angular.cross(&twist.linear),
        ));
        b.add_assign(&twist.cross_force(&ip.mul_motion(&twist)));
        self.tool_bias = b.to_task_vector();
    }

    /// The velocity-space projector I − J⁺J into `self.projector`, after `pinv`.
    pub(crate) fn velocity_projector(&mut self) {
        let n = self.model.nv();
        for r in 0..n {
            for c in 0..n {
                let mut s = if r == c { 1.0 } else { 0.0 };
                for k in 0..6 {
                    s -= self.pinv[(r, k)] * self.data.jacobian[(k, c)];
                }
                self.projector[(r, c)] = s;
            }
        }
    }

    /// τ += P Γ₀ with P the projector of the report for pp/hybrid/stiffness
    /// (I − J⁺J), or N when `dynamically_consistent_everywhere` is set.
    pub(crate) fn add_report_nullspace_torque(&mut self) {
        if self.config.redundancy.dynamically_consistent_everywhere {
            // N needs Λ and J̄: compute them now.
            self.projector.copy_from(&self.data.nullspace);
        } else {
            pseudo_inverse(
                &self.data.jacobian,
                self.config.controller.pinv_damping,
                &mut self.pinv,
            );
            self.velocity_projector();
        }
        self.projector
            .mul_to(&self.redundancy.gamma, &mut self.vec_a);
        self.tau += &self.vec_a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tool's inertia about the tool point and its velocity wrench
    /// against the spatial algebra's parametric transforms
    /// (`Inertia::transformed`, `from_com`, `to_matrix`, `mul_motion`),
    /// at several configurations and speeds.
    #[test]
    fn tool_inertia_matches_the_spatial_algebra() {
        let model = crate::lockstep::default_slave();
        let q0 = crate::lockstep::slave_home();
        let mut ctl = SlaveController::new(model.clone(), RemoteConfig::default(), &q0).unwrap();
        let frame = ctl
            .sensor_frame
            .expect("the default slave has a wrist sensor");
        let inertia = model.distal_inertia(frame);
        for k in 0..6 {
            let q = &q0 + DVector::from_fn(7, |i, _| 0.4 * ((i + 3 * k) as f64).sin());
            let qd = DVector::from_fn(7, |i, _| 0.8 * ((i * k + 1) as f64).cos());
            ctl.step(&q, &qd, None, None, 0.001);
            let x = ctl.data.base_from_body[model.frames[frame].body.unwrap()];
            let ib = inertia.transformed(x.rotation.matrix(), &x.translation.vector);
            let p = ctl.data.base_from_tip.translation.vector;
            let ip = Inertia::from_com(ib.mass, &(ib.com() - p), &ib.rotational_about_com());
            let m = ip.to_matrix();
            let task_order =
                |m: Matrix6<f64>| Matrix6::from_fn(|r, c| m[((r + 3) % 6, (c + 3) % 6)]);
            let expected = task_order(m);
            let got = task_order(ctl.tool_about_tip.to_matrix());
            let xd = jacobian_times(&ctl.data.jacobian, &qd);
            let twist = teleop_core::spatial::Motion::new(
                xd.fixed_rows::<3>(3).into(),
                xd.fixed_rows::<3>(0).into(),
            );
            let centripetal = teleop_core::spatial::Motion::new(
                Vector3::zeros(),
                -twist.angular.cross(&twist.linear),
            );
            let b = ip.mul_motion(&centripetal).to_vector()
                + twist.cross_force(&ip.mul_motion(&twist)).to_vector();
            let expected_bias = Vector6::from_fn(|r, _| b[(r + 3) % 6]);
            assert!(
                m.fixed_view::<3, 3>(0, 3).amax() > 1e-3,
                "the tool's centre of mass is off the tool point"
            );
            assert!(
                expected_bias.amax() > 1e-4,
                "the tool moves: {expected_bias}"
            );
            assert!((got - expected).amax() < 1e-12, "{}", got - expected);
            assert!(
                (ctl.tool_bias - expected_bias).amax() < 1e-12,
                "{}",
                ctl.tool_bias - expected_bias
            );
        }
    }
}
