//! The contact environment: planes, boxes and spheres touched by a spherical
//! tool tip (report eq. 5.20: the environment as a stiffness K_E).
//!
//! ```text
//! penetration  δ = r_tool − d(p, shape) ≥ 0      d: signed distance of the tool centre p
//! normal force f_n = max(0, K_E δ − B_E (v · n))  (no pulling: contact only pushes)
//! friction     f_t = −μ f_n tanh(|v_t| / v_s) v_t / |v_t|   (smooth Coulomb)
//! F = f_n n + f_t, applied at the contact point c = p − r_tool n
//! ```
//! The force is the one the environment exerts on the tool (F_s of report
//! eq. 3.1): pushing into a wall, F points out of the wall.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use teleop_core::Wrench;

use teleop_core::Invalid;

/// One obstacle shape, in the base frame of the arm that touches it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// Half-space {x : n·(x − point) ≤ 0}; `normal` points out of the material.
    Plane { point: [f64; 3], normal: [f64; 3] },
    /// A box with centre, half extents and rotation (roll-pitch-yaw, rad).
    Box {
        center: [f64; 3],
        half_extents: [f64; 3],
        #[serde(default)]
        rpy: [f64; 3],
    },
    /// A solid sphere.
    Sphere { center: [f64; 3], radius: f64 },
}

/// Contact properties of an obstacle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    #[serde(flatten)]
    pub shape: Shape,
    /// Contact stiffness K_E (N/m).
    pub stiffness: f64,
    /// Contact damping B_E (N·s/m).
    #[serde(default)]
    pub damping: f64,
    /// Coulomb friction coefficient μ (0: frictionless).
    #[serde(default)]
    pub friction: f64,
}

/// The environment: obstacles plus the smoothing speed of friction.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Bodies every link touches (a box to push, the table under it, an
    /// obstacle by the elbow): the MuJoCo plant has them; the project's
    /// simulator, whose contact is at the tool alone, does not.
    #[serde(default)]
    pub bodies: Vec<SceneBody>,
}

/// What a scene body is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneBodyKind {
    /// A free box that can be pushed (it has mass and falls).
    Box,
    /// A fixed box: a table, a shelf.
    Block,
    /// A fixed sphere: an obstacle.
    Sphere,
}

/// A body of the scene, placed in the base frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneBody {
    pub kind: SceneBodyKind,
    /// Centre (m, base frame).
    pub center: [f64; 3],
    /// Half extents of a box or block (m); a sphere's radius is the first.
    pub size: [f64; 3],
    /// Mass of a box (kg) [0.3].
    #[serde(default = "default_mass")]
    pub mass: f64,
    /// Coulomb friction coefficient [0.5].
    #[serde(default = "default_friction")]
    pub friction: f64,
}

fn default_mass() -> f64 {
    0.3
}

fn default_friction() -> f64 {
    0.5
}

/// Speed below which Coulomb friction is smoothed (m/s).
pub const FRICTION_SMOOTHING_SPEED: f64 = 1e-3;

/// Contact state of the tool against the whole environment.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// Total wrench on the tool, force and moment about the tool centre, base frame.
    pub wrench_at_tool: Wrench,
    /// Deepest penetration (m), 0 when not in contact.
    pub penetration: f64,
    /// Whether any obstacle is touched.
    pub active: bool,
}

impl Shape {
    /// Signed distance from `p` to the surface and the outward normal there.
    pub fn distance(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        match self {
            Shape::Plane { point, normal } => {
                let n = Vector3::from(*normal).normalize();
                (n.dot(&(p - Vector3::from(*point))), n)
            }
            Shape::Sphere { center, radius } => {
                let d = p - Vector3::from(*center);
                let norm = d.norm();
                let n = if norm > 1e-12 { d / norm } else { Vector3::z() };
                (norm - radius, n)
            }
            Shape::Box {
                center,
                half_extents,
                rpy,
            } => {
                let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
                let local = r.inverse() * (p - Vector3::from(*center));
                let h = Vector3::from(*half_extents);
                let q = local.abs() - h;
                if q.max() > 0.0 {
                    // Outside: distance to the closest point of the box.
                    let clamped = local.zip_map(&h, |x, e| x.clamp(-e, e));
                    let d = local - clamped;
                    let n = d.normalize();
                    (d.norm(), r * n)
                } else {
                    // Inside: the face closest to the point.
                    let (axis, _) = q.argmax();
                    let mut n = Vector3::zeros();
                    n[axis] = local[axis].signum();
                    (q[axis], r * n)
                }
            }
        }
    }
}

impl Environment {
    pub fn new(obstacles: Vec<Obstacle>) -> Self {
        Self {
            obstacles,
            bodies: Vec::new(),
        }
    }

    /// One frictionless wall: the plane through `point` facing along
    /// `normal`, contact stiffness K_E (N/m) and damping B_E (N·s/m).
    pub fn wall(point: [f64; 3], normal: [f64; 3], stiffness: f64, damping: f64) -> Self {
        Self::new(vec![Obstacle {
            shape: Shape::Plane { point, normal },
            stiffness,
            damping,
            friction: 0.0,
        }])
    }

    /// The largest contact stiffness K_E (N/m) and damping B_E (N·s/m) of
    /// any obstacle (0 when there are none): what sets the physics step.
    pub fn stiffest(&self) -> (f64, f64) {
        self.obstacles.iter().fold((0.0, 0.0), |(k, b), o| {
            (f64::max(k, o.stiffness), f64::max(b, o.damping))
        })
    }

    /// Contact of a tool sphere of radius `radius` at `p` moving with `v` (base frame).
    pub fn contact(&self, p: &Vector3<f64>, v: &Vector3<f64>, radius: f64) -> Contact {
        let mut out = Contact::default();
        for o in &self.obstacles {
            let (d, n) = o.shape.distance(p);
            let delta = radius - d;
            if delta <= 0.0 {
                continue;
            }
            let vn = v.dot(&n);
            let fn_ = (o.stiffness * delta - o.damping * vn).max(0.0);
            let vt = v - n * vn;
            let speed = vt.norm();
            let ft = if o.friction > 0.0 && speed > 1e-12 {
                -vt / speed * (o.friction * fn_ * (speed / FRICTION_SMOOTHING_SPEED).tanh())
            } else {
                Vector3::zeros()
            };
            let f = n * fn_ + ft;
            let lever = -n * radius; // contact point relative to the tool centre
            out.wrench_at_tool.force += f;
            out.wrench_at_tool.torque += lever.cross(&f);
            out.penetration = out.penetration.max(delta);
            out.active = true;
        }
        out
    }

    /// Checks every number and range; names the obstacle and field on error.
    pub fn validate(&self) -> Result<(), Invalid> {
        for (i, o) in self.obstacles.iter().enumerate() {
            let bad = |field: &str, value: String, range: &str| {
                Err(Invalid::new(
                    format!("obstacles[{i}].{field}"),
                    value,
                    format!("must be {range}"),
                ))
            };
            if !(o.stiffness.is_finite() && o.stiffness > 0.0) {
                return bad("stiffness", o.stiffness.to_string(), "finite and > 0 (N/m)");
            }
            if !(o.damping.is_finite() && o.damping >= 0.0) {
                return bad("damping", o.damping.to_string(), "finite and ≥ 0 (N·s/m)");
            }
            if !(o.friction.is_finite() && (0.0..=2.0).contains(&o.friction)) {
                return bad("friction", o.friction.to_string(), "in [0, 2]");
            }
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            match &o.shape {
                Shape::Plane { point, normal } => {
                    if !finite(point) || !finite(normal) || Vector3::from(*normal).norm() < 1e-9 {
                        return bad(
                            "normal",
                            format!("{normal:?} at {point:?}"),
                            "finite and non-zero (point finite)",
                        );
                    }
                }
                Shape::Box {
                    center,
                    half_extents,
                    rpy,
                } => {
                    if !finite(center)
                        || !finite(rpy)
                        || !half_extents.iter().all(|h| h.is_finite() && *h > 0.0)
                    {
                        return bad(
                            "half_extents",
                            format!("{half_extents:?}"),
                            "finite and > 0 (m), centre and rpy finite",
                        );
                    }
                }
                Shape::Sphere { center, radius } => {
                    if !(finite(center) && radius.is_finite() && *radius > 0.0) {
                        return bad(
                            "radius",
                            radius.to_string(),
                            "finite and > 0 (m), centre finite",
                        );
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall() -> Obstacle {
        Obstacle {
            shape: Shape::Plane {
                point: [0.5, 0.0, 0.0],
                normal: [-1.0, 0.0, 0.0],
            },
            stiffness: 1e4,
            damping: 10.0,
            friction: 0.5,
        }
    }

    #[test]
    fn wall_pushes_back_along_its_normal() {
        let env = Environment::new(vec![wall()]);
        let c = env.contact(&Vector3::new(0.49, 0.0, 0.0), &Vector3::zeros(), 0.02);
        assert!(c.active);
        assert!((c.penetration - 0.01).abs() < 1e-12);
        assert!((c.wrench_at_tool.force - Vector3::new(-100.0, 0.0, 0.0)).norm() < 1e-9);
        // Moving away faster than K δ / B: the contact does not pull.
        let c = env.contact(
            &Vector3::new(0.49, 0.0, 0.0),
            &Vector3::new(-20.0, 0.0, 0.0),
            0.02,
        );
        assert_eq!(c.wrench_at_tool.force.x, 0.0);
    }

    #[test]
    fn friction_opposes_sliding_and_is_bounded_by_mu_fn() {
        let env = Environment::new(vec![wall()]);
        let c = env.contact(
            &Vector3::new(0.49, 0.0, 0.0),
            &Vector3::new(0.0, 0.3, 0.0),
            0.02,
        );
        let f = c.wrench_at_tool.force;
        assert!(f.y < 0.0 && f.y.abs() <= 0.5 * 100.0 + 1e-9);
        // The friction force acts at the contact point: a moment about the tool centre.
        assert!(c.wrench_at_tool.torque.norm() > 0.0);
    }

    #[test]
    fn box_and_sphere_distances() {
        let b = Shape::Box {
            center: [0.0, 0.0, 0.0],
            half_extents: [0.1, 0.2, 0.3],
            rpy: [0.0, 0.0, 0.0],
        };
        let (d, n) = b.distance(&Vector3::new(0.0, 0.0, 0.5));
        assert!((d - 0.2).abs() < 1e-12 && (n - Vector3::z()).norm() < 1e-12);
        let (d, n) = b.distance(&Vector3::new(0.05, 0.0, 0.0));
        assert!((d + 0.05).abs() < 1e-12 && (n - Vector3::x()).norm() < 1e-12);
        let s = Shape::Sphere {
            center: [1.0, 0.0, 0.0],
            radius: 0.5,
        };
        let (d, _) = s.distance(&Vector3::new(2.0, 0.0, 0.0));
        assert!((d - 0.5).abs() < 1e-12);
    }
}
