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
//!
//! The checks on each reference and the joint-limit hold are in `safety.rs`,
//! the tool below the wrist sensor in `tool.rs`, the pseudo-inverse and the
//! null-space projector in `nullspace.rs`.

pub mod hybrid;
pub mod impedance;
mod nullspace;
pub mod position_position;
pub mod roic;
mod safety;
pub mod stiffness;
mod tool;

pub(crate) use nullspace::pseudo_inverse;
use nullspace::self_motion_inertia;
pub use safety::{FOLLOW_TOLERANCE, LIMIT_ZONE, REFERENCE_TIME_SLACK};
use tool::ToolBody;

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, IsometryMatrix3, MatrixXx6, Vector3, Vector6};
use teleop_core::arm_io::WristWrench;
use teleop_core::crba::crba_pass;
use teleop_core::jacobian::compute_tip_jacobian;
use teleop_core::kinematics::{forward_kinematics, update_body_inertias};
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
    /// The environment's wrench on the tool, base frame, about the tool
    /// centre, as the operator is sent it: the sensor's reading less the
    /// tool's weight and its inertial wrench I_t ẍ + b at the tool's
    /// measured acceleration (the laws' own F_s is the reading less the
    /// weight; a tool's swing is not contact).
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
    /// every tick with a sensor (the reported wrench reads them too).
    pub(crate) tool_about_tip: Inertia,
    pub(crate) tool_bias: Vector6<f64>,
    /// The tool's twist on the last tick (task order), for its measured
    /// acceleration.
    last_tool_twist: Option<Vector6<f64>>,
    // Joint gains (position-position, hybrid).
    joint_stiffness: DVector<f64>,
    joint_damping: DVector<f64>,
    // Position-position state q_D, q̇_D and its kinematics.
    q_desired: DVector<f64>,
    qd_desired: DVector<f64>,
    desired_data: Data,
    q_desired_ready: bool,
    /// q_D held where [`SlaveController::hold_joint_target`] put it (analysis).
    joint_target_held: bool,
    // Scratch.
    pinv: MatrixXx6<f64>,
    projector: DMatrix<f64>,
    mass_diag: DMatrix<f64>,
    vec_a: DVector<f64>,
    vec_b: DVector<f64>,
}

pub(crate) use teleop_core::jacobian::{jacobian_times, jacobian_transpose_times};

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
            last_tool_twist: None,
            joint_stiffness,
            joint_damping,
            q_desired: q0.clone(),
            qd_desired: DVector::zeros(n),
            q_desired_ready: false,
            joint_target_held: false,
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

    /// Position-position with q_D = `q`, held (the report's eq. 4.2 for a
    /// fixed target, without the inverse-kinematics term of 4.3): Table 2's
    /// far runs of the printed law.
    pub fn hold_joint_target(&mut self, q: &DVector<f64>) {
        self.q_desired.copy_from(q);
        self.qd_desired.fill(0.0);
        self.q_desired_ready = true;
        self.joint_target_held = true;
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
        // What the operator feels: F_s + I_t ẍ + b, ẍ the tool's
        // acceleration over the last tick, the one the reading is from.
        if self.sensor_frame.is_some() {
            self.update_tool_inertia(&xd_s);
            let accel = match self.last_tool_twist {
                Some(last) if dt > 0.0 => (xd_s - last) / dt,
                _ => Vector6::zeros(),
            };
            let inertial = self
                .tool_about_tip
                .mul_motion(&teleop_core::spatial::Motion::from_task_vector(&accel))
                .to_task_vector();
            self.status.wrench = Wrench::from_vector(&(f_s + inertial + self.tool_bias));
        } else {
            self.status.wrench = Wrench::from_vector(&f_s);
        }
        self.last_tool_twist = Some(xd_s);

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
}
