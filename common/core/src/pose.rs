//! Task-space vectors: twists, wrenches and the pose error on SE(3).
//!
//! ```text
//! twist  = [v; ω]   v velocity of a reference point, ω angular velocity
//! wrench = [f; τ]   τ moment about the same reference point
//! power  = twistᵀ wrench          (same point, same frame)
//!
//! change of frame with a_from_b = (R, p), p = origin of b in a:
//!   ω_a = R ω_b,   v_a = R v_b + p × ω_a       (velocity of the point at a's origin)
//!   f_a = R f_b,   τ_a = R τ_b + p × f_a       (moment about a's origin)
//!
//! pose error  e = [p_d − p;  log(R_d Rᵀ)]     (rotation vector in the base frame)
//! ```
//! The rotation part is the log map of SO(3), never a difference of Euler
//! angles: for small errors it equals the angular displacement that takes R
//! to R_d, so e = x_d − x to first order for the Jacobian of this crate.

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, UnitQuaternion, Vector3, Vector6};

/// A twist [v; ω] (m/s, rad/s).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Twist {
    pub linear: Vector3<f64>,
    pub angular: Vector3<f64>,
}

/// A wrench [f; τ] (N, N·m).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wrench {
    pub force: Vector3<f64>,
    pub torque: Vector3<f64>,
}

impl Twist {
    pub fn new(linear: Vector3<f64>, angular: Vector3<f64>) -> Self {
        Self { linear, angular }
    }
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self::new(v.fixed_rows::<3>(0).into(), v.fixed_rows::<3>(3).into())
    }
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z,
        )
    }
    /// The same motion with the reference point moved by `r` (new point = old + r).
    pub fn shifted(&self, r: &Vector3<f64>) -> Self {
        Self::new(self.linear + self.angular.cross(r), self.angular)
    }
    /// Expressed in frame a, about a's origin (adjoint of `a_from_b`).
    pub fn transformed(&self, a_from_b: &IsometryMatrix3<f64>) -> Self {
        let w = a_from_b.rotation * self.angular;
        let v = a_from_b.rotation * self.linear + a_from_b.translation.vector.cross(&w);
        Self::new(v, w)
    }
    /// Rotated into another frame, keeping the reference point.
    pub fn rotated(&self, a_from_b: &Rotation3<f64>) -> Self {
        Self::new(a_from_b * self.linear, a_from_b * self.angular)
    }
    pub fn power(&self, w: &Wrench) -> f64 {
        self.linear.dot(&w.force) + self.angular.dot(&w.torque)
    }
    pub fn is_finite(&self) -> bool {
        self.linear
            .iter()
            .chain(self.angular.iter())
            .all(|x| x.is_finite())
    }
}

impl Wrench {
    pub fn new(force: Vector3<f64>, torque: Vector3<f64>) -> Self {
        Self { force, torque }
    }
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self::new(v.fixed_rows::<3>(0).into(), v.fixed_rows::<3>(3).into())
    }
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.force.x,
            self.force.y,
            self.force.z,
            self.torque.x,
            self.torque.y,
            self.torque.z,
        )
    }
    /// The same wrench with its moment taken about a point moved by `r`
    /// (new point = old + r): τ' = τ − r × f.
    pub fn shifted(&self, r: &Vector3<f64>) -> Self {
        Self::new(self.force, self.torque - r.cross(&self.force))
    }
    /// Expressed in frame a, moment about a's origin (dual adjoint of `a_from_b`).
    pub fn transformed(&self, a_from_b: &IsometryMatrix3<f64>) -> Self {
        let f = a_from_b.rotation * self.force;
        let t = a_from_b.rotation * self.torque + a_from_b.translation.vector.cross(&f);
        Self::new(f, t)
    }
    /// Rotated into another frame, keeping the reference point.
    pub fn rotated(&self, a_from_b: &Rotation3<f64>) -> Self {
        Self::new(a_from_b * self.force, a_from_b * self.torque)
    }
    pub fn is_finite(&self) -> bool {
        self.force
            .iter()
            .chain(self.torque.iter())
            .all(|x| x.is_finite())
    }
}

/// The log map of SO(3): the rotation vector θ·axis of `r`, robust near 0 and π.
pub fn rotation_log(r: &Matrix3<f64>) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let s = v.norm();
    if s < 1e-8 {
        // θ = 2 atan2(s, w) ≈ 2 s / w; scaled axis ≈ 2 v / w (1 − s²/(3w²)).
        v * (2.0 / w) * (1.0 - s * s / (3.0 * w * w))
    } else {
        v * (2.0 * s.atan2(w) / s)
    }
}

/// The angle θ ∈ [0, π] of R_a R_bᵀ (the rotation that takes b to a), from
/// its trace without forming the product: tr(R_a R_bᵀ) = Σ_ij (R_a)_ij (R_b)_ij
/// = 1 + 2 cos θ. The cosine is clamped to [−1, 1], so that round-off at 0
/// and at π gives 0 and π, not NaN (nalgebra's `Rotation3::angle` takes the
/// arc cosine unclamped: NaN, which no `>` bound catches, at a half turn).
pub fn rotation_angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    let (a, b) = (a.matrix().as_slice(), b.matrix().as_slice());
    let trace: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    ((trace - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}

/// The exp map of SO(3): rotation of angle |w| about w/|w|.
pub fn rotation_exp(w: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::new(*w)
}

/// Pose error e = [p_d − p; log(R_d Rᵀ)] in the base frame (report eq. 3.3:
/// e = x_m − x_s with x_m desired).
pub fn pose_error(desired: &IsometryMatrix3<f64>, actual: &IsometryMatrix3<f64>) -> Vector6<f64> {
    let dp = desired.translation.vector - actual.translation.vector;
    let rot = desired.rotation.matrix() * actual.rotation.matrix().transpose();
    let w = rotation_log(&rot);
    Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, Unit};

    fn iso(axis: [f64; 3], angle: f64, p: [f64; 3]) -> IsometryMatrix3<f64> {
        IsometryMatrix3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), angle),
        )
    }

    #[test]
    fn power_is_invariant_under_change_of_frame() {
        let a_from_b = iso([0.3, -1.0, 0.5], 1.1, [0.4, 0.2, -0.7]);
        let t = Twist::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(1.0, 0.5, -0.4));
        let w = Wrench::new(Vector3::new(5.0, -1.0, 2.0), Vector3::new(0.3, 0.1, -0.2));
        let p_b = t.power(&w);
        let p_a = t.transformed(&a_from_b).power(&w.transformed(&a_from_b));
        assert!((p_a - p_b).abs() < 1e-12);
        // Shifting both by the same point keeps the power too.
        let r = Vector3::new(0.2, -0.5, 0.9);
        assert!((t.shifted(&r).power(&w.shifted(&r)) - p_b).abs() < 1e-12);
    }

    #[test]
    fn twist_transform_matches_point_velocity() {
        // A body rotating about b's origin with ω; the point at a's origin moves with ω × (o_a − o_b).
        let a_from_b = iso([0.0, 0.0, 1.0], 0.5, [1.0, 2.0, 0.0]);
        let t_b = Twist::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 1.0));
        let t_a = t_b.transformed(&a_from_b);
        let o_b_in_a = a_from_b.translation.vector;
        let expected = t_a.angular.cross(&(-o_b_in_a));
        assert!((t_a.linear - expected).norm() < 1e-12);
    }

    #[test]
    fn log_inverts_exp_including_near_zero_and_pi() {
        for w in [
            Vector3::new(1e-12, -2e-12, 5e-13),
            Vector3::new(1e-6, 2e-7, -3e-6),
            Vector3::new(0.3, -0.8, 1.2),
            Vector3::new(0.0, 0.0, std::f64::consts::PI - 1e-9),
            Vector3::new(1.0, 1.0, 0.0).normalize() * (std::f64::consts::PI - 1e-6),
        ] {
            let r = rotation_exp(&w);
            let back = rotation_log(r.matrix());
            assert!(
                (back - w).norm() < 1e-9 * (1.0 + w.norm()),
                "{w:?} -> {back:?}"
            );
        }
    }

    /// The angle between two rotations against the norm of the log map
    /// (an independent path, through the quaternion), including rotations
    /// a hair from zero and from a half turn, where the trace rounds past
    /// ±1.
    #[test]
    fn rotation_angle_between_is_the_norm_of_the_log() {
        let b = iso([0.4, -0.2, 0.9], 2.1, [0.0; 3]).rotation;
        for (axis, angle) in [
            ([1.0, 0.0, 0.0], 0.0),
            ([0.3, 0.9, -0.1], 1e-9),
            ([0.3, 0.9, -0.1], 0.7),
            ([-1.0, 0.2, 0.5], 2.9),
            ([0.0, 0.0, 1.0], std::f64::consts::PI),
            ([1.0, 1.0, 1.0], std::f64::consts::PI - 1e-12),
        ] {
            let a = iso(axis, angle, [0.0; 3]).rotation * b;
            let got = rotation_angle_between(&a, &b);
            let log = rotation_log((a * b.inverse()).matrix()).norm();
            assert!(got.is_finite(), "{axis:?} {angle}: {got}");
            // acos of a cosine near ±1 loses half the digits: 1e-7 there.
            let tol = if (1e-3..=std::f64::consts::PI - 1e-3).contains(&angle) {
                1e-12
            } else {
                1e-7
            };
            assert!((got - angle).abs() < tol, "{axis:?} {angle}: {got}");
            assert!(
                (got - log).abs() < tol,
                "{axis:?} {angle}: {got} against the log's {log}"
            );
        }
        // An exact half turn about z: the trace is −1 to the last bit, or past it.
        let flip = Rotation3::from_matrix_unchecked(Matrix3::new(
            -1.0,
            0.0,
            0.0,
            0.0,
            -1.0,
            0.0,
            0.0,
            0.0,
            1.0 - 4.0 * f64::EPSILON,
        ));
        assert!(
            flip.angle().is_nan(),
            "nalgebra's angle at a half turn past round-off"
        );
        assert_eq!(
            rotation_angle_between(&flip, &Rotation3::identity()),
            std::f64::consts::PI
        );
    }

    #[test]
    fn pose_error_is_first_order_displacement() {
        let actual = iso([1.0, 2.0, -0.5], 0.9, [0.3, 0.1, 0.5]);
        let dx = Vector6::new(1e-4, -2e-4, 3e-4, 2e-4, 1e-4, -3e-4);
        let desired = IsometryMatrix3::from_parts(
            Translation3::from(actual.translation.vector + dx.fixed_rows::<3>(0)),
            rotation_exp(&dx.fixed_rows::<3>(3).into()) * actual.rotation,
        );
        let e = pose_error(&desired, &actual);
        assert!((e - dx).norm() < 1e-12);
    }
}
