//! The immutable robot model: a serial chain of rigid bodies built once from a
//! URDF (see [`crate::urdf`]), shared read-only by every algorithm.
//!
//! ```text
//! base ──joint 0──▶ body 0 ──joint 1──▶ body 1 … body n−1 ──(fixed)──▶ tip
//!
//! base_from_body_i(q) = base_from_body_{i−1}(q) · parent_from_joint_i · motion_i(q_i)
//! motion_i(q_i) = Rot(axis_i, q_i)   revolute / continuous
//!               = Trans(axis_i q_i)  prismatic
//! ```
//!
//! Body i's frame is the URDF frame of the child link of joint i; the joint
//! axis is constant in that frame. Fixed joints are merged: the links below a
//! fixed joint become part of the body above it, with their inertia
//! transported to the body frame (parallel-axis theorem). Links hanging off the
//! chain (fingers, another arm, a head) are carried as rigid payload of the
//! chain body they hang from, with their movable joints locked at zero; links
//! attached only to the base are ignored by the dynamics.

use nalgebra::{IsometryMatrix3, Unit, Vector3};

use crate::spatial::Inertia;

/// Joint type on the chain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, with position limits.
    Revolute,
    /// Rotation about the axis without position limits (angle in rad, not wrapped).
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    pub fn is_prismatic(self) -> bool {
        self == JointKind::Prismatic
    }
    pub fn name(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// Joint limits. Missing limits are infinite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limit (rad or m); −∞ for continuous joints.
    pub lower: f64,
    /// Upper position limit (rad or m); +∞ for continuous joints.
    pub upper: f64,
    /// Velocity limit (rad/s or m/s); +∞ when the URDF gives none.
    pub velocity: f64,
    /// Effort limit (N·m or N); +∞ when the URDF gives none.
    pub effort: f64,
}

/// The joint axis, classified once so forward kinematics can use the
/// cheap rotation about a coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisKind {
    /// ±x: rotation R·Rx(±q).
    X,
    /// ±y.
    Y,
    /// ±z.
    Z,
    /// Any other unit axis (Rodrigues' formula).
    General,
}

/// One movable joint of the chain and the body it moves.
#[derive(Clone, Debug)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    pub kind: JointKind,
    /// Unit axis in the joint (= child body) frame.
    pub axis: Unit<Vector3<f64>>,
    /// Whether the axis is ±x, ±y, ±z or general.
    pub axis_kind: AxisKind,
    /// +1 or −1: the sign of the axis along its coordinate axis (1 for general axes).
    pub axis_sign: f64,
    /// Placement of the joint frame at q = 0 in the parent body's frame
    /// (the base frame for the first joint), fixed joints merged in.
    pub parent_from_joint: IsometryMatrix3<f64>,
    /// When `parent_from_joint`'s rotation is a signed permutation (URDF
    /// origins with rpy in multiples of π/2, as most arms have): column k
    /// is `sign_k · e_{index_k}`, so forward kinematics picks columns
    /// instead of multiplying. Set from `parent_from_joint` by
    /// [`Joint::origin_axes_of`]; recompute it if that changes.
    pub origin_axes: Option<[(usize, f64); 3]>,
    pub limits: JointLimits,
    /// URDF `<dynamics damping>` (N·m·s/rad or N·s/m).
    pub damping: f64,
    /// URDF `<dynamics friction>` (N·m or N).
    pub friction: f64,
    /// Name of the URDF link that is this joint's child (the body's own link).
    pub child_link: String,
}

impl Joint {
    /// The signed permutation `r` is within 1e-12 of, if it is one.
    pub fn origin_axes_of(r: &nalgebra::Rotation3<f64>) -> Option<[(usize, f64); 3]> {
        let m = r.matrix();
        let mut out = [(0, 0.0); 3];
        for (k, slot) in out.iter_mut().enumerate() {
            let col = m.column(k);
            let i = col.iamax();
            let s = col[i].signum();
            let rest = (0..3).filter(|&j| j != i).all(|j| col[j].abs() < 1e-12);
            if !(rest && (col[i].abs() - 1.0).abs() < 1e-12) {
                return None;
            }
            *slot = (i, s);
        }
        Some(out)
    }
}

/// The rigid body moved by one joint: its own link plus everything merged into it.
#[derive(Clone, Debug)]
pub struct Body {
    /// Spatial inertia about the body frame origin, in the body frame.
    pub inertia: Inertia,
    /// Centre of mass in the body frame (m).
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body frame (kg·m²).
    pub inertia_about_com: nalgebra::Matrix3<f64>,
    /// Its Cholesky factor L (lower triangular, L Lᵀ = `inertia_about_com`):
    /// R I_c Rᵀ = (R L)(R L)ᵀ turns the inertia into base coordinates with
    /// 36 products instead of 45.
    pub inertia_factor: nalgebra::Matrix3<f64>,
    /// Mass of links merged in from off-chain subtrees (kg), for reporting.
    pub payload_mass: f64,
}

impl Body {
    /// Replaces the body's inertia and its derived fields (centre of mass,
    /// inertia about it, its Cholesky factor). None when the new inertia
    /// has no mass or no Cholesky factor (not physical): the body is then
    /// left as it was.
    pub fn set_inertia(&mut self, inertia: Inertia) -> Option<()> {
        let about_com = inertia.rotational_about_com();
        let factor = about_com.cholesky()?.l();
        if inertia.mass <= 0.0 {
            return None;
        }
        self.inertia = inertia;
        self.com = inertia.com();
        self.inertia_about_com = about_com;
        self.inertia_factor = factor;
        Some(())
    }
}

/// Where a named frame sits: fixed in a body (or in the base).
#[derive(Clone, Debug)]
pub struct Frame {
    /// URDF link name.
    pub name: String,
    /// The chain body carrying the frame; `None` when fixed to the base.
    pub body: Option<usize>,
    /// Placement of the frame in that body's frame (or the base frame).
    pub body_from_frame: IsometryMatrix3<f64>,
    /// Whether the link lies on the base→tip chain (false for payload links).
    pub on_chain: bool,
    /// The link's own inertia, in the link's frame (zero for massless links).
    pub inertia: Inertia,
}

/// A link that is carried as payload (off the chain) and where it went.
#[derive(Clone, Debug)]
pub struct Payload {
    pub link: String,
    /// The chain body it is rigidly attached to.
    pub body: usize,
    pub mass: f64,
    /// Movable URDF joints between the chain and this link, locked at zero.
    pub locked_joints: Vec<String>,
}

/// Geometry of a visual element, for drawing.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    Box {
        size: Vector3<f64>,
    },
    Cylinder {
        radius: f64,
        length: f64,
    },
    Capsule {
        radius: f64,
        length: f64,
    },
    Sphere {
        radius: f64,
    },
    /// A mesh file; `path` is resolved to a file on disk when it could be.
    Mesh {
        path: String,
        resolved: Option<std::path::PathBuf>,
        scale: Vector3<f64>,
    },
}

/// A visual element of a link, fixed in a [`Frame`].
#[derive(Clone, Debug)]
pub struct Visual {
    /// Index into [`Model::frames`].
    pub frame: usize,
    pub frame_from_visual: IsometryMatrix3<f64>,
    pub geometry: Geometry,
    /// RGBA in 0..1, when the URDF gives a colour.
    pub rgba: Option<[f32; 4]>,
}

/// The immutable model of a serial arm (Pinocchio's Model/Data split).
#[derive(Clone, Debug)]
pub struct Model {
    /// URDF robot name.
    pub name: String,
    pub base_link: String,
    pub tip_link: String,
    /// Movable joints, base to tip.
    pub joints: Vec<Joint>,
    /// Bodies, one per joint.
    pub bodies: Vec<Body>,
    /// Placement of the tip frame in the last body's frame.
    pub body_from_tip: IsometryMatrix3<f64>,
    /// Gravity acceleration in the base frame (m/s²), default (0, 0, −9.81).
    pub gravity: Vector3<f64>,
    /// Every link frame reachable below the base (chain and payload).
    pub frames: Vec<Frame>,
    /// Off-chain links merged into chain bodies.
    pub payloads: Vec<Payload>,
    pub visuals: Vec<Visual>,
    /// Things a user should know that did not stop the build (unresolved
    /// meshes, missing limits, mimic joints on the chain).
    pub warnings: Vec<String>,
}

impl Model {
    /// Number of joints (degrees of freedom) n.
    #[inline]
    pub fn nv(&self) -> usize {
        self.joints.len()
    }

    /// Index of the frame of a link, by URDF name.
    pub fn frame_index(&self, link: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == link)
    }

    /// Index of the frame of a link, or an error that lists the available names.
    pub fn frame_index_or_err(&self, link: &str) -> Result<usize, crate::ModelError> {
        self.frame_index(link)
            .ok_or_else(|| crate::ModelError::UnknownLink {
                role: "frame",
                name: link.to_string(),
                available: self.frames.iter().map(|f| f.name.clone()).collect(),
            })
    }

    /// Inertia of the chain links after `frame` on the same body (the tool
    /// below a wrist sensor), in that body's frame.
    pub fn distal_inertia(&self, frame: usize) -> Inertia {
        let body = self.frames[frame].body;
        let mut out = Inertia::ZERO;
        for g in &self.frames[frame + 1..] {
            if g.on_chain && g.body == body {
                let x = g.body_from_frame;
                out.add_assign(
                    &g.inertia
                        .transformed(x.rotation.matrix(), &x.translation.vector),
                );
            }
        }
        out
    }

    /// Total mass of the moving bodies (kg), payload included.
    pub fn moving_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.inertia.mass).sum()
    }

    /// Joint positions at the middle of each joint's range (0 for unlimited joints).
    pub fn neutral_configuration(&self) -> nalgebra::DVector<f64> {
        nalgebra::DVector::from_iterator(
            self.nv(),
            self.joints.iter().map(|j| {
                let l = j.limits;
                if l.lower.is_finite() && l.upper.is_finite() {
                    0.5 * (l.lower + l.upper)
                } else {
                    0.0
                }
            }),
        )
    }

    /// A random configuration inside the limits (±π for unlimited joints).
    pub fn random_configuration<R: rand::Rng>(&self, rng: &mut R) -> nalgebra::DVector<f64> {
        nalgebra::DVector::from_iterator(
            self.nv(),
            self.joints.iter().map(|j| {
                let (lo, hi) = finite_range(&j.limits, std::f64::consts::PI);
                rng.random_range(lo..=hi)
            }),
        )
    }
}

/// The position range of a joint with infinite ends replaced by ±`fallback`.
pub fn finite_range(limits: &JointLimits, fallback: f64) -> (f64, f64) {
    let lo = if limits.lower.is_finite() {
        limits.lower
    } else {
        -fallback
    };
    let hi = if limits.upper.is_finite() {
        limits.upper
    } else {
        fallback
    };
    (lo, hi)
}
