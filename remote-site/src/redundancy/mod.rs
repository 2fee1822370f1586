//! Redundancy resolution (report §2, Table 1): arbitrary joint torques Γ₀
//! that the controllers project into the null space of the task.
//!
//! ```text
//! Γ₀ = w_jl Γ_joint_limits + w_et Γ_elbow_tracking + w_eo Γ_elbow_obstacles
//!    + w_ma Γ_mechanical_advantage + w_vr Γ_velocity_ratio + Γ_null_damping
//! ```
//! Every gradient is analytic (one file per objective); the tests check each
//! against finite differences of its potential.

pub mod elbow_obstacles;
pub mod elbow_tracking;
pub mod joint_limits;
pub mod null_damping;
pub mod transmission;

use nalgebra::{DVector, Matrix6xX, Vector3, Vector6};
use teleop_core::{jacobian::frame_jacobian, Data, Model};

use crate::config::RedundancyConfig;

/// What the objectives report each tick, for monitoring and plots.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ObjectiveValues {
    /// Joint-limit potential U_q (eq. 2.17, continuous form).
    pub joint_limit_potential: f64,
    /// Elbow-tracking potential (eq. 2.18) (J).
    pub elbow_tracking_potential: f64,
    /// Elbow position error norm (m), NaN without a target.
    pub elbow_error: f64,
    /// Obstacle potential of the elbow.
    pub elbow_obstacle_potential: f64,
    /// Force transmission ratio α along u_m.
    pub force_transmission_ratio: f64,
    /// Velocity transmission ratio β along u_v.
    pub velocity_transmission_ratio: f64,
}

/// Which null-motion damping Γ₀ carries (eq. 2.22 and its §5 variants).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NullDamping {
    /// None (position-position: the joint PD damps).
    Off,
    /// −k M q̇ (eq. 2.22), k = `null_damping` (1/s): dissipative under the
    /// dynamically consistent projector N.
    Inertial,
    /// −k_v q̇ (eq. 5.2, 5.33), k_v in N·m·s/rad: dissipative under I − J⁺J.
    Joint(f64),
}

/// Buffers of the redundancy objectives, sized once.
#[derive(Clone, Debug)]
pub struct Redundancy {
    pub config: RedundancyConfig,
    pub elbow_frame: usize,
    /// The weighted sum Γ₀ of the last evaluation, n.
    pub gamma: DVector<f64>,
    pub values: ObjectiveValues,
    pub(crate) scratch: DVector<f64>,
    pub(crate) elbow_jacobian: Matrix6xX<f64>,
}

impl Redundancy {
    /// The objectives of `config` with the elbow at link `elbow` (chosen by
    /// [`crate::arm_setup::SlaveSetup`] when the configuration names none).
    pub fn new(
        model: &Model,
        config: RedundancyConfig,
        elbow: &str,
    ) -> Result<Self, teleop_core::Invalid> {
        let n = model.nv();
        let elbow_frame = model.frame_index(elbow).ok_or_else(|| {
            let links: Vec<String> = model
                .frames
                .iter()
                .map(|f| format!("`{}`", f.name))
                .collect();
            teleop_core::Invalid::new(
                "redundancy.elbow_frame",
                format!("`{elbow}`"),
                format!("must be a link of the model: {}", links.join(", ")),
            )
        })?;
        Ok(Self {
            config,
            elbow_frame,
            gamma: DVector::zeros(n),
            values: ObjectiveValues::default(),
            scratch: DVector::zeros(n),
            elbow_jacobian: Matrix6xX::zeros(n),
        })
    }

    /// Evaluates Γ₀ into `self.gamma`, after forward kinematics, the tip
    /// Jacobian and the mass matrix are in `data` (`mass` is M or, for the
    /// ROIC, its diagonal approximation); `null_damping` chooses the
    /// damping term (see [`NullDamping`]).
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate(
        &mut self,
        model: &Model,
        data: &Data,
        mass: &nalgebra::DMatrix<f64>,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        elbow_target: Option<&Vector3<f64>>,
        null_damping: NullDamping,
    ) {
        let c = &self.config;
        self.gamma.fill(0.0);
        self.values = ObjectiveValues {
            elbow_error: f64::NAN,
            ..Default::default()
        };
        if c.joint_limit_weight > 0.0 {
            // Γ₀ += −w_jl ∂U_q/∂q (2.16–2.17, made continuous)
            self.values.joint_limit_potential = joint_limits::add_gradient(
                model,
                q,
                c.joint_limit_eta,
                c.joint_limit_threshold,
                -c.joint_limit_weight,
                &mut self.gamma,
            );
        }
        let need_elbow = (c.elbow_tracking_weight > 0.0 && elbow_target.is_some())
            || (c.elbow_obstacle_weight > 0.0 && !c.elbow_obstacles.is_empty());
        if need_elbow {
            frame_jacobian(
                model,
                data,
                self.elbow_frame,
                &Vector3::zeros(),
                &mut self.elbow_jacobian,
            );
            let p = teleop_core::kinematics::frame_pose(model, data, self.elbow_frame)
                .translation
                .vector;
            if let (true, Some(target)) = (c.elbow_tracking_weight > 0.0, elbow_target) {
                // Γ₀ += −J_e,vᵀ K_s (x_e − x_eᴰ) (2.18–2.19)
                let (u, err) = elbow_tracking::add_torque(
                    &self.elbow_jacobian,
                    &p,
                    target,
                    c.elbow_tracking_stiffness * c.elbow_tracking_weight,
                    &mut self.gamma,
                );
                self.values.elbow_tracking_potential = u;
                self.values.elbow_error = err;
            }
            if c.elbow_obstacle_weight > 0.0 {
                // Γ₀ += −J_e,vᵀ ∇U, the barrier around each region (§2)
                self.values.elbow_obstacle_potential = elbow_obstacles::add_torque(
                    &self.elbow_jacobian,
                    &p,
                    &c.elbow_obstacles,
                    c.elbow_obstacle_eta,
                    c.elbow_obstacle_influence,
                    c.elbow_obstacle_weight,
                    &mut self.gamma,
                );
            }
        }
        let mma = (c.mechanical_advantage_weight > 0.0).then(|| {
            let u = Vector6::from_row_slice(&c.mechanical_advantage_direction);
            (
                u,
                c.mechanical_advantage_gain * c.mechanical_advantage_weight,
            )
        });
        let mvr = (c.velocity_ratio_weight > 0.0).then(|| {
            let u = Vector6::from_row_slice(&c.velocity_ratio_direction);
            (u, c.velocity_ratio_gain * c.velocity_ratio_weight)
        });
        if mma.is_some() || mvr.is_some() {
            // Γ₀,i += −k (Jᵀu_m)ᵀ (∂J/∂q_i)ᵀ u_m (2.20), Γ₀,i += −k ∂U_v/∂q_i (2.21)
            let (alpha, beta) = transmission::add_transmission(
                &data.motion_subspace,
                &data.jacobian,
                &data.base_from_tip.translation.vector,
                mma.as_ref().map(|(u, k)| (u, *k)),
                mvr.as_ref().map(|(u, k)| (u, *k)),
                &mut self.gamma,
            );
            if mma.is_some() {
                self.values.force_transmission_ratio = alpha;
            }
            if mvr.is_some() {
                self.values.velocity_transmission_ratio = beta;
            }
        }
        match null_damping {
            NullDamping::Inertial if c.null_damping > 0.0 => {
                null_damping::add_torque(
                    mass,
                    qd,
                    c.null_damping,
                    &mut self.scratch,
                    &mut self.gamma,
                );
                // Γ₀ += −k_null M q̇ (2.22)
            }
            NullDamping::Joint(k) if k > 0.0 => {
                self.gamma.axpy(-k, qd, 1.0); // Γ₀ += −k_vnull q̇ (5.2, 5.33)
            }
            _ => {}
        }
    }
}
