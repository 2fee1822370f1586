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

use super::{cv, Plant, SlaveRig};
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
    /// (rad/s), and whether every configuration was at rest (< 0.05 rad/s)
    /// there: the local stability the error leaves.
    pub final_speed: f64,
    pub rests: bool,
}

/// The tool's rest pose after `settle` s holding its start pose as target,
/// and the rig there.
fn settled<A: Plant>(r: &mut SlaveRig<A>, settle: f64) -> nalgebra::IsometryMatrix3<f64> {
    let target = r.arm.tool_pose();
    r.run(settle, |_| Some(fixed(target)));
    r.arm.tool_pose()
}

/// Stiffness along `axis` from the rest the error leaves: the rig settles
/// 1 s, then a 5 N probe for 2 s; 5 N over the displacement from the rest.
/// NaN when the simulation failed (a joint past its speed guard).
pub fn stiffness_from_rest<A: Plant>(mut r: SlaveRig<A>, axis: usize) -> f64 {
    let target = r.arm.tool_pose();
    let rest = settled(&mut r, 1.0);
    let mut f = Vector3::zeros();
    f[axis] = 5.0;
    r.arm
        .set_probe(teleop_core::Wrench::new(f, Vector3::zeros()));
    r.run(2.0, |_| Some(fixed(target)));
    if r.arm.failure().is_some() {
        return f64::NAN;
    }
    5.0 / (r.arm.tool_pose().translation.vector - rest.translation.vector)[axis]
}

/// [`super::coupling_on`] from the rest the error leaves: settled 1 s, the
/// step commanded from the target, the motion measured from the rest (NaN
/// when the simulation failed).
pub fn coupling_from_rest<A: Plant>(mut r: SlaveRig<A>, step: usize) -> f64 {
    let target = r.arm.tool_pose();
    let rest = settled(&mut r, 1.0);
    let (amount, goal) = super::step_target(&target, step);
    let trace = r.run(1.0, |_| Some(fixed(goal)));
    if r.arm.failure().is_some() {
        return f64::NAN;
    }
    let offset = if step < 3 { 0 } else { 3 };
    let mut peak: f64 = 0.0;
    for s in &trace {
        let d = pose_error(&s.tool_pose, &rest);
        let cross: f64 = (0..3)
            .filter(|k| offset + k != step)
            .map(|k| d[offset + k].powi(2))
            .sum();
        peak = peak.max(cross.sqrt());
    }
    peak / amount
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
            match stiffness_from_rest(at(q), axis) {
                k if k.is_nan() => failed += 1,
                k => values.push(k),
            }
        }
        for step in 0..6 {
            match coupling_from_rest(at(q), step) {
                c if c.is_nan() => failed += 1,
                c => coupling = coupling.max(c),
            }
        }
        let mut r = at(q);
        let target = r.arm.tool_pose();
        let rest = settled(&mut r, 2.0);
        if r.arm.failure().is_some() {
            failed += 1;
            continue;
        }
        static_error = static_error.max(pose_error(&target, &rest).fixed_rows::<3>(0).norm());
        speed = speed.max(super::speed_after_small_perturbation(
            at(q),
            q,
            seed + i as u64,
        ));
    }
    ErrorRow {
        stiffness_cv: per_axis.iter().map(|v| cv(v)).sum::<f64>() / 3.0,
        coupling,
        failed_runs: failed,
        static_error_m: static_error,
        final_speed: speed,
        rests: speed < 0.05,
    }
}
