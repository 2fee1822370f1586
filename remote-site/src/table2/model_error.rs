//! Table 2 under model error: the controllers keep the nominal model while
//! the plant they drive is off from it, as every real arm is. What a user
//! chooses a controller by is how its stiffness, coupling and stability
//! hold up then.
//!
//! ```text
//! inertia   every body's mass and rotational inertia × (1 ± 0.2), the sign
//!           alternating along the chain (+ on the first), centres of mass kept
//! payload   0.5 kg at the tool point, unmodelled (beyond the wrist sensor,
//!           which weighs it)
//! tilt      gravity 2° off the model's (a base mounted out of level)
//! ```

use std::sync::Arc;

use nalgebra::{DVector, Rotation3, Vector3};
use serde::Serialize;
use teleop_core::{pose_error, spatial::Inertia, Model};
use teleop_sim::Environment;

use super::{cv, SlaveRig};
use crate::config::{ControllerKind, RemoteConfig};
use crate::lockstep::fixed;
use teleop_core::arm_io::ArmIo;

/// One way the plant differs from the controller's model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum ModelError {
    /// Link masses and inertias ±20 %.
    Inertia,
    /// 0.5 kg at the tool, unmodelled.
    Payload,
    /// Gravity 2° off.
    Tilt,
}

impl ModelError {
    pub const ALL: [ModelError; 3] = [ModelError::Inertia, ModelError::Payload, ModelError::Tilt];

    pub fn name(self) -> &'static str {
        match self {
            ModelError::Inertia => "inertia",
            ModelError::Payload => "payload",
            ModelError::Tilt => "tilt",
        }
    }

    /// What the plant is: `nominal` with this error.
    pub fn plant(self, nominal: &Model) -> Model {
        let mut m = nominal.clone();
        match self {
            ModelError::Inertia => {
                let factor = |i: usize| if i.is_multiple_of(2) { 1.2 } else { 0.8 };
                let scaled = |x: &Inertia, f: f64| Inertia {
                    mass: x.mass * f,
                    first_moment: x.first_moment * f,
                    rotational: x.rotational * f,
                };
                for (i, b) in m.bodies.iter_mut().enumerate() {
                    b.set_inertia(scaled(&b.inertia, factor(i)))
                        .expect("a positive multiple of a physical inertia is physical");
                }
                // The links' own inertias alike: the wrist sensor weighs
                // those beyond it.
                for f in &mut m.frames {
                    if let Some(i) = f.body {
                        f.inertia = scaled(&f.inertia, factor(i));
                    }
                }
            }
            ModelError::Payload => {
                let tip = m.body_from_tip.translation.vector;
                let b = m.bodies.last_mut().expect("a model has a body");
                let mut with = b.inertia;
                with.add_assign(&Inertia::from_com(0.5, &tip, &nalgebra::Matrix3::zeros()));
                b.set_inertia(with)
                    .expect("a point mass added to a physical body is physical");
                // On the tip link too, so the wrist sensor (which weighs the
                // links beyond it) feels it as a real one would.
                let tip_link = m.tip_link.clone();
                if let Some(f) = m.frames.iter_mut().find(|f| f.name == tip_link) {
                    let point =
                        Inertia::from_com(0.5, &Vector3::zeros(), &nalgebra::Matrix3::zeros());
                    f.inertia.add_assign(&point);
                }
            }
            ModelError::Tilt => {
                m.gravity =
                    Rotation3::from_axis_angle(&Vector3::x_axis(), 2f64.to_radians()) * m.gravity;
            }
        }
        m
    }
}

/// The controller `kind` with the `nominal` model on a plant with `error`:
/// as [`super::rig`] (ideal joints, a wrist sensor when the wrench
/// feedback is on), the plant's dynamics from [`ModelError::plant`].
pub fn rig_with_error(
    nominal: &Arc<Model>,
    config: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
    error: ModelError,
) -> SlaveRig {
    let n = nominal.nv();
    let plant = Arc::new(error.plant(nominal));
    let settings = super::ideal_arm(n, config);
    let arm = teleop_sim::SimArm::new(plant, settings, Environment::default(), q)
        .expect("a plant for a validated model");
    let zeros = vec![0.0; n];
    SlaveRig::on_plant(
        arm,
        nominal.clone(),
        config.clone(),
        kind,
        q,
        &zeros,
        &zeros,
    )
    .expect("a rig for a validated model")
}

/// Table 2's columns on a plant with one model error, beside the exact ones.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ErrorRow {
    pub stiffness_cv: f64,
    pub coupling: f64,
    /// Runs (of 10 per configuration: 3 probes, 6 steps, the rest) whose
    /// simulation failed (a joint past the speed guard); their numbers are
    /// left out of the columns.
    pub failed_runs: usize,
    /// The largest rest offset of the tool from its target over the
    /// configurations, unloaded (m): what the error costs in position.
    pub static_error_m: f64,
    /// From a start perturbed by up to 0.08 rad per joint, the fastest
    /// joint over the last 0.5 s of 5 s, largest over the configurations
    /// (rad/s): the local stability the error leaves.
    pub final_speed: f64,
}

impl ErrorRow {
    /// Every configuration came to rest (< 0.05 rad/s) there.
    pub fn rests(&self) -> bool {
        self.final_speed < 0.05
    }
}

/// From [`super::local::small_start`], the start pose held as target: the fastest joint
/// speed over the last 0.5 s of [`super::SETTLE_WINDOW`] (rad/s; at rest below
/// 0.05), wherever the arm rests (a plant off its model rests off the
/// target).
fn speed_after_small_perturbation(mut r: SlaveRig, q: &DVector<f64>, seed: u64) -> f64 {
    let target = r.arm.tool_pose();
    r.arm.reset(
        &super::local::small_start(q, seed),
        &DVector::zeros(q.len()),
    );
    let trace = r.run(super::SETTLE_WINDOW, |_| Some(fixed(target)));
    let tail = (0.5 / r.period).round() as usize;
    trace
        .iter()
        .rev()
        .take(tail)
        .map(|s| s.qd.amax())
        .fold(0.0, f64::max)
}

/// The row for `kind` on a plant with `error`, over `configs`.
pub fn error_row(
    nominal: &Arc<Model>,
    config: &RemoteConfig,
    kind: ControllerKind,
    configs: &[DVector<f64>],
    error: ModelError,
    seed: u64,
) -> ErrorRow {
    let at = |q: &DVector<f64>| rig_with_error(nominal, config, kind, q, error);
    let mut per_axis = [Vec::new(), Vec::new(), Vec::new()];
    let (mut coupling, mut static_error, mut speed): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let mut failed = 0;
    for (i, q) in configs.iter().enumerate() {
        for (axis, values) in per_axis.iter_mut().enumerate() {
            match super::stiffness_after(at(q), axis, 1.0) {
                k if k.is_nan() => failed += 1,
                k => values.push(k),
            }
        }
        for step in 0..6 {
            match super::coupling_after(at(q), step, 1.0) {
                c if c.is_nan() => failed += 1,
                c => coupling = coupling.max(c),
            }
        }
        let mut r = at(q);
        let target = r.arm.tool_pose();
        let rest = super::settled(&mut r, 2.0);
        if r.arm.failure().is_some() {
            failed += 1;
            continue;
        }
        static_error = static_error.max(pose_error(&target, &rest).fixed_rows::<3>(0).norm());
        speed = speed.max(speed_after_small_perturbation(at(q), q, seed + i as u64));
    }
    ErrorRow {
        stiffness_cv: per_axis.iter().map(|v| cv(v)).sum::<f64>() / 3.0,
        coupling,
        failed_runs: failed,
        static_error_m: static_error,
        final_speed: speed,
    }
}
