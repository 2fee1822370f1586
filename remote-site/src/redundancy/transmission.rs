//! Mechanical advantage and velocity ratio (report eq. 2.20–2.21) [Chiu 1988].
//!
//! ```text
//! MMA:  U_m = ½ ‖Jᵀ u_m‖² = ½ α⁻²        Γ₀,i = −k (Jᵀu_m)ᵀ (∂J/∂q_i)ᵀ u_m      (2.20)
//! MVR:  z = (J Jᵀ)⁻¹ u_v,  U_v = ½ u_vᵀ (J Jᵀ)⁻¹ u_v = ½ β⁻²
//!       Γ₀,i = +k (Jᵀz)ᵀ (∂J/∂q_i)ᵀ z   = −k ∂U_v/∂q_i                          (2.21)
//! ```
//! Descending U_m raises the force transmission ratio α along u_m; descending
//! U_v raises the velocity ratio β along u_v. The report's weighting matrices
//! are taken as identity (J_m = J_v = J). ∂J/∂q_i is analytic
//! (teleop_core::jacobian_derivative), summed in closed form.

use nalgebra::{DVector, Matrix6xX, Vector3, Vector6};
use teleop_core::spatial::Motion;
use wide::f64x2;

/// A 3-vector in two lanes: lane 0 for the mechanical advantage's v, lane 1
/// for the velocity ratio's, so one pass over the joints serves both.
#[derive(Clone, Copy)]
struct Lanes3([f64x2; 3]);

impl Lanes3 {
    const ZERO: Self = Self([f64x2::ZERO; 3]);

    /// The same vector in both lanes.
    fn splat(v: &Vector3<f64>) -> Self {
        Self([0, 1, 2].map(|k| f64x2::splat(v[k])))
    }

    fn cross(self, o: Self) -> Self {
        let ([ax, ay, az], [bx, by, bz]) = (self.0, o.0);
        Self([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])
    }

    fn dot(self, o: Self) -> f64x2 {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }

    fn add(self, o: Self) -> Self {
        Self([0, 1, 2].map(|k| self.0[k] + o.0[k]))
    }

    fn scale(self, w: f64x2) -> Self {
        Self(self.0.map(|x| x * w))
    }
}

/// out_i += Σ_lanes scale · Σ_k (Jᵀv)_k ((∂J/∂q_i)ᵀ v)_k: the gradient term
/// both objectives share, for two v at once (one a lane), in O(n). Column k of
/// ∂J/∂q_i (jacobian_derivative) is (z_k × dp_i, 0) plus, for k > i,
/// (c + c_ω × p, c_ω) with c = S_i × S_k; both are linear in S_k, so with
/// w = Jᵀv (v = (v_l, v_a)) the sum over k needs only Z = Σ_k w_k z_k and the
/// suffix sums Ω_i = Σ_{k>i} w_k ω_k, V_i = Σ_{k>i} w_k v_k:
/// ```text
/// g_i = dp_i · (v_l × Z) + (ω_i × V_i + v_i × Ω_i) · v_l + (ω_i × Ω_i) · (p × v_l + v_a)
/// ```
/// (S_i = (ω_i, v_i), dp_i the linear part of column i of J; the last term
/// is ((ω_i × Ω_i) × p) · v_l + (ω_i × Ω_i) · v_a as a triple product.)
/// Summing the n columns of each ∂J/∂q_i instead was a sixth of the remote
/// tick; the two objectives one after the other, a tenth. One pass from the
/// tip forms w and the suffix sums; Ω_0 plus w_0 ω_0 is Z, and the
/// dp_i · (v_l × Z) terms follow. Returns |Jᵀv|² for each lane.
fn add_quadratic_gradients(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    v: [&Vector6<f64>; 2],
    scale: [f64; 2],
    out: &mut DVector<f64>,
) -> [f64; 2] {
    let n = jacobian.ncols();
    let out = &mut out.as_mut_slice()[..n];
    let columns = jacobian.as_slice();
    let v6: [f64x2; 6] = std::array::from_fn(|k| f64x2::new([v[0][k], v[1][k]]));
    let v_lin = Lanes3([v6[0], v6[1], v6[2]]);
    let v_ang = Lanes3([v6[3], v6[4], v6[5]]);
    let a = Lanes3::splat(p).cross(v_lin).add(v_ang); // p × v_l + v_a
    let scale = f64x2::new(scale);
    let (mut omega, mut vel) = (Lanes3::ZERO, Lanes3::ZERO);
    let mut norm2 = f64x2::ZERO;
    for i in (0..n).rev() {
        let s = &motion_subspace[i];
        let (s_ang, s_lin) = (Lanes3::splat(&s.angular), Lanes3::splat(&s.linear));
        let c_ang = s_ang.cross(omega);
        let c_lin = s_ang.cross(vel).add(s_lin.cross(omega));
        out[i] += (scale * (c_lin.dot(v_lin) + c_ang.dot(a))).reduce_add();
        let column = &columns[6 * i..6 * i + 6];
        let w = (0..6).fold(f64x2::ZERO, |w, k| w + v6[k] * column[k]); // (Jᵀv)_i
        norm2 += w * w;
        omega = omega.add(s_ang.scale(w));
        vel = vel.add(s_lin.scale(w));
    }
    let vl_cross_z = v_lin.cross(omega); // Z = Σ_k w_k ω_k
    for (i, o) in out.iter_mut().enumerate() {
        let dp = Lanes3([0, 1, 2].map(|k| f64x2::splat(columns[6 * i + k])));
        *o += (scale * dp.dot(vl_cross_z)).reduce_add();
    }
    norm2.to_array()
}

/// Adds the MMA torque (`mechanical_advantage`: u_m and the gain k) and the
/// MVR torque (`velocity_ratio`: u_v and k) to `out` in one pass; returns
/// α = (u_mᵀ J Jᵀ u_m)^(−1/2) and β = (u_vᵀ (J Jᵀ)⁻¹ u_v)^(−1/2) (0 if J Jᵀ
/// is singular), each NaN where its objective is None.
pub fn add_transmission(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    mechanical_advantage: Option<(&Vector6<f64>, f64)>,
    velocity_ratio: Option<(&Vector6<f64>, f64)>,
    out: &mut DVector<f64>,
) -> (f64, f64) {
    let zero = Vector6::zeros();
    let (u_m, k_m) = mechanical_advantage.unwrap_or((&zero, 0.0));
    let (z, k_v, beta) = match velocity_ratio {
        None => (zero, 0.0, f64::NAN),
        Some((u, k)) => {
            match teleop_core::manipulability::velocity_ratio_with_direction(jacobian, u) {
                Some((z, beta)) => (z, k, beta),
                None => (zero, 0.0, 0.0),
            }
        }
    };
    if mechanical_advantage.is_none() && k_v == 0.0 {
        return (f64::NAN, beta);
    }
    // MMA: −k (Jᵀu_m)ᵀ (∂J/∂q_i)ᵀ u_m (2.20); MVR: +k (Jᵀz)ᵀ (∂J/∂q_i)ᵀ z (2.21)
    let [s, _] = add_quadratic_gradients(motion_subspace, jacobian, p, [u_m, &z], [-k_m, k_v], out);
    let alpha = match mechanical_advantage {
        None => f64::NAN,
        Some(_) if s > 0.0 => 1.0 / s.sqrt(),
        Some(_) => f64::INFINITY,
    };
    (alpha, beta)
}
