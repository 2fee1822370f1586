//! A simulated arm for any [`Model`]: forward dynamics integrated at a fixed
//! physics step under the control step, torque saturation, joint friction,
//! joint-limit springs, contact with the environment at the tool, a wrist
//! force/torque sensor, and an external wrench (the operator's hand on a
//! master handle, or a test probe).
//!
//! ```text
//! τ = sat(τ_cmd) − B q̇ − F_c tanh(q̇ / v_c) + τ_limit(q, q̇) + J_toolᵀ W_tool
//! q̈ = ABA(q, q̇, τ)        (report eq. 2.1 with F_s = W_tool the wrench on the tool)
//! q̇ ← q̇ + h q̈,  q ← q + h q̇   semi-implicit (symplectic) Euler, h = physics step
//! ```
//! Integrator: semi-implicit Euler, one forward-dynamics evaluation per
//! step. It is symplectic (an undamped oscillation neither gains nor loses
//! energy on average, so a passive environment stays passive in simulation),
//! stable for stiff contact while ω h < 2, and its state change per step is
//! a single evaluation of the contact law, which keeps contact events crisp.
//! The default step, 0.25 ms (4 kHz), gives ω h = 0.25 for a 1 kg tool on a
//! 10⁴ N/m wall; joint-limit springs are sized per joint (ω = 2π·100 Hz on
//! the joint's effective inertia 1/(M⁻¹)_ii at q0).
//!
//! **The step is chosen from the arm.** Damping and springs are explicit, so
//! a light distal link with the URDF's friction, or a stiff wall against a
//! light tool, needs a smaller step than a heavy arm. At start the arm's
//! stiffest modes are taken from M at q0:
//! ```text
//! h ≤ 1 / λ_max(M⁻¹ B)                 B = diag(viscous friction), on every joint at once
//! h ≤ 0.5 / ω_l, 1 / (2ζ_l ω_l)         a joint-limit spring (one joint), ω_l = 2π·limit_frequency_hz
//! h ≤ 0.5 / √(K_E / m_min), m_min / B_E  the stiffest wall on the lightest apparent tool mass
//! ```
//! (each at most half the stability bound of the explicit update, with
//! room for M to change with the configuration), and each control period
//! is split into the fewest equal steps no longer than that and
//! `physics_dt`.
//!
//! **A diverged state stops the arm.** After every step each joint's
//! position and velocity must be finite and the speed below ten times the
//! URDF's velocity limit (at least 20 rad/s or m/s): otherwise the step is
//! undone, the brakes hold, and [`ArmIo::failure`] names the joint.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, Matrix6xX, Vector3};
use rand::{rngs::StdRng, SeedableRng};
use serde::{Deserialize, Serialize};

use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};
use teleop_core::spatial::Force;
use teleop_core::Invalid;
use teleop_core::{
    aba::aba,
    crba::crba,
    jacobian::point_jacobian,
    kinematics::{forward_kinematics, frame_pose},
};
use teleop_core::{Data, Model, Twist, Wrench};

use crate::environment::{Contact, Environment};
use crate::ft_sensor::{FtSensor, FtSensorSettings};

/// Settings of a simulated arm. Units SI; defaults in brackets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimArmSettings {
    /// Largest physics step (s) [0.00025]; the arm's stiffest mode may ask
    /// for a smaller one (module documentation).
    pub physics_dt: f64,
    /// Viscous joint friction per joint (N·m·s/rad); empty: the URDF's damping.
    pub viscous_friction: Vec<f64>,
    /// Coulomb joint friction per joint (N·m); empty: the URDF's friction.
    pub coulomb_friction: Vec<f64>,
    /// Speed that smooths Coulomb friction, tanh(q̇ / v) (rad/s) [0.01].
    pub coulomb_smoothing: f64,
    /// Natural frequency of the joint-limit springs (Hz) [100].
    pub limit_frequency_hz: f64,
    /// Damping ratio of the joint-limit springs [0.7].
    pub limit_damping_ratio: f64,
    /// Link whose origin is the tool centre [the model's tip].
    pub tool_frame: Option<String>,
    /// Radius of the spherical tool tip that touches the environment (m) [0.015].
    pub tool_radius: f64,
    /// Wrist F/T sensor; None for an arm without one [None].
    pub sensor: Option<FtSensorSettings>,
    /// Seed of the sensor noise [0].
    pub seed: u64,
}

impl Default for SimArmSettings {
    fn default() -> Self {
        Self {
            physics_dt: 2.5e-4,
            viscous_friction: Vec::new(),
            coulomb_friction: Vec::new(),
            coulomb_smoothing: 0.01,
            limit_frequency_hz: 100.0,
            limit_damping_ratio: 0.7,
            tool_frame: None,
            tool_radius: 0.015,
            sensor: None,
            seed: 0,
        }
    }
}

/// A simulated arm.
#[derive(Debug)]
pub struct SimArm {
    pub model: Arc<Model>,
    pub settings: SimArmSettings,
    pub environment: Environment,
    data: Data,
    /// Joint positions and velocities.
    pub state: JointState,
    /// Simulated time (s).
    pub time: f64,
    command: DVector<f64>,
    applied: DVector<f64>,
    tau: DVector<f64>,
    viscous: DVector<f64>,
    coulomb: DVector<f64>,
    limit_stiffness: DVector<f64>,
    limit_damping: DVector<f64>,
    tool_frame: usize,
    tool_jacobian: Matrix6xX<f64>,
    /// External wrench on the tool centre, base frame (hand, probe, test).
    pub external_wrench: Wrench,
    /// Contact at the last physics step.
    pub contact: Contact,
    sensor: Option<FtSensor>,
    reading: Option<Wrench>,
    rng: StdRng,
    /// Stopped by [`ArmIo::stop`]: brakes hold every joint where it is.
    pub stopped: bool,
    /// The largest stable step for the arm itself, and what sets it.
    arm_step: (f64, StepLimit),
    /// 1 / λ_max(J_v M⁻¹ J_vᵀ) at q0: the lightest apparent tool mass (kg).
    lightest_tool_mass: f64,
    /// Speeds beyond which a joint's state counts as diverged.
    speed_bound: DVector<f64>,
    /// The state before the last physics step (restored on divergence).
    previous: JointState,
    /// Set when the simulation diverged: the message names the joint.
    failure: Option<String>,
}

/// What limits the physics step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepLimit {
    /// `physics_dt` itself.
    Setting,
    /// The joint damping (URDF friction and the limit springs' damping) on a light mode.
    JointDamping,
    /// The joint-limit springs.
    LimitSprings,
    /// A wall of the environment against the lightest apparent tool mass.
    Contact,
}

impl StepLimit {
    pub fn describe(self) -> &'static str {
        match self {
            StepLimit::Setting => "the physics_dt setting",
            StepLimit::JointDamping => "joint damping on the arm's lightest mode",
            StepLimit::LimitSprings => "the joint-limit springs",
            StepLimit::Contact => "the stiffest wall against the lightest apparent tool mass",
        }
    }
}

impl SimArm {
    /// A simulated arm at configuration `q0`, at rest.
    pub fn new(
        model: Arc<Model>,
        settings: SimArmSettings,
        environment: Environment,
        q0: &DVector<f64>,
    ) -> Result<Self, Invalid> {
        let n = model.nv();
        validate(&settings, n)?;
        environment.validate()?;
        if q0.len() != n || !q0.iter().all(|x| x.is_finite()) {
            return Err(Invalid::new(
                "initial configuration",
                format!("{} entries", q0.len()),
                format!("must have {n} finite entries"),
            ));
        }
        let tool_frame = match &settings.tool_frame {
            Some(name) => model.frame_index(name).ok_or_else(|| {
                Invalid::new(
                    "tool_frame",
                    format!("`{name}`"),
                    "must be a link of the model",
                )
            })?,
            None => model
                .frame_index(&model.tip_link)
                .expect("the tip is a frame"),
        };
        let per_joint = |v: &Vec<f64>, urdf: &dyn Fn(usize) -> f64| {
            DVector::from_fn(n, |i, _| if v.is_empty() { urdf(i) } else { v[i] })
        };
        let viscous = per_joint(&settings.viscous_friction, &|i| model.joints[i].damping);
        let coulomb = per_joint(&settings.coulomb_friction, &|i| model.joints[i].friction);
        // Limit springs sized on each joint's effective inertia at q0,
        // 1 / (M⁻¹)_ii: what the joint feels with the others free to move
        // (on a joint whose axis lines up with another's, far less than M_ii).
        let mut data = Data::new(&model);
        let m = crba(&model, &mut data, q0).clone();
        let m_inv = m
            .clone()
            .cholesky()
            .map(|c| c.inverse())
            .unwrap_or_else(|| DMatrix::from_diagonal(&m.diagonal().map(|x| 1.0 / x)));
        let w = 2.0 * std::f64::consts::PI * settings.limit_frequency_hz;
        let effective = DVector::from_fn(n, |i, _| 1.0 / m_inv[(i, i)]);
        let limit_stiffness = effective.map(|i| i * w * w);
        let limit_damping = effective.map(|i| 2.0 * settings.limit_damping_ratio * i * w);
        let sensor = match &settings.sensor {
            Some(s) => Some(FtSensor::new(&model, s.clone())?),
            None => None,
        };
        // The stiffest modes at q0 (module documentation). Viscous friction
        // acts on every joint at once: its bound is modal. A limit spring acts
        // on one joint: by its sizing its mode is at ω with damping 2ζω.
        // (Coulomb friction is left out: tanh bounds it by F_c, so its steep
        // slope inside ±v_c can chatter there but never grow.)
        let lambda_b = match m.clone().cholesky() {
            Some(chol) => {
                let l_inv = chol
                    .l()
                    .try_inverse()
                    .unwrap_or_else(|| DMatrix::identity(n, n));
                (&l_inv * DMatrix::from_diagonal(&viscous) * l_inv.transpose())
                    .symmetric_eigenvalues()
                    .max()
            }
            None => f64::INFINITY,
        };
        let mut arm_step = (settings.physics_dt, StepLimit::Setting);
        for (h, why) in [
            (1.0 / lambda_b, StepLimit::JointDamping),
            (
                (0.5 / w).min(1.0 / (2.0 * settings.limit_damping_ratio * w)),
                StepLimit::LimitSprings,
            ),
        ] {
            if h < arm_step.0 {
                arm_step = (h, why);
            }
        }
        let lightest_tool_mass = {
            forward_kinematics(&model, &mut data, q0);
            let p = frame_pose(&model, &data, tool_frame).translation.vector;
            let mut jac = Matrix6xX::zeros(n);
            point_jacobian(
                &data.motion_subspace,
                model.frames[tool_frame].body,
                &p,
                &mut jac,
            );
            let jv = jac.rows(0, 3).into_owned();
            match m.clone().cholesky() {
                Some(chol) => {
                    let minv_jvt = chol.solve(&jv.transpose());
                    let inv = &jv * minv_jvt;
                    1.0 / inv.symmetric_eigenvalues().max()
                }
                None => 0.0,
            }
        };
        let speed_bound = DVector::from_fn(n, |i, _| {
            let v = model.joints[i].limits.velocity;
            if v.is_finite() && v > 0.0 {
                (10.0 * v).max(20.0)
            } else {
                100.0
            }
        });
        Ok(Self {
            arm_step,
            lightest_tool_mass,
            speed_bound,
            previous: JointState {
                q: q0.clone(),
                qd: DVector::zeros(n),
            },
            failure: None,
            rng: StdRng::seed_from_u64(settings.seed),
            data,
            state: JointState {
                q: q0.clone(),
                qd: DVector::zeros(n),
            },
            time: 0.0,
            command: DVector::zeros(n),
            applied: DVector::zeros(n),
            tau: DVector::zeros(n),
            viscous,
            coulomb,
            limit_stiffness,
            limit_damping,
            tool_frame,
            tool_jacobian: Matrix6xX::zeros(n),
            external_wrench: Wrench::default(),
            contact: Contact::default(),
            sensor,
            reading: None,
            stopped: false,
            settings,
            environment,
            model,
        })
    }

    /// The largest physics step for this arm in its environment, and what sets it.
    pub fn physics_step_limit(&self) -> (f64, StepLimit) {
        let mut limit = self.arm_step;
        let (k, b) = self.environment.stiffest();
        let m = self.lightest_tool_mass;
        if k > 0.0 && m > 0.0 {
            let h = (0.5 / (k / m).sqrt()).min(if b > 0.0 { m / b } else { f64::INFINITY });
            if h < limit.0 {
                limit = (h, StepLimit::Contact);
            }
        }
        limit
    }

    /// Advances the simulation by `duration`, in the fewest equal physics
    /// steps no longer than [`SimArm::physics_step_limit`]. A diverged arm
    /// stays where it stopped.
    pub fn step(&mut self, duration: f64) {
        let h_max = self.physics_step_limit().0;
        let steps = ((duration / h_max) - 1e-9).ceil().max(1.0) as usize;
        let h = duration / steps as f64;
        for _ in 0..steps {
            self.physics_step(h);
        }
    }

    /// Why the simulation stopped, if it diverged.
    pub fn divergence(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    fn physics_step(&mut self, h: f64) {
        if self.stopped {
            // Brakes: the joints hold their positions.
            self.state.qd.fill(0.0);
            self.time += h;
            return;
        }
        let model = &*self.model;
        let n = model.nv();
        let (q, qd) = (&mut self.state.q, &mut self.state.qd);
        // Tool pose, velocity and contact.
        forward_kinematics(model, &mut self.data, q);
        let base_from_tool = frame_pose(model, &self.data, self.tool_frame);
        let p = base_from_tool.translation.vector;
        point_jacobian(
            &self.data.motion_subspace,
            model.frames[self.tool_frame].body,
            &p,
            &mut self.tool_jacobian,
        );
        let twist = &self.tool_jacobian * &*qd;
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        self.contact = self.environment.contact(&p, &v, self.settings.tool_radius);
        let w = Wrench::new(
            self.contact.wrench_at_tool.force + self.external_wrench.force,
            self.contact.wrench_at_tool.torque + self.external_wrench.torque,
        );
        // Joint torques.
        for i in 0..n {
            let limits = model.joints[i].limits;
            let sat = limits.effort;
            let cmd = self.command[i].clamp(-sat, sat);
            self.applied[i] = cmd;
            let mut t = cmd
                - self.viscous[i] * qd[i]
                - self.coulomb[i] * (qd[i] / self.settings.coulomb_smoothing).tanh();
            if q[i] < limits.lower {
                t += self.limit_stiffness[i] * (limits.lower - q[i])
                    - self.limit_damping[i] * qd[i].min(0.0);
            } else if q[i] > limits.upper {
                t += self.limit_stiffness[i] * (limits.upper - q[i])
                    - self.limit_damping[i] * qd[i].max(0.0);
            }
            let col = self.tool_jacobian.column(i);
            t += col[0] * w.force.x
                + col[1] * w.force.y
                + col[2] * w.force.z
                + col[3] * w.torque.x
                + col[4] * w.torque.y
                + col[5] * w.torque.z;
            self.tau[i] = t;
        }
        aba(model, &mut self.data, q, qd, &self.tau);
        // Sensor from the same state.
        if let Some(sensor) = &mut self.sensor {
            let last = n - 1;
            let env = Force {
                angular: w.torque + p.cross(&w.force),
                linear: w.force,
            };
            let ideal = sensor.ideal(
                &self.data.base_from_body[last],
                &self.data.velocity[last],
                &self.data.acceleration[last],
                &env,
            );
            self.reading = Some(sensor.sample(&ideal, h, &mut self.rng));
        }
        // Semi-implicit Euler.
        self.previous.q.copy_from(q);
        self.previous.qd.copy_from(qd);
        for i in 0..n {
            qd[i] += h * self.data.qdd[i];
            q[i] += h * qd[i];
        }
        self.time += h;
        if let Some(i) = (0..n).find(|&i| !(q[i].is_finite() && qd[i].abs() <= self.speed_bound[i]))
        {
            self.diverged(i, h);
        }
    }

    /// Undoes the last step, holds the arm and records why (allocates, once).
    #[cold]
    fn diverged(&mut self, joint: usize, h: f64) {
        let j = &self.model.joints[joint];
        let unit = if j.kind.is_prismatic() {
            "m/s"
        } else {
            "rad/s"
        };
        let (q, qd) = (self.state.q[joint], self.state.qd[joint]);
        self.failure = Some(format!(
            "the simulation diverged at joint {} (q = {q:.3e}, q̇ = {qd:.3e} {unit}, beyond {:.1} {unit}) at t = {:.4} s with a physics step of {:.1} µs; the arm is stopped",
            j.name,
            self.speed_bound[joint],
            self.time,
            h * 1e6,
        ));
        self.state.q.copy_from(&self.previous.q);
        self.state.qd.fill(0.0);
        self.stopped = true;
        self.command.fill(0.0);
    }

    /// Torques actually applied at the last step (after saturation).
    pub fn applied_torques(&self) -> &DVector<f64> {
        &self.applied
    }

    /// Pose of the tool centre in the base frame (forward kinematics of the current state).
    pub fn tool_pose(&mut self) -> nalgebra::IsometryMatrix3<f64> {
        forward_kinematics(&self.model, &mut self.data, &self.state.q);
        frame_pose(&self.model, &self.data, self.tool_frame)
    }

    /// Twist of the tool centre in the base frame.
    pub fn tool_twist(&mut self) -> Twist {
        let x = self.tool_pose();
        point_jacobian(
            &self.data.motion_subspace,
            self.model.frames[self.tool_frame].body,
            &x.translation.vector,
            &mut self.tool_jacobian,
        );
        Twist::from_vector(&(&self.tool_jacobian * &self.state.qd))
    }

    /// Index of the tool frame in `model.frames`.
    pub fn tool_frame(&self) -> usize {
        self.tool_frame
    }

    /// Puts the arm at `q` with velocity `qd` (tests and scenario starts).
    pub fn reset(&mut self, q: &DVector<f64>, qd: &DVector<f64>) {
        self.state.q.copy_from(q);
        self.state.qd.copy_from(qd);
    }
}

fn validate(s: &SimArmSettings, n: usize) -> Result<(), Invalid> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(s.physics_dt) && s.physics_dt <= 0.01) {
        return Err(Invalid::new(
            "physics_dt",
            s.physics_dt,
            "must be in (0, 0.01] s",
        ));
    }
    for (name, v) in [
        ("viscous_friction", &s.viscous_friction),
        ("coulomb_friction", &s.coulomb_friction),
    ] {
        if !(v.is_empty() || v.len() == n) {
            return Err(Invalid::new(
                name,
                format!("{} entries", v.len()),
                format!("must be empty or have {n} entries"),
            ));
        }
        if !v.iter().all(|x| x.is_finite() && *x >= 0.0) {
            return Err(Invalid::new(
                name,
                format!("{v:?}"),
                "entries must be finite and ≥ 0",
            ));
        }
    }
    if !positive(s.coulomb_smoothing) {
        return Err(Invalid::new(
            "coulomb_smoothing",
            s.coulomb_smoothing,
            "must be > 0 rad/s",
        ));
    }
    if !positive(s.limit_frequency_hz) {
        return Err(Invalid::new(
            "limit_frequency_hz",
            s.limit_frequency_hz,
            "must be > 0",
        ));
    }
    if !(s.limit_damping_ratio.is_finite() && s.limit_damping_ratio >= 0.0) {
        return Err(Invalid::new(
            "limit_damping_ratio",
            s.limit_damping_ratio,
            "must be ≥ 0",
        ));
    }
    if !(s.tool_radius.is_finite() && s.tool_radius >= 0.0) {
        return Err(Invalid::new("tool_radius", s.tool_radius, "must be ≥ 0 m"));
    }
    if let Some(sensor) = &s.sensor {
        FtSensor::validate(sensor)?;
    }
    Ok(())
}

impl ArmIo for SimArm {
    fn dof(&self) -> usize {
        self.model.nv()
    }

    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
        state.q.copy_from(&self.state.q);
        state.qd.copy_from(&self.state.qd);
        Ok(())
    }

    fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
        self.reading.map(|w| WristWrench {
            wrench_in_sensor: w,
        })
    }

    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault> {
        if tau.len() != self.command.len() {
            return Err(ArmFault::DofMismatch {
                expected: self.command.len(),
                found: tau.len(),
            });
        }
        if !tau.iter().all(|t| t.is_finite()) {
            return Err(ArmFault::NonFiniteCommand);
        }
        if self.stopped {
            return Err(ArmFault::Stopped);
        }
        self.command.copy_from(tau);
        Ok(())
    }

    fn stop(&mut self) -> Result<(), ArmFault> {
        self.stopped = true;
        self.command.fill(0.0);
        Ok(())
    }

    /// One period of physics under the torques written.
    fn finish_tick(&mut self, period: f64) {
        self.step(period);
    }

    fn contact_wrench(&self) -> Option<teleop_core::Wrench> {
        Some(self.contact.wrench_at_tool)
    }

    fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }
}
