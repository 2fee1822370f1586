//! How far out the tool can follow: the distance from the shoulder at which
//! the arm, holding the tool's start orientation, stretches into a joint
//! limit or a singularity (an elbow straightening, a wrist folding).
//!
//! ```text
//! for each outward direction u (the 26 of a cube, u·r̂₀ ≥ 0.2, r̂₀ from the centre to the tool):
//!     march the target p₀ + d u, R₀ in steps of STEP, each solved by damped least squares
//!         Δq = J_Lᵀ (J_L J_Lᵀ + λ² I)⁻¹ [Δp; L·log(R₀ Rᵀ)]          J_L = diag(1,1,1,L,L,L) J
//!     until a joint comes within LIMIT_MARGIN of a limit it moves towards,
//!     σ_min(J_L) < CONDITION_FLOOR σ_min(J_L(q₀)), or the target is not reached
//!     d_u = the last step that held
//! radius = min_u |p₀ + d_u u − c|
//! ```
//! A tool kept inside the sphere of that radius around the centre keeps the
//! arm out of its stretch (for orientations near the start's), whatever the
//! arm (nothing here assumes a spherical wrist). L is the arm's reach, so that
//! rotation rows weigh like the tip's translation. Deterministic.

use nalgebra::{DMatrix, DVector, IsometryMatrix3, Vector3, Vector6};

use crate::jacobian::tip_jacobian;
use crate::kinematics::forward_kinematics;
use crate::{pose_error, Data, Model};

/// Step of the march (m).
pub const STEP: f64 = 0.005;
/// How near a limit a joint may come (rad or m) before the stretch is reached.
pub const LIMIT_MARGIN: f64 = 0.1;
/// The smallest σ_min(J_L), as a fraction of the start's, before the stretch is reached.
pub const CONDITION_FLOOR: f64 = 0.25;
/// How nearly a direction must point outward (cosine with r̂₀) to be marched.
const OUTWARD: f64 = 0.2;
/// Damping λ of the least-squares steps, and their iterations per target.
const LAMBDA: f64 = 1e-3;
const ITERATIONS: usize = 40;
/// A target is reached within these (m, rad).
const REACHED: (f64, f64) = (1e-4, 1e-3);

/// What ended the march in the nearest direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StretchStop {
    /// This joint came within [`LIMIT_MARGIN`] of a limit.
    JointLimit(usize),
    /// σ_min(J_L) fell below [`CONDITION_FLOOR`] of the start's.
    Singular,
    /// The target could not be reached holding the orientation.
    Unreachable,
    /// Nothing stopped it within the arm's reach.
    Reach,
}

/// The stretch radius and where it is nearest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stretch {
    /// The sphere's centre (base frame, m): the given centre, or the one
    /// that puts the stretch points nearest to equidistant (module doc).
    pub center: Vector3<f64>,
    /// Distance from the centre to the nearest stretch point (m).
    pub radius: f64,
    /// The direction of the nearest stretch (unit, base frame) and what stopped it there.
    pub direction: Vector3<f64>,
    pub stop: StretchStop,
}

/// Smallest singular value of J_L.
fn sigma_min(j: &DMatrix<f64>) -> f64 {
    j.singular_values()
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

/// The reach-scaled Jacobian J_L = diag(1,1,1,L,L,L) J at `q` (forward
/// kinematics included): rotation rows weigh like the tip's translation.
pub(crate) fn scaled_jacobian(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    length: f64,
) -> DMatrix<f64> {
    tip_jacobian(model, data, q);
    let mut j = DMatrix::from_fn(6, model.nv(), |r, c| data.jacobian[(r, c)]);
    for r in 3..6 {
        for c in 0..model.nv() {
            j[(r, c)] *= length;
        }
    }
    j
}

/// Moves `q` to hold the tool at `target` (damped least squares, within
/// the limits); whether it got there.
fn solve(
    model: &Model,
    data: &mut Data,
    q: &mut DVector<f64>,
    target: &IsometryMatrix3<f64>,
    length: f64,
) -> bool {
    for _ in 0..ITERATIONS {
        forward_kinematics(model, data, q);
        let e = pose_error(target, &data.base_from_tip);
        let (ep, er) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
        if ep < REACHED.0 && er < REACHED.1 {
            return true;
        }
        let j = scaled_jacobian(model, data, q, length);
        let e = DVector::from_column_slice(
            Vector6::new(
                e[0],
                e[1],
                e[2],
                length * e[3],
                length * e[4],
                length * e[5],
            )
            .as_slice(),
        );
        let mut jjt = &j * j.transpose();
        for d in 0..6 {
            jjt[(d, d)] += LAMBDA * LAMBDA;
        }
        let Some(x) = jjt.cholesky().map(|c| c.solve(&e)) else {
            return false;
        };
        *q += j.transpose() * x;
        for (i, joint) in model.joints.iter().enumerate() {
            q[i] = q[i].clamp(joint.limits.lower, joint.limits.upper);
        }
    }
    false
}

/// Distance of joint `i` at `x` to the nearer of its finite limits (∞ without).
fn limit_distance(model: &Model, i: usize, x: f64) -> f64 {
    let l = &model.joints[i].limits;
    (x - l.lower).min(l.upper - x)
}

/// Where the march in each outward direction stopped: the last point that
/// held (base frame), the direction, and why it stopped.
pub fn stretch_points(
    model: &Model,
    q0: &DVector<f64>,
    center: &Vector3<f64>,
) -> Vec<(Vector3<f64>, Vector3<f64>, StretchStop)> {
    let n = model.nv();
    let mut data = Data::new(model);
    let ws = crate::arm_defaults::workspace(model, &mut data, q0);
    let length = ws.reach.max(0.1);
    forward_kinematics(model, &mut data, q0);
    let start = data.base_from_tip;
    let p0 = start.translation.vector;
    let out = p0 - center;
    let radial = if out.norm() > 1e-6 {
        out.normalize()
    } else {
        Vector3::x()
    };
    let sigma0 = sigma_min(&scaled_jacobian(model, &mut data, q0, length));
    let mut points = Vec::new();
    for a in -1i32..=1 {
        for b in -1i32..=1 {
            for c in -1i32..=1 {
                let u = Vector3::new(a as f64, b as f64, c as f64);
                if u.norm() == 0.0 || u.normalize().dot(&radial) < OUTWARD {
                    continue;
                }
                let u = u.normalize();
                let mut q = q0.clone();
                let (mut held, mut stop) = (0.0, StretchStop::Reach);
                let mut d = STEP;
                while d <= length {
                    let mut target = start;
                    target.translation.vector = p0 + d * u;
                    if !solve(model, &mut data, &mut q, &target, length) {
                        stop = StretchStop::Unreachable;
                        break;
                    }
                    let near = (0..n).find(|&i| {
                        let now = limit_distance(model, i, q[i]);
                        now < LIMIT_MARGIN && now < limit_distance(model, i, q0[i])
                    });
                    if let Some(i) = near {
                        stop = StretchStop::JointLimit(i);
                        break;
                    }
                    if sigma_min(&scaled_jacobian(model, &mut data, &q, length))
                        < CONDITION_FLOOR * sigma0
                    {
                        stop = StretchStop::Singular;
                        break;
                    }
                    held = d;
                    d += STEP;
                }
                points.push((p0 + held * u, u, stop));
            }
        }
    }
    points
}

/// The sphere nearest the stretch points (algebraic fit, |P|² = 2 P·c + k,
/// drawn towards `prior` by a ridge of weight `mu`): its centre.
fn fitted_center(points: &[Vector3<f64>], prior: &Vector3<f64>, mu: f64) -> Option<Vector3<f64>> {
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atb = nalgebra::Vector4::<f64>::zeros();
    for p in points {
        let row = nalgebra::Vector4::new(2.0 * p.x, 2.0 * p.y, 2.0 * p.z, 1.0);
        ata += row * row.transpose();
        atb += row * p.norm_squared();
    }
    for d in 0..3 {
        ata[(d, d)] += mu;
        atb[d] += mu * prior[d];
    }
    let x = ata.lu().solve(&atb)?;
    let c = Vector3::new(x[0], x[1], x[2]);
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// The radius, nearest direction and stop of the points around `center`.
fn around(center: Vector3<f64>, points: &[(Vector3<f64>, Vector3<f64>, StretchStop)]) -> Stretch {
    let mut nearest = Stretch {
        center,
        radius: f64::INFINITY,
        direction: Vector3::x(),
        stop: StretchStop::Reach,
    };
    for (p, u, stop) in points {
        let r = (p - center).norm();
        if r < nearest.radius {
            (nearest.radius, nearest.direction, nearest.stop) = (r, *u, *stop);
        }
    }
    nearest
}

/// The spread of the points' distances to `center` (max − min, m).
fn spread(center: &Vector3<f64>, points: &[(Vector3<f64>, Vector3<f64>, StretchStop)]) -> f64 {
    let d = points.iter().map(|(p, _, _)| (p - center).norm());
    d.clone().fold(0.0, f64::max) - d.fold(f64::INFINITY, f64::min)
}

/// The stretch radius around `center` for the arm at `q0` (module doc).
pub fn stretch_radius(model: &Model, q0: &DVector<f64>, center: &Vector3<f64>) -> Stretch {
    around(*center, &stretch_points(model, q0, center))
}

/// The sphere to follow in: around `prior` (the shoulder) or, when that
/// makes the stretch points nearer to equidistant, around the centre of
/// the sphere through them (for a tool held off the wrist, the stretch is
/// a sphere about the shoulder moved by that offset), at most half the
/// tool's start distance from `prior`. Its radius is the nearest point's.
pub fn follow_sphere(model: &Model, q0: &DVector<f64>, prior: &Vector3<f64>) -> Stretch {
    let points = stretch_points(model, q0, prior);
    let at_prior = around(*prior, &points);
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q0);
    let out = (data.base_from_tip.translation.vector - prior).norm();
    let ps: Vec<Vector3<f64>> = points.iter().map(|(p, _, _)| *p).collect();
    let fitted = fitted_center(&ps, prior, 1e-6)
        .filter(|c| (c - prior).norm() <= 0.5 * out)
        .map(|c| around(c, &points));
    match fitted {
        Some(f) if points.len() >= 4 && spread(&f.center, &points) < spread(prior, &points) => f,
        _ => at_prior,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ChainSpec;

    /// A planar arm in x–z: a yaw at the base, then shoulder and elbow
    /// pitches on links of `l1` and `l2`, a pitch at the wrist and a
    /// 6-joint chain's remaining two axes, the elbow stopping `stop` rad
    /// short of straight.
    fn arm(l1: f64, l2: f64, stop: f64) -> Model {
        arm_with_tool(l1, l2, stop, 0.0)
    }

    /// As [`arm`], the tool `offset` m along the last link's z past the wrist.
    fn arm_with_tool(l1: f64, l2: f64, stop: f64, offset: f64) -> Model {
        let joint = |name: &str,
                     parent: &str,
                     child: &str,
                     xyz: [f64; 3],
                     axis: &str,
                     lim: (f64, f64)| {
            format!(
                r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>
                <origin xyz="{} {} {}"/><axis xyz="{axis}"/>
                <limit lower="{}" upper="{}" effort="100" velocity="2"/></joint>"#,
                xyz[0], xyz[1], xyz[2], lim.0, lim.1
            )
        };
        let link = |name: &str| {
            format!(
                r#"<link name="{name}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>"#
            )
        };
        let links: String = ["base", "l0", "l1", "l2", "l3", "l4", "tool", "tip"]
            .iter()
            .map(|n| link(n))
            .collect();
        let pi = std::f64::consts::PI;
        let joints = [
            joint("yaw", "base", "l0", [0.0, 0.0, 0.0], "0 0 1", (-pi, pi)),
            joint("shoulder", "l0", "l1", [0.0, 0.0, 0.0], "0 1 0", (-pi, pi)),
            joint(
                "elbow",
                "l1",
                "l2",
                [0.0, 0.0, l1],
                "0 1 0",
                (stop, pi - 0.1),
            ),
            joint("wrist1", "l2", "l3", [0.0, 0.0, l2], "0 1 0", (-pi, pi)),
            joint("wrist2", "l3", "l4", [0.0, 0.0, 0.0], "0 0 1", (-pi, pi)),
            joint("wrist3", "l4", "tool", [0.0, 0.0, 0.0], "1 0 0", (-pi, pi)),
            format!(
                r#"<joint name="flange" type="fixed"><parent link="tool"/><child link="tip"/><origin xyz="0 0 {offset}"/></joint>"#
            ),
        ]
        .concat();
        let urdf = format!(r#"<robot name="planar">{links}{joints}</robot>"#);
        Model::from_urdf_str(&urdf, &ChainSpec::default(), None).unwrap()
    }

    #[test]
    fn the_stretch_of_a_two_link_arm_is_its_law_of_cosines() {
        // The elbow may bend to `stop` from straight, less the margin: the
        // wrist (the tool, at the wrist's centre) is then at
        // r² = l1² + l2² + 2 l1 l2 cos(stop + LIMIT_MARGIN) from the shoulder.
        let (l1, l2, stop) = (0.4, 0.3, 0.5);
        let model = arm(l1, l2, stop);
        let q0 = DVector::from_vec(vec![0.0, 0.3, 1.2, 0.5, 0.0, 0.0]);
        let s = stretch_radius(&model, &q0, &Vector3::zeros());
        let bend = stop + LIMIT_MARGIN;
        let closed = (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * bend.cos()).sqrt();
        assert_eq!(s.stop, StretchStop::JointLimit(2), "{s:?}");
        // Within a march step, plus what a step off the line costs.
        assert!(
            s.radius <= closed + 1e-3 && s.radius > closed - 2.0 * STEP,
            "stretch at {} m, the closed form {closed} m",
            s.radius
        );
    }

    #[test]
    fn an_arm_with_a_straight_elbow_allowed_stops_at_its_singularity() {
        // The elbow may straighten: what stops the march is the conditioning
        // (the straight arm is singular), before the full l1 + l2.
        let (l1, l2) = (0.4, 0.3);
        let model = arm(l1, l2, -1.0);
        let q0 = DVector::from_vec(vec![0.0, 0.3, 1.2, 0.5, 0.0, 0.0]);
        let s = stretch_radius(&model, &q0, &Vector3::zeros());
        assert!(
            matches!(s.stop, StretchStop::Singular | StretchStop::Unreachable),
            "{s:?}"
        );
        assert!(s.radius < l1 + l2 && s.radius > 0.9 * (l1 + l2), "{s:?}");
    }

    #[test]
    fn a_tool_held_off_the_wrist_moves_the_follow_sphere_by_its_offset() {
        // The wrist's stretch is a sphere about the shoulder; a tool 0.15 m
        // past the wrist, its orientation held, stretches on the same sphere
        // moved by R₀ o. About the shoulder the stretch points are lopsided
        // (the radius their nearest); about the fitted centre they are
        // equidistant to the march's step, and the centre moved towards R₀ o
        // (along the cap's axis a fit is loosely held: a few cm).
        let (l1, l2, stop, offset) = (0.4, 0.3, 0.5, 0.15);
        let model = arm_with_tool(l1, l2, stop, offset);
        let q0 = DVector::from_vec(vec![0.0, 0.3, 1.2, 0.5, 0.0, 0.0]);
        let mut data = Data::new(&model);
        forward_kinematics(&model, &mut data, &q0);
        let moved = data.base_from_tip.rotation * Vector3::new(0.0, 0.0, offset);
        let points = stretch_points(&model, &q0, &Vector3::zeros());
        let f = follow_sphere(&model, &q0, &Vector3::zeros());
        let (about_fit, about_shoulder) = (
            spread(&f.center, &points),
            spread(&Vector3::zeros(), &points),
        );
        println!("centre {:?} (R₀ o {moved:?}); spread {about_fit:.4} m, about the shoulder {about_shoulder:.4} m", f.center);
        assert!(about_fit < 2.0 * STEP, "spread {about_fit} m about the fit");
        assert!(
            about_shoulder > 0.05,
            "spread {about_shoulder} m about the shoulder"
        );
        assert!(
            (f.center - moved).norm() < 0.5 * moved.norm(),
            "{:?}",
            f.center
        );
    }
}
