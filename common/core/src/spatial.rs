//! Spatial algebra used inside the rigid-body algorithms [Featherstone 2008, ch. 2].
//!
//! All spatial quantities inside the algorithms are expressed in the **base
//! frame, about the base origin** ("world coordinates"). With every body's
//! motion and inertia in one frame, no coordinate transform is needed between
//! a body and its parent: sums of velocities, forces and inertias are plain
//! sums (Featherstone 2008, §5.1 and §7.3 discuss the base-coordinate variants).
//!
//! ```text
//! motion  m = (ω, v_O)   ω angular velocity, v_O velocity of the body point
//!                        that is momentarily at the base origin
//! force   f = (n_O, f)   n_O moment about the base origin, f linear force
//! m ×  m'  = (ω × ω',  ω × v' + v × ω')                         (2.31)
//! m ×* f   = (ω × n + v × f,  ω × f)                            (2.32)
//! I m      = (I_O ω + h × v,  m v − h × ω)  h = m c, I_O about O (2.63)
//! ```
//!
//! Note the internal order (angular, linear) of Featherstone's algorithms.
//! Public task-space vectors (Jacobian rows, [`Twist`](crate::Twist),
//! [`Wrench`](crate::Wrench)) use the project's order (linear, angular).

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// A spatial motion vector (angular, linear) at the base origin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub angular: Vector3<f64>,
    pub linear: Vector3<f64>,
}

/// A spatial force vector (moment about the base origin, linear force).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    pub angular: Vector3<f64>,
    pub linear: Vector3<f64>,
}

impl Motion {
    pub const ZERO: Motion = Motion {
        angular: Vector3::new(0.0, 0.0, 0.0),
        linear: Vector3::new(0.0, 0.0, 0.0),
    };

    #[inline]
    pub fn new(angular: Vector3<f64>, linear: Vector3<f64>) -> Self {
        Self { angular, linear }
    }

    /// Motion cross product `self × other` (Featherstone eq. 2.31).
    #[inline]
    pub fn cross_motion(&self, other: &Motion) -> Motion {
        Motion {
            angular: self.angular.cross(&other.angular),
            linear: self.angular.cross(&other.linear) + self.linear.cross(&other.angular),
        }
    }

    /// Force cross product `self ×* f` (Featherstone eq. 2.32).
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            angular: self.angular.cross(&f.angular) + self.linear.cross(&f.linear),
            linear: self.angular.cross(&f.linear),
        }
    }

    /// Power `self · f`.
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.angular.dot(&f.angular) + self.linear.dot(&f.linear)
    }

    #[inline]
    pub fn scaled(&self, s: f64) -> Motion {
        Motion {
            angular: self.angular * s,
            linear: self.linear * s,
        }
    }

    #[inline]
    pub fn add(&self, o: &Motion) -> Motion {
        Motion {
            angular: self.angular + o.angular,
            linear: self.linear + o.linear,
        }
    }

    /// As a 6-vector (angular, linear).
    #[inline]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.angular.x,
            self.angular.y,
            self.angular.z,
            self.linear.x,
            self.linear.y,
            self.linear.z,
        )
    }

    #[inline]
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self {
            angular: Vector3::new(v[0], v[1], v[2]),
            linear: Vector3::new(v[3], v[4], v[5]),
        }
    }

    /// From a 6-vector in task order (linear, angular), as `Twist` and the
    /// controllers' ẋ and a* are.
    #[inline]
    pub fn from_task_vector(v: &Vector6<f64>) -> Self {
        let t = crate::pose::Twist::from_vector(v);
        Self::new(t.angular, t.linear)
    }

    /// The classical linear velocity (or acceleration-free velocity) of the
    /// body point at `p`: `v_O + ω × p`.
    #[inline]
    pub fn velocity_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.linear + self.angular.cross(p)
    }
}

impl Force {
    pub const ZERO: Force = Force {
        angular: Vector3::new(0.0, 0.0, 0.0),
        linear: Vector3::new(0.0, 0.0, 0.0),
    };

    #[inline]
    pub fn add(&self, o: &Force) -> Force {
        Force {
            angular: self.angular + o.angular,
            linear: self.linear + o.linear,
        }
    }

    #[inline]
    pub fn add_assign(&mut self, o: &Force) {
        self.angular += o.angular;
        self.linear += o.linear;
    }

    #[inline]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.angular.x,
            self.angular.y,
            self.angular.z,
            self.linear.x,
            self.linear.y,
            self.linear.z,
        )
    }

    #[inline]
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self {
            angular: Vector3::new(v[0], v[1], v[2]),
            linear: Vector3::new(v[3], v[4], v[5]),
        }
    }

    /// As a 6-vector in task order (force, moment), as `Wrench` is.
    #[inline]
    pub fn to_task_vector(&self) -> Vector6<f64> {
        crate::pose::Wrench::new(self.linear, self.angular).to_vector()
    }
}

/// Rigid-body inertia in parametric form about a frame's origin:
/// mass m, first moment h = m c, rotational inertia I_O about the origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    pub mass: f64,
    /// First mass moment h = m c (kg·m).
    pub first_moment: Vector3<f64>,
    /// Rotational inertia about the frame origin (kg·m²).
    pub rotational: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::ZERO
    }
}

impl Inertia {
    pub const ZERO: Inertia = Inertia {
        mass: 0.0,
        first_moment: Vector3::new(0.0, 0.0, 0.0),
        rotational: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// From mass, centre of mass `com` and rotational inertia about the
    /// centre of mass, all in the same frame (parallel-axis theorem).
    pub fn from_com(mass: f64, com: &Vector3<f64>, inertia_about_com: &Matrix3<f64>) -> Self {
        Self {
            mass,
            first_moment: com * mass,
            rotational: inertia_about_com + parallel_axis(mass, com),
        }
    }

    /// Centre of mass (zero for a massless body).
    pub fn com(&self) -> Vector3<f64> {
        if self.mass > 0.0 {
            self.first_moment / self.mass
        } else {
            Vector3::zeros()
        }
    }

    /// Rotational inertia about the centre of mass.
    pub fn rotational_about_com(&self) -> Matrix3<f64> {
        self.rotational - parallel_axis(self.mass, &self.com())
    }

    /// This inertia, given in frame b, expressed in frame a, where
    /// `rotation`/`translation` are the parts of `a_from_b`.
    #[inline]
    pub fn transformed(&self, rotation: &Matrix3<f64>, translation: &Vector3<f64>) -> Inertia {
        // I_c in a = R I_c,b Rᵀ; then shift from the com to a's origin.
        let com_b = self.com();
        let i_com = rotation * self.rotational_about_com() * rotation.transpose();
        let com_a = rotation * com_b + translation;
        Inertia::from_com(self.mass, &com_a, &i_com)
    }

    #[inline]
    pub fn add_assign(&mut self, o: &Inertia) {
        self.mass += o.mass;
        self.first_moment += o.first_moment;
        self.rotational += o.rotational;
    }

    /// Spatial momentum `I m` (Featherstone eq. 2.63).
    #[inline]
    pub fn mul_motion(&self, m: &Motion) -> Force {
        let h = &self.first_moment;
        Force {
            angular: self.rotational * m.angular + h.cross(&m.linear),
            linear: m.linear * self.mass - h.cross(&m.angular),
        }
    }

    /// The 6×6 matrix in (angular, linear) order.
    pub fn to_matrix(&self) -> Matrix6<f64> {
        let hx = skew(&self.first_moment);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotational);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&hx);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-hx));
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * self.mass));
        out
    }
}

/// m (|c|² I − c cᵀ): the inertia of a point mass m at c about the origin.
#[inline]
pub fn parallel_axis(mass: f64, c: &Vector3<f64>) -> Matrix3<f64> {
    let cc = c.dot(c);
    Matrix3::new(
        cc - c.x * c.x,
        -c.x * c.y,
        -c.x * c.z,
        -c.y * c.x,
        cc - c.y * c.y,
        -c.y * c.z,
        -c.z * c.x,
        -c.z * c.y,
        cc - c.z * c.z,
    ) * mass
}

/// The cross-product matrix [v]× with [v]× w = v × w.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The 6×6 matrix of `m ×*` in (angular, linear) order.
pub fn cross_force_matrix(m: &Motion) -> Matrix6<f64> {
    let w = skew(&m.angular);
    let v = skew(&m.linear);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&w);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&v);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&w);
    out
}

/// The 6×6 matrix of `m ×` (motion cross product) in (angular, linear) order.
pub fn cross_motion_matrix(m: &Motion) -> Matrix6<f64> {
    let w = skew(&m.angular);
    let v = skew(&m.linear);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&w);
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&v);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&w);
    out
}

/// The 6×6 matrix of `v ↦ v ×* f` ("f ×̄*"), skew-symmetric.
pub fn force_cross_bar_matrix(f: &Force) -> Matrix6<f64> {
    let n = skew(&f.angular);
    let l = skew(&f.linear);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-n));
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-l));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-l));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(a: [f64; 6]) -> Motion {
        Motion::from_vector(&Vector6::from_row_slice(&a))
    }

    #[test]
    fn inertia_matrix_matches_parametric_product() {
        let inertia = Inertia::from_com(
            2.0,
            &Vector3::new(0.1, -0.2, 0.3),
            &Matrix3::new(0.1, 0.01, 0.0, 0.01, 0.2, 0.02, 0.0, 0.02, 0.15),
        );
        let m = motion([0.3, -1.0, 2.0, 0.5, 0.1, -0.7]);
        let by_matrix = inertia.to_matrix() * m.to_vector();
        let by_param = inertia.mul_motion(&m).to_vector();
        assert!((by_matrix - by_param).norm() < 1e-14);
    }

    #[test]
    fn cross_matrices_match_products() {
        let m = motion([0.3, -1.0, 2.0, 0.5, 0.1, -0.7]);
        let n = motion([-0.2, 0.4, 0.9, -1.5, 0.3, 0.2]);
        let f = Force::from_vector(&Vector6::new(1.0, 2.0, -3.0, 0.5, -0.5, 4.0));
        assert!(
            (cross_motion_matrix(&m) * n.to_vector() - m.cross_motion(&n).to_vector()).norm()
                < 1e-14
        );
        assert!(
            (cross_force_matrix(&m) * f.to_vector() - m.cross_force(&f).to_vector()).norm() < 1e-14
        );
        let bar = force_cross_bar_matrix(&f);
        assert!((bar * m.to_vector() - m.cross_force(&f).to_vector()).norm() < 1e-14);
        assert!((bar + bar.transpose()).norm() < 1e-14);
        // Duality: (m×)ᵀ = −(m×*).
        assert!((cross_motion_matrix(&m).transpose() + cross_force_matrix(&m)).norm() < 1e-14);
    }

    #[test]
    fn transformed_inertia_keeps_kinetic_energy() {
        use nalgebra::{Rotation3, Unit};
        let body = Inertia::from_com(
            1.5,
            &Vector3::new(0.05, 0.02, -0.1),
            &Matrix3::new(0.02, 0.001, 0.0, 0.001, 0.03, 0.002, 0.0, 0.002, 0.025),
        );
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, 2.0, 3.0)), 0.7);
        let p = Vector3::new(0.4, -0.3, 1.2);
        let world = body.transformed(r.matrix(), &p);
        // A body twist in body coordinates and the same twist in world coordinates.
        let w_b = Vector3::new(0.3, -0.2, 0.5);
        let v_b = Vector3::new(0.1, 0.4, -0.3);
        let w_a = r * w_b;
        let v_a = r * v_b - w_a.cross(&p); // velocity of the point at a's origin
        let mb = Motion::new(w_b, v_b);
        let ma = Motion::new(w_a, v_a);
        let e_b = mb.dot(&body.mul_motion(&mb));
        let e_a = ma.dot(&world.mul_motion(&ma));
        assert!((e_a - e_b).abs() < 1e-13, "{e_a} vs {e_b}");
    }
}
