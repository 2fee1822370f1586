//! The probe-method master controller (report §3.2, eq. 3.1–3.8).
//!
//! ```text
//! τ_m = J_mᵀ (F_r + F_c + F_b) + τ_grav                                  (3.2)
//! F_r = ρ σ F_s                 reflected slave wrench, ρ ∈ [0, 1] the watchdog ramp (3.1)
//! F_c = K_pm (x_s − x_m) + K_vm (ẋ_s − ẋ_m) − D_h ẋ_m   light stiffness coupling (3.4), diagonal gains > 0 (3.5–3.8),
//!       plus light damping D_h of the handle itself (the report's 3.11 damps ẋ_m)
//! F_b                           the soft virtual boundary (keeps the slave target reachable)
//! clutch open or slave silent:  F_c = −D_free ẋ_m
//! ```
//! x_s, ẋ_s and F_s are the slave's, mapped into the master frame
//! ([`crate::mapping`]). The total task force F_r + F_c + F_b is limited in
//! norm and per axis before it reaches the joints, whatever the slave reports.
//! The pose error x_s − x_m is taken on SE(3) (position difference, SO(3) log).
//!
//! Passivity (master port of [`teleop_link::passivity`]): F_r + K_pm e +
//! K_vm ė is what the channel puts on the handle; when the controller is
//! on and the port would hand the operator energy the slave has not put in,
//! that force is damped along ẋ_m before the limits (the handle's own
//! damping D_h and the boundary are local, outside the channel).

use std::sync::Arc;

use nalgebra::{DVector, IsometryMatrix3, Vector6};
use teleop_core::arm_io::HandleState;
use teleop_core::jacobian::{compute_tip_jacobian, jacobian_times, jacobian_transpose_times};
use teleop_core::kinematics::{forward_kinematics, update_body_inertias};
use teleop_core::rnea::rnea_pass;
use teleop_core::{pose_error, Data, Model, Twist, Wrench};
use teleop_link::passivity::{PassivitySettings, PortEnergy};

use crate::config::MasterGains;

/// What the master controller reports after each step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MasterStatus {
    /// Handle pose x_m (master base frame).
    pub handle_pose: IsometryMatrix3<f64>,
    /// Handle twist ẋ_m.
    pub handle_twist: Twist,
    /// The force the operator feels: the limited total task force (master frame).
    pub felt: Wrench,
    /// The reflected part ρ σ F_s before limiting.
    pub reflected: Wrench,
    /// Whether the force limit clipped this step.
    pub limited: bool,
    /// The coupling spring's energy ½ eᵀ K_pm e, e = x_s − x_m (J; the
    /// potential term of the Liapunov function, eq. 3.12); 0 when uncoupled.
    pub coupling_potential: f64,
    /// The coupling's error e = x_s − x_m and its rate ė (master frame, zero uncoupled).
    pub coupling_error: Vector6<f64>,
    pub coupling_rate: Vector6<f64>,
}

/// The master controller with its buffers (built once, stepped at the control rate).
#[derive(Debug)]
pub struct ProbeMaster {
    pub model: Arc<Model>,
    pub data: Data,
    /// K_pm in use.
    pub stiffness: [f64; 6],
    /// K_vm in use.
    pub damping: [f64; 6],
    pub gains: MasterGains,
    pub tau: DVector<f64>,
    pub status: MasterStatus,
    /// The master port's passivity observer and controller (energy scale s/σ).
    pub passivity: PortEnergy,
    pub passivity_settings: PassivitySettings,
    /// Whether the passivity controller may act.
    pub passivity_active: bool,
    /// Control period (s), for the energy books.
    pub period: f64,
    /// The joint friction cancelled (`master.friction_compensation` of the URDF's).
    pub friction: teleop_core::friction::FrictionModel,
    /// q̇ of the last [`ProbeMaster::update_kinematics`].
    qd: DVector<f64>,
}

/// Viscous friction (N·m·s/rad) each master joint keeps uncompensated: the
/// sampled coupling leaks a little energy that the joints' own friction
/// absorbs (with master6's 0.002 cancelled, L rose by a fifth after the
/// operator let go; kept, it does not rise).
pub const MASTER_KEPT_VISCOUS: f64 = 0.1;

/// The slave's state mapped into the master frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MappedSlave {
    pub pose: IsometryMatrix3<f64>,
    pub twist: Twist,
    /// σ F_s in the master frame.
    pub wrench: Wrench,
}

impl ProbeMaster {
    pub fn new(
        model: Arc<Model>,
        gains: MasterGains,
        stiffness: [f64; 6],
        damping: [f64; 6],
    ) -> Self {
        let n = model.nv();
        Self {
            data: Data::new(&model),
            stiffness,
            damping,
            tau: DVector::zeros(n),
            status: MasterStatus::default(),
            passivity: PortEnergy::new(1.0),
            passivity_settings: PassivitySettings::master(),
            passivity_active: false,
            period: 0.001,
            friction: teleop_core::friction::FrictionModel::from_urdf(
                &model,
                gains.friction_compensation,
            )
            .keeping_viscous(gains.friction_compensation * MASTER_KEPT_VISCOUS),
            qd: DVector::zeros(n),
            gains,
            model,
        }
    }

    /// Forward kinematics of the handle (pose and twist into `status`) for the state (q, q̇).
    pub fn update_kinematics(&mut self, q: &DVector<f64>, qd: &DVector<f64>) {
        let model = &*self.model;
        forward_kinematics(model, &mut self.data, q);
        compute_tip_jacobian(model, &mut self.data);
        self.status.handle_pose = self.data.base_from_tip; // x_m
        let xd_m = jacobian_times(&self.data.jacobian, qd); // ẋ_m = J_m q̇
        self.qd.copy_from(qd);
        self.status.handle_twist = Twist::from_vector(&xd_m);
    }

    /// The handle of a Cartesian device as measured by its driver (the
    /// joint-space [`ProbeMaster::update_kinematics`] for a haptic device).
    pub fn set_handle(&mut self, handle: &HandleState) {
        self.status.handle_pose = handle.pose; // x_m
        self.status.handle_twist = handle.twist; // ẋ_m
    }

    /// One step after [`ProbeMaster::update_kinematics`]: `slave` None (clutch
    /// open or no fresh slave state) leaves gravity compensation and light
    /// damping; `ramp` ρ scales the reflected wrench; `boundary` is F_b.
    pub fn step(
        &mut self,
        slave: Option<&MappedSlave>,
        ramp: f64,
        boundary: &Vector6<f64>,
    ) -> &DVector<f64> {
        let f = self.task_wrench(slave, ramp, boundary);
        self.joint_torques(&f)
    }

    /// τ_m = J_mᵀ F + τ_grav (eq. 3.2) and the joints' friction cancelled, for
    /// the task wrench F of [`ProbeMaster::task_wrench`].
    pub fn joint_torques(&mut self, f: &Vector6<f64>) -> &DVector<f64> {
        let model = &*self.model;
        update_body_inertias(model, &mut self.data);
        rnea_pass(model, &mut self.data, None, None, true); // τ_grav in data.tau
        self.tau.copy_from(&self.data.tau);
        jacobian_transpose_times(&self.data.jacobian, f, &mut self.tau, true); // τ_m = J_mᵀ F + τ_grav (3.2)
        self.friction.add_to(&self.qd, &mut self.tau); // + the joints' own friction, cancelled
        &self.tau
    }

    /// A joint-space master's torques for the task wrench in
    /// `status.felt`, with the free damping `fade` F_c = −D_free ẋ_m while
    /// the slave is silent and the reflection fades (outside the limits).
    pub fn arm_torques(&mut self, fade: Option<&Vector6<f64>>) {
        let f = self.status.felt.to_vector();
        self.joint_torques(&f); // τ_m = J_mᵀ F + τ_grav (3.2)
        if let Some(f_c) = fade {
            jacobian_transpose_times(&self.data.jacobian, f_c, &mut self.tau, true);
            // τ_m += J_mᵀ F_c (3.2)
        }
    }

    /// τ += J_vᵀ f: a force `f` (base frame, N) at the handle point added to
    /// a joint-space master's torques (the adaptive layer's dither).
    pub fn add_handle_force(&mut self, f: &nalgebra::Vector3<f64>) {
        let w = Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0);
        jacobian_transpose_times(&self.data.jacobian, &w, &mut self.tau, true); // τ += J_vᵀ f
    }

    /// The task wrench F = F_r + F_c + F_b on the handle, limited (the
    /// module's laws), from the handle's pose and twist in `status`; the
    /// status records it. A Cartesian device renders it as it is.
    pub fn task_wrench(
        &mut self,
        slave: Option<&MappedSlave>,
        ramp: f64,
        boundary: &Vector6<f64>,
    ) -> Vector6<f64> {
        self.wave_wrench(slave, None, ramp, boundary)
    }

    /// [`ProbeMaster::task_wrench`] with, when `wave` is given, the wave
    /// channel's force (master frame, [`teleop_link::wave`]) in place of the
    /// probe method's coupling on the translational axes; the rotational
    /// ones keep the coupling (the wave channel carries translation only).
    /// The passivity layer's controller is idle with the wave channel (the
    /// channel is its own); its observer books the port either way.
    pub fn wave_wrench(
        &mut self,
        slave: Option<&MappedSlave>,
        wave: Option<&nalgebra::Vector3<f64>>,
        ramp: f64,
        boundary: &Vector6<f64>,
    ) -> Vector6<f64> {
        let xd_m = self.status.handle_twist.to_vector();
        let mut f = *boundary; // F = F_b + …
        let mut f_r = Vector6::zeros();
        match slave {
            Some(s) => {
                let e = pose_error(&s.pose, &self.status.handle_pose); // e = x_s − x_m (3.4)
                self.status.coupling_potential =
                    0.5 * (0..6).map(|i| self.stiffness[i] * e[i] * e[i]).sum::<f64>(); // ½ eᵀ K_pm e (3.12)
                let ed = s.twist.to_vector() - xd_m; // ė = ẋ_s − ẋ_m
                self.status.coupling_error = e;
                self.status.coupling_rate = ed;
                f_r = s.wrench.to_vector() * ramp.clamp(0.0, 1.0); // F_r = ρ σ F_s (3.1), σ in the map
                let mut channel = [0.0; 6];
                for i in 0..6 {
                    // F_r + K_pm e + K_vm ė: what the channel puts on the handle (3.1), (3.4)
                    channel[i] = f_r[i] + self.stiffness[i] * e[i] + self.damping[i] * ed[i];
                }
                let act = match wave {
                    Some(w) => {
                        for i in 0..3 {
                            channel[i] = ramp.clamp(0.0, 1.0) * w[i];
                            f_r[i] = channel[i];
                        }
                        false
                    }
                    None => self.passivity_active,
                };
                let v: [f64; 6] = xd_m.into();
                self.passivity.limit_force(
                    &mut channel,
                    &v,
                    self.period,
                    &self.passivity_settings,
                    act,
                );
                for i in 0..6 {
                    // F = F_b + F_r + F_c, with the handle's damping −D_h ẋ_m in F_c (3.4)
                    f[i] += channel[i] - self.gains.handle_damping[i] * xd_m[i];
                }
            }
            None => {
                self.status.coupling_potential = 0.0;
                self.status.coupling_error = Vector6::zeros();
                self.status.coupling_rate = Vector6::zeros();
                for i in 0..6 {
                    f[i] -= self.gains.free_damping[i] * xd_m[i]; // F_c = −D_free ẋ_m
                }
            }
        }
        self.finish_wrench(f, f_r)
    }

    /// The limits on the wrench `f` (per axis, then the force's norm; a
    /// non-finite one becomes zero) and the status it leaves (`f_r` what
    /// was reflected).
    fn finish_wrench(&mut self, mut f: Vector6<f64>, f_r: Vector6<f64>) -> Vector6<f64> {
        // Force limits: per axis, then the norm of the force part.
        let mut limited = false;
        for i in 0..6 {
            let l = self.gains.axis_limit[i];
            if f[i].abs() > l {
                f[i] = f[i].clamp(-l, l);
                limited = true;
            }
        }
        let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        if norm > self.gains.force_limit {
            let s = self.gains.force_limit / norm;
            for i in 0..3 {
                f[i] *= s;
            }
            limited = true;
        }
        if !f.iter().all(|x| x.is_finite()) {
            f.fill(0.0);
            limited = true;
        }
        self.status.felt = Wrench::from_vector(&f);
        self.status.reflected = Wrench::from_vector(&f_r);
        self.status.limited = limited;
        f
    }
}
