//! Table 2's global-stability proxy: runs from far starts, each classified
//! by whether it stayed inside the report's domain.
//!
//! The report's "Global" is a statement about a domain: §2 and eq.
//! 5.17–5.19 exclude singular configurations (impedance, stiffness: J⁻¹
//! or J⁺ must exist along the motion), and the rotation error's
//! parametrisation is not defined at a half turn. A far run that failed
//! after passing σ_min(J) < [`DOMAIN_SIGMA_MIN`], or that started more
//! than [`DOMAIN_ROTATION`] from the target's orientation, left that
//! domain and says nothing against the claim; the other failures do.
//! Position-position also runs the report's law as printed for a fixed
//! target, q_D held at the configuration (joint PD with exact gravity
//! compensation: globally asymptotically stable by Takegaki–Arimoto),
//! beside the project's variant, whose q_D follows the target through the
//! inverse-kinematics term from wherever the arm starts.

use std::sync::Arc;

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use teleop_core::{
    jacobian::tip_jacobian, opspace::sigma_min_from_transpose, pose_error, Data, Model,
};

use super::rig;
use crate::config::{ControllerKind, RemoteConfig};
use crate::lockstep::fixed;

/// Control period of a large-perturbation run (s).
pub const FAR_PERIOD: f64 = 0.00025;

/// Length of a large-perturbation run (s).
pub const LARGE_WINDOW: f64 = 10.0;

/// σ_min(J) (m or rad per rad) below which the arm is at a singular
/// configuration for the report's analysis: the configurations themselves
/// are chosen at σ_min > 0.05 ([`super::spread_configurations`]).
pub const DOMAIN_SIGMA_MIN: f64 = 0.02;

/// A start rotated this far (rad) from the target is at the edge of the
/// rotation error's domain (the log map flips at π).
pub const DOMAIN_ROTATION: f64 = 0.9 * std::f64::consts::PI;

/// How a run from far ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FarOutcome {
    /// At the target (1 mm, 0.01 rad), at rest, for the last second.
    Converged,
    /// At rest away from the target, the smallest singular value of J there
    /// (a stall at a singular configuration has σ_min ≈ 0).
    Stalled { error_m: f64, sigma_min: f64 },
    /// Still moving at the end (the error and the fastest joint speed, rad/s).
    Moving {
        error_m: f64,
        error_rad: f64,
        speed: f64,
    },
    /// The simulator's speed guard stopped it (a joint past 100 rad/s) at
    /// `time`, σ_min(J) then: a divergence, or a pass near a singular
    /// configuration faster than the guard allows.
    SpeedGuard { time: f64, sigma_min: f64 },
}

/// A run from far: how it ended, the smallest σ_min(J) along it (sampled
/// every 10 ms and at the end), and the start's rotation from the target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FarRun {
    pub outcome: FarOutcome,
    pub sigma_min_along: f64,
    pub start_rotation: f64,
}

impl FarRun {
    /// The run passed a singular configuration or started near a half turn.
    pub fn left_domain(&self) -> bool {
        self.sigma_min_along < DOMAIN_SIGMA_MIN || self.start_rotation > DOMAIN_ROTATION
    }
}

/// Which law a far run of position-position runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointTarget {
    /// The project's: q_D follows the task target from the start (CLIK).
    FollowsTask,
    /// The report's for a fixed target: q_D is the configuration, held.
    Fixed,
}

/// The far runs of one law, counted: converged; failed after leaving the
/// report's domain; failed inside it, by how (stopped by the speed guard,
/// stalled at a singular configuration, other).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FarCounts {
    pub runs: usize,
    pub converged: usize,
    pub left_domain: usize,
    pub speed_guard: usize,
    pub singular_stalls: usize,
    pub other: usize,
}

impl FarCounts {
    pub fn add(&mut self, run: &FarRun) {
        self.runs += 1;
        match run.outcome {
            FarOutcome::Converged => self.converged += 1,
            _ if run.left_domain() => self.left_domain += 1,
            FarOutcome::SpeedGuard { .. } => self.speed_guard += 1,
            FarOutcome::Stalled { sigma_min, .. } if sigma_min < DOMAIN_SIGMA_MIN => {
                self.singular_stalls += 1
            }
            _ => self.other += 1,
        }
    }

    /// Converged runs over all runs.
    pub fn converged_fraction(&self) -> f64 {
        self.converged as f64 / self.runs.max(1) as f64
    }

    /// Runs that failed inside the report's domain: counter-evidence.
    pub fn failed_inside_domain(&self) -> usize {
        self.speed_guard + self.singular_stalls + self.other
    }
}

/// The perturbed start of far run `seed`: 0.5–1 rad on every joint
/// (random sign), kept inside the URDF's limits (reflected off the near one).
pub fn far_start(model: &Model, q: &DVector<f64>, seed: u64) -> DVector<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    DVector::from_fn(q.len(), |i, _| {
        let (lo, hi) =
            teleop_core::model::finite_range(&model.joints[i].limits, std::f64::consts::PI);
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let d = sign * rng.random_range(0.5..=1.0);
        let margin = 0.05f64.min(0.25 * (hi - lo));
        let x = if q[i] + d > hi - margin || q[i] + d < lo + margin {
            q[i] - d
        } else {
            q[i] + d
        };
        x.clamp(lo + margin, hi - margin)
    })
}

/// The rig of a far run: the law's basin, as the report's "Global" means
/// it (§4.7, §5: rigid bodies, ideal actuators, no joint limits), not the
/// hardware's. With the URDF's limits nearly every far start ends braked
/// by the simulator's speed guard (torque-saturated wrist joints pass 10×
/// their speed limit within 10 ms) or pressed against a joint stop,
/// whatever the law. So the arm here has no position, speed or torque
/// limits, the controller's safety limits are off, and the loop samples at
/// 4 kHz; a joint past 100 rad/s is a divergence.
pub fn ideal_rig(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> crate::lockstep::SlaveRig {
    let mut cfg = cfg.clone();
    let s = &mut cfg.safety;
    s.workspace_min = [-1e3; 3];
    s.workspace_max = [1e3; 3];
    s.max_target_distance = 1e3;
    s.max_target_angle = 4.0;
    s.max_reference_speed = 1e3;
    s.max_reference_angular_speed = 1e3;
    s.joint_velocity_scale = 1e3;
    cfg.controller.period = FAR_PERIOD;
    let mut ideal = (**model).clone();
    for j in &mut ideal.joints {
        j.limits = teleop_core::model::JointLimits {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: f64::INFINITY,
            effort: f64::INFINITY,
        };
    }
    rig(&Arc::new(ideal), &cfg, kind, q)
}

/// A run from [`far_start`], reference fixed at the configuration's tool
/// pose, over [`LARGE_WINDOW`]: converged when the tool is within 1 mm /
/// 0.01 rad and at rest (q̇ < 0.05 rad/s) for the last second.
pub fn converges_from_far(
    model: &Arc<Model>,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
    seed: u64,
    target: JointTarget,
) -> FarRun {
    let mut r = ideal_rig(model, cfg, kind, q);
    let goal = r.arm.tool_pose();
    let start = far_start(model, q, seed);
    r.arm.reset(&start, &DVector::zeros(q.len()));
    if target == JointTarget::Fixed {
        r.controller.hold_joint_target(q);
    }
    let start_rotation = pose_error(&goal, &r.arm.tool_pose())
        .fixed_rows::<3>(3)
        .norm();
    let mut data = Data::new(model);
    let mut sigma = |q: &DVector<f64>| {
        tip_jacobian(model, &mut data, q);
        sigma_min_from_transpose(&data.jacobian.transpose())
    };
    let mut sigma_min_along = sigma(&start);
    let steps = (LARGE_WINDOW / r.period).round() as usize;
    let every = (0.01 / r.period).round().max(1.0) as usize;
    let mut inside_since = None;
    let run = |outcome, sigma_min_along| FarRun {
        outcome,
        sigma_min_along,
        start_rotation,
    };
    for k in 0..steps {
        r.tick(Some(&fixed(goal)));
        if let Some(f) = teleop_core::arm_io::ArmIo::failure(&r.arm) {
            tracing::debug!("far run failed: {f}");
            let s = sigma(&r.arm.state.q);
            let outcome = FarOutcome::SpeedGuard {
                time: r.arm.time,
                sigma_min: s,
            };
            return run(outcome, sigma_min_along.min(s));
        }
        if k % every == 0 {
            sigma_min_along = sigma_min_along.min(sigma(&r.arm.state.q));
        }
        let e = pose_error(&goal, &r.arm.tool_pose());
        let inside = e.fixed_rows::<3>(0).norm() <= 1e-3
            && e.fixed_rows::<3>(3).norm() <= 1e-2
            && r.arm.state.qd.amax() < 0.05;
        inside_since = match (inside, inside_since) {
            (true, None) => Some(k),
            (true, s) => s,
            (false, _) => None,
        };
    }
    let s = sigma(&r.arm.state.q);
    sigma_min_along = sigma_min_along.min(s);
    if inside_since.is_some_and(|k| (steps - k) as f64 * r.period >= 1.0) {
        return run(FarOutcome::Converged, sigma_min_along);
    }
    let e = pose_error(&goal, &r.arm.tool_pose());
    let outcome = if r.arm.state.qd.amax() >= 0.05 {
        FarOutcome::Moving {
            error_m: e.fixed_rows::<3>(0).norm(),
            error_rad: e.fixed_rows::<3>(3).norm(),
            speed: r.arm.state.qd.amax(),
        }
    } else {
        FarOutcome::Stalled {
            error_m: e.fixed_rows::<3>(0).norm(),
            sigma_min: s,
        }
    };
    run(outcome, sigma_min_along)
}
