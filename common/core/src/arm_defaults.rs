//! What a site can choose from the arm itself when its configuration leaves
//! it open: a start configuration, the elbow link, the workspace (shoulder
//! and reach), the apparent inertia at the tool, and task-space gains that
//! give the closed loop a chosen bandwidth and damping ratio within the
//! joints' torque limits.
//!
//! ```text
//! start:   q* = argmax  ln w(q) + Σ_i ln d_i(q)        w = √det(J_L J_Lᵀ), J_L = diag(1,1,1,L,L,L) J
//!          over lower_i + m_i ≤ q_i ≤ upper_i − m_i     d_i = distance to the nearer limit / half range
//!          with penalties for the tip below the base or beyond 0.6 of the reach from the shoulder
//! elbow:   the chain body whose origin is farthest from the base–tip line at q*
//! Λ_v = (J_v M⁻¹ J_vᵀ)⁻¹,  Λ_ω = (J_ω M⁻¹ J_ωᵀ)⁻¹   apparent mass and rotational inertia at the tool
//! gains:   M_d = c λ_max(Λ),  K = s M_d ω²,  D = 2ζ √(K M_d)
//!          s ≤ 1 the largest scale with |g_i| + K_t e_t max_k|J_v,ki| + K_r e_r max_k|J_ω,ki| ≤ f τ_max,i
//! ```
//! L is the arm's reach (so that rotation rows weigh like the tip's
//! translation). Everything here is deterministic: the start search uses a
//! fixed seed.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::{rngs::StdRng, Rng, SeedableRng};

use crate::crba::crba;
use crate::jacobian::tip_jacobian;
use crate::kinematics::{forward_kinematics, frame_pose};
use crate::model::finite_range;
use crate::rnea::gravity_torque;
use crate::{Data, Model};

/// Where the arm works: the shoulder (origin of the second joint, or of the
/// first on a one-joint arm) and the reach, the length of the chain from
/// the shoulder to the tip (an upper bound of the distance the tip can be
/// from the shoulder), both at the given configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// Base frame (m).
    pub shoulder: Vector3<f64>,
    /// m.
    pub reach: f64,
}

/// The workspace at `q`.
pub fn workspace(model: &Model, data: &mut Data, q: &DVector<f64>) -> Workspace {
    forward_kinematics(model, data, q);
    let n = model.nv();
    let first = usize::from(n > 1);
    let origin = |b: usize| data.base_from_body[b].translation.vector;
    let shoulder = origin(first);
    let mut reach = 0.0;
    for b in first..n - 1 {
        reach += (origin(b + 1) - origin(b)).norm();
    }
    reach += (data.base_from_tip.translation.vector - origin(n - 1)).norm();
    Workspace { shoulder, reach }
}

/// A start configuration and how good it is.
#[derive(Clone, Debug, PartialEq)]
pub struct StartChoice {
    pub q: DVector<f64>,
    /// w of the reach-scaled Jacobian (m³ for six rows).
    pub manipulability: f64,
    /// Smallest distance of a joint to one of its limits (rad or m).
    pub limit_margin: f64,
    /// The joint that has that margin.
    pub tightest_joint: usize,
}

/// How far inside its limits a start keeps each joint: a quarter of the
/// range, at most 0.35 rad (beyond the joint-limit potential's 0.3 rad).
pub fn start_margin(lower: f64, upper: f64) -> f64 {
    (0.25 * (upper - lower)).min(0.35)
}

/// The objective of the start search (higher is better); −∞ outside the margins.
fn start_objective(model: &Model, data: &mut Data, q: &DVector<f64>, length: f64) -> f64 {
    let n = model.nv();
    let mut limits = 0.0;
    for (i, j) in model.joints.iter().enumerate() {
        let (lo, hi) = finite_range(&j.limits, std::f64::consts::PI);
        let m = start_margin(lo, hi);
        if q[i] < lo + m || q[i] > hi - m {
            return f64::NEG_INFINITY;
        }
        let half = 0.5 * (hi - lo);
        limits += ((q[i] - lo).min(hi - q[i]) / half).ln();
    }
    let j = crate::reach::scaled_jacobian(model, data, q, length);
    // The Gram matrix of the smaller side: J Jᵀ (6×6) when n ≥ 6, else Jᵀ J.
    let det = if n >= 6 {
        (&j * j.transpose()).determinant()
    } else {
        (j.transpose() * &j).determinant()
    };
    if det.is_nan() || det <= 0.0 {
        return f64::NEG_INFINITY;
    }
    // The tip above the base, not tucked under it (a table or the floor),
    // and not stretched towards the edge of the workspace.
    let tip = data.base_from_tip.translation.vector;
    let below = (-tip.z).max(0.0) / length;
    let shoulder = data.base_from_body[usize::from(n > 1)].translation.vector;
    let out = ((tip - shoulder).norm() / length - MAX_START_EXTENSION).max(0.0);
    0.5 * det.ln() + 0.5 * limits - 20.0 * (below * below + out * out)
}

/// How far out a start may put the tip, as a fraction of the reach.
pub const MAX_START_EXTENSION: f64 = 0.6;

/// A well-conditioned start inside the joint limits with margin
/// ([`start_margin`]): projected coordinate ascent of [`start_objective`]
/// from the middle of the ranges and from seeded random configurations.
pub fn start_configuration(model: &Model) -> StartChoice {
    let n = model.nv();
    let mut data = Data::new(model);
    let length = workspace(model, &mut data, &model.neutral_configuration())
        .reach
        .max(0.1);
    let bounds: Vec<(f64, f64)> = model
        .joints
        .iter()
        .map(|j| {
            let (lo, hi) = finite_range(&j.limits, std::f64::consts::PI);
            let m = start_margin(lo, hi);
            (lo + m, hi - m)
        })
        .collect();
    let mut rng = StdRng::seed_from_u64(0);
    let mut starts = vec![DVector::from_fn(n, |i, _| {
        0.5 * (bounds[i].0 + bounds[i].1)
    })];
    for _ in 0..5 {
        starts.push(DVector::from_fn(n, |i, _| {
            rng.random_range(bounds[i].0..=bounds[i].1)
        }));
    }
    let mut best: Option<(f64, DVector<f64>)> = None;
    for mut q in starts {
        let mut f = start_objective(model, &mut data, &q, length);
        let mut step = 0.2;
        while step > 2e-3 {
            let mut improved = false;
            for i in 0..n {
                for dir in [1.0, -1.0] {
                    let old = q[i];
                    q[i] = (old + dir * step).clamp(bounds[i].0, bounds[i].1);
                    let g = start_objective(model, &mut data, &q, length);
                    if g > f + 1e-12 {
                        f = g;
                        improved = true;
                    } else {
                        q[i] = old;
                    }
                }
            }
            if !improved {
                step *= 0.5;
            }
        }
        if f.is_finite() && best.as_ref().is_none_or(|(b, _)| f > *b) {
            best = Some((f, q));
        }
    }
    let q = best
        .map(|(_, q)| q)
        .unwrap_or_else(|| model.neutral_configuration());
    let (mut margin, mut tightest) = (f64::INFINITY, 0);
    for (i, j) in model.joints.iter().enumerate() {
        let d = (q[i] - j.limits.lower).min(j.limits.upper - q[i]);
        if d < margin {
            margin = d;
            tightest = i;
        }
    }
    tip_jacobian(model, &mut data, &q);
    let manipulability = crate::manipulability::yoshikawa(&data.jacobian);
    StartChoice {
        q,
        manipulability,
        limit_margin: margin,
        tightest_joint: tightest,
    }
}

/// The start a site runs with: `configured` (a configuration's `arm.start`,
/// one entry per joint within its limits) with None, or, when it is empty,
/// [`start_configuration`] with why it was chosen.
pub fn start_or_chosen(
    model: &Model,
    configured: &[f64],
) -> Result<(DVector<f64>, Option<String>), crate::Invalid> {
    let n = model.nv();
    if configured.is_empty() {
        let s = start_configuration(model);
        let why = format!(
            "manipulability {:.3}, {:.2} from the nearest limit ({})",
            s.manipulability, s.limit_margin, model.joints[s.tightest_joint].name
        );
        return Ok((s.q, Some(why)));
    }
    if configured.len() != n {
        return Err(crate::Invalid::new(
            "arm.start",
            format!("{} entries", configured.len()),
            format!("one per joint: `{}` has {n}", model.name),
        ));
    }
    for (i, j) in model.joints.iter().enumerate() {
        if !(j.limits.lower..=j.limits.upper).contains(&configured[i]) {
            return Err(crate::Invalid::new(
                format!("arm.start[{i}]"),
                configured[i],
                format!(
                    "must lie within joint {}'s limits [{}, {}]",
                    j.name, j.limits.lower, j.limits.upper
                ),
            ));
        }
    }
    Ok((DVector::from_column_slice(configured), None))
}

/// The elbow: the chain link (a body's own frame, neither the first body
/// nor the last) whose origin is farthest from the line through the base
/// origin and the tip at `q`; with the distance (m). None for arms of
/// fewer than three joints.
pub fn elbow_link(model: &Model, q: &DVector<f64>) -> Option<(String, f64)> {
    let n = model.nv();
    if n < 3 {
        return None;
    }
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    let tip = data.base_from_tip.translation.vector;
    let axis = if tip.norm() > 1e-9 {
        tip.normalize()
    } else {
        Vector3::z()
    };
    let mut best: Option<(String, f64)> = None;
    for (k, f) in model.frames.iter().enumerate() {
        let Some(body) = f.body else { continue };
        if !f.on_chain || body == 0 || body + 1 >= n || model.joints[body].child_link != f.name {
            continue;
        }
        let p = frame_pose(model, &data, k).translation.vector;
        let d = (p - axis * p.dot(&axis)).norm();
        if best.as_ref().is_none_or(|(_, b)| d > *b) {
            best = Some((f.name.clone(), d));
        }
    }
    best
}

/// Apparent inertia at the tip: Λ_v = (J_v M⁻¹ J_vᵀ)⁻¹ (kg) and
/// Λ_ω = (J_ω M⁻¹ J_ωᵀ)⁻¹ (kg·m²), each the inverse of its own block of Λ⁻¹
/// (the inertia felt pushing the tool without turning it, and the reverse).
/// None at a singular configuration.
pub fn apparent_inertia(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
    let m = crba(model, data, q).clone();
    tip_jacobian(model, data, q);
    let chol = m.cholesky()?;
    let jt: DMatrix<f64> = DMatrix::from_fn(model.nv(), 6, |r, c| data.jacobian[(c, r)]);
    let minv_jt = chol.solve(&jt);
    let lambda_inv = DMatrix::from_fn(6, 6, |r, c| {
        (0..model.nv())
            .map(|k| data.jacobian[(r, k)] * minv_jt[(k, c)])
            .sum::<f64>()
    });
    let block = |o: usize| Matrix3::from_fn(|r, c| lambda_inv[(o + r, o + c)]);
    Some((block(0).try_inverse()?, block(3).try_inverse()?))
}

/// The closed loop a derived gain set aims at, and the motion it must fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainTargets {
    /// √(K/M_d), translation and rotation (rad/s).
    pub bandwidth: [f64; 2],
    /// ζ = D / (2√(K M_d)).
    pub damping_ratio: f64,
    /// M_d over the largest eigenvalue of Λ_v and of Λ_ω.
    pub inertia_ratio: [f64; 2],
    /// The error (m, rad) at which the task force must still fit the torque limits.
    pub design_error: [f64; 2],
    /// Fraction of each joint's torque limit that force and gravity may use.
    pub torque_fraction: f64,
}

/// Task gains for one arm (translation ×3 then rotation ×3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DerivedGains {
    pub stiffness: [f64; 6],
    pub damping: [f64; 6],
    pub inertia: [f64; 6],
    /// The largest eigenvalues of Λ_v (kg) and Λ_ω (kg·m²) at the start.
    pub apparent_inertia: [f64; 2],
    /// The stiffness scale the torque limits allowed (1: the full bandwidth).
    pub scale: f64,
    /// The joint whose torque limit set `scale` (when below 1).
    pub limiting_joint: Option<usize>,
}

/// Why no gain set fits the arm.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GainError {
    #[error("the arm is singular at its start configuration (Λ has no inverse)")]
    Singular,
    #[error(
        "joint {joint} needs {gravity:.1} N·m to hold itself at the start, more than {limit:.1} N·m ({fraction} of its limit)"
    )]
    Gravity {
        joint: String,
        gravity: f64,
        limit: f64,
        fraction: f64,
    },
}

/// Gains of the closed loop M_d ë + D ė + K e = F at `q` (see the module
/// documentation): the bandwidth and damping ratio of `targets`, the
/// stiffness scaled down where a joint's torque limit would be passed.
pub fn task_gains(
    model: &Model,
    q: &DVector<f64>,
    targets: &GainTargets,
) -> Result<DerivedGains, GainError> {
    let n = model.nv();
    let mut data = Data::new(model);
    let (lv, lw) = apparent_inertia(model, &mut data, q).ok_or(GainError::Singular)?;
    let top = |m: &Matrix3<f64>| m.symmetric_eigenvalues().max();
    let apparent = [top(&lv), top(&lw)];
    if !apparent.iter().all(|x| x.is_finite() && *x > 0.0) {
        return Err(GainError::Singular);
    }
    let inertia = [
        targets.inertia_ratio[0] * apparent[0],
        targets.inertia_ratio[1] * apparent[1],
    ];
    let k_full = [
        inertia[0] * targets.bandwidth[0].powi(2),
        inertia[1] * targets.bandwidth[1].powi(2),
    ];
    let g = gravity_torque(model, &mut data, q).clone();
    tip_jacobian(model, &mut data, q);
    let j = &data.jacobian;
    let mut scale: f64 = 1.0;
    let mut limiting = None;
    for i in 0..n {
        let limit = targets.torque_fraction * model.joints[i].limits.effort;
        let available = limit - g[i].abs();
        if available <= 0.0 {
            return Err(GainError::Gravity {
                joint: model.joints[i].name.clone(),
                gravity: g[i].abs(),
                limit,
                fraction: targets.torque_fraction,
            });
        }
        let arm_v = (0..3).map(|k| j[(k, i)].abs()).fold(0.0, f64::max);
        let arm_w = (3..6).map(|k| j[(k, i)].abs()).fold(0.0, f64::max);
        let need = k_full[0] * targets.design_error[0] * arm_v
            + k_full[1] * targets.design_error[1] * arm_w;
        if need > 0.0 && available / need < scale {
            scale = available / need;
            limiting = Some(i);
        }
    }
    let k = [k_full[0] * scale, k_full[1] * scale];
    let d = [
        2.0 * targets.damping_ratio * (k[0] * inertia[0]).sqrt(),
        2.0 * targets.damping_ratio * (k[1] * inertia[1]).sqrt(),
    ];
    let per_axis = |v: [f64; 2]| std::array::from_fn(|a| v[a / 3]);
    Ok(DerivedGains {
        stiffness: per_axis(k),
        damping: per_axis(d),
        inertia: per_axis(inertia),
        apparent_inertia: apparent,
        scale,
        limiting_joint: limiting,
    })
}
