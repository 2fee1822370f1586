//! What the slave refuses and what it holds to, whatever the law: the
//! checks on each reference, the joint-limit hold, and the tick without a
//! valid state.

use nalgebra::{DVector, IsometryMatrix3};
use teleop_core::Model;

use super::{Fault, SlaveController, SlaveReference};

/// How far beyond its follow radius a target may lie (m): the operator's
/// boundary puts targets on that sphere, to within round-off and a tick's step.
pub const FOLLOW_TOLERANCE: f64 = 0.01;

/// How near a joint limit the limit hold acts (rad or m; at most a tenth of
/// the joint's range): [`SlaveController::hold_limits`]. The margin the
/// follow sphere keeps from the limits ([`teleop_core::reach`]), so the
/// hold begins where the sphere ends.
pub const LIMIT_ZONE: f64 = teleop_core::reach::LIMIT_MARGIN;

/// How far a command's send time may run ahead of its arrival's progress
/// (s): the stream filter's future bound (`StreamFilter::max_future`).
pub const REFERENCE_TIME_SLACK: f64 = 0.02;

impl SlaveController {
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
    pub(super) fn hold_limits(&mut self, model: &Model, q: &DVector<f64>, qd: &DVector<f64>) {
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

    pub(super) fn check_reference(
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
}
