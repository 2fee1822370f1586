//! Building a [`Model`] from a URDF file or string (urdf-rs 0.10).
//!
//! Conventions of URDF that matter here (see also the project's PITFALLS notes):
//! - `<origin rpy>` is fixed-axis X-Y-Z: R = Rz(yaw)·Ry(pitch)·Rx(roll).
//! - A missing `<axis>` is (1, 0, 0); axes are normalised here.
//! - `<inertia>` is about the centre of mass, in the `<inertial><origin>` frame.
//! - URDF 1.0 files without `<limit>` give lower = upper = 0: a continuous
//!   joint is never clamped with those, and a revolute/prismatic joint
//!   without a range is treated as unlimited, with a warning.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{
    IsometryMatrix3, Matrix3, Rotation3, SymmetricEigen, Translation3, Unit, UnitQuaternion,
    Vector3,
};

use crate::model::{
    AxisKind, Body, Frame, Geometry, Joint, JointKind, JointLimits, Model, Payload, Visual,
};
use crate::spatial::Inertia;
use crate::ModelError;

/// Which part of the URDF tree becomes the chain.
#[derive(Clone, Debug, Default)]
pub struct ChainSpec {
    /// Base link; default: the URDF root.
    pub base: Option<String>,
    /// Tip link; default: the only leaf below the base.
    pub tip: Option<String>,
}

impl ChainSpec {
    pub fn new(base: Option<&str>, tip: Option<&str>) -> Self {
        Self {
            base: base.map(str::to_string),
            tip: tip.map(str::to_string),
        }
    }
}

impl Model {
    /// Builds the model from a URDF file. Relative and `package://` mesh paths
    /// are resolved against the file's folder and its ancestors.
    pub fn from_urdf_file(path: impl AsRef<Path>, spec: &ChainSpec) -> Result<Model, ModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let robot = parse(&text, Some(path))?;
        build(&robot, spec, path.parent())
    }

    /// Builds the model from URDF text; mesh paths are resolved against `mesh_root` if given.
    pub fn from_urdf_str(
        text: &str,
        spec: &ChainSpec,
        mesh_root: Option<&Path>,
    ) -> Result<Model, ModelError> {
        let robot = parse(text, None)?;
        build(&robot, spec, mesh_root)
    }
}

fn parse(text: &str, path: Option<&Path>) -> Result<urdf_rs::Robot, ModelError> {
    // urdf-rs is not written to be panic-free on every input; a panic in the
    // parser becomes a parse error here rather than taking the program down.
    let result = std::panic::catch_unwind(|| urdf_rs::read_from_string(text));
    match result {
        Ok(Ok(robot)) => Ok(robot),
        Ok(Err(e)) => Err(ModelError::Parse {
            path: path.map(Path::to_path_buf),
            message: e.to_string(),
        }),
        Err(_) => Err(ModelError::Parse {
            path: path.map(Path::to_path_buf),
            message: "the URDF parser failed on this input".to_string(),
        }),
    }
}

fn check_finite(
    element: &'static str,
    name: &str,
    field: &'static str,
    values: &[f64],
) -> Result<(), ModelError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(ModelError::NonFinite {
            element,
            name: name.to_string(),
            field,
            value,
        }),
        None => Ok(()),
    }
}

fn pose_to_isometry(
    pose: &urdf_rs::Pose,
    element: &'static str,
    name: &str,
) -> Result<IsometryMatrix3<f64>, ModelError> {
    check_finite(element, name, "origin xyz", &pose.xyz.0)?;
    check_finite(element, name, "origin rpy", &pose.rpy.0)?;
    let [r, p, y] = pose.rpy.0;
    let rotation = UnitQuaternion::from_euler_angles(r, p, y).to_rotation_matrix();
    let [x, yy, z] = pose.xyz.0;
    Ok(IsometryMatrix3::from_parts(
        Translation3::new(x, yy, z),
        rotation,
    ))
}

fn principal_moments(i: &Matrix3<f64>) -> [f64; 3] {
    let mut e: Vec<f64> = SymmetricEigen::new(*i)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    e.sort_by(|a, b| a.total_cmp(b));
    [e[0], e[1], e[2]]
}

/// Checks a rotational inertia about the centre of mass.
/// `strict`: positive definite required (moving bodies); otherwise semi-definite.
fn check_inertia(
    what: &'static str,
    name: &str,
    i: &Matrix3<f64>,
    strict: bool,
) -> Result<(), ModelError> {
    let p = principal_moments(i);
    let scale = p[2].abs().max(1e-12);
    let tol = 1e-9 * scale;
    let bad = |problem| {
        Err(ModelError::BadInertia {
            what,
            name: name.to_string(),
            principal: p,
            problem,
        })
    };
    if strict && p[0] <= 0.0 {
        return bad("is not positive definite");
    }
    if p[0] < -tol {
        return bad("is not positive semi-definite");
    }
    if p[0] + p[1] < p[2] - tol * 1e3 {
        return bad("breaks the triangle inequality (I1 + I2 ≥ I3)");
    }
    Ok(())
}

/// A link's inertia in the link frame, validated.
fn link_inertia(link: &urdf_rs::Link) -> Result<Inertia, ModelError> {
    let inertial = &link.inertial;
    let m = inertial.mass.value;
    let it = &inertial.inertia;
    check_finite("link", &link.name, "mass", &[m])?;
    check_finite(
        "link",
        &link.name,
        "inertia",
        &[it.ixx, it.ixy, it.ixz, it.iyy, it.iyz, it.izz],
    )?;
    if m < 0.0 {
        return Err(ModelError::BadMass {
            what: "link",
            name: link.name.clone(),
            mass: m,
            allowed: "must be ≥ 0",
        });
    }
    let frame = pose_to_isometry(&inertial.origin, "link", &link.name)?;
    let i_local = Matrix3::new(
        it.ixx, it.ixy, it.ixz, it.ixy, it.iyy, it.iyz, it.ixz, it.iyz, it.izz,
    );
    check_inertia("link", &link.name, &i_local, false)?;
    let rot = frame.rotation.matrix();
    let i_link = rot * i_local * rot.transpose();
    Ok(Inertia::from_com(m, &frame.translation.vector, &i_link))
}

struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    link_index: HashMap<&'a str, usize>,
    /// For each link, the joint index of which it is the child.
    parent_joint: Vec<Option<usize>>,
    /// For each link, the joint indices of which it is the parent.
    child_joints: Vec<Vec<usize>>,
}

impl<'a> Tree<'a> {
    fn new(robot: &'a urdf_rs::Robot) -> Result<Self, ModelError> {
        if robot.links.is_empty() {
            return Err(ModelError::NoLinks);
        }
        let mut link_index = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.as_str(), i).is_some() {
                return Err(ModelError::DuplicateName {
                    kind: "link",
                    name: l.name.clone(),
                });
            }
        }
        let mut joint_names = std::collections::HashSet::new();
        let mut parent_joint = vec![None; robot.links.len()];
        let mut child_joints = vec![Vec::new(); robot.links.len()];
        for (ji, j) in robot.joints.iter().enumerate() {
            if !joint_names.insert(j.name.as_str()) {
                return Err(ModelError::DuplicateName {
                    kind: "joint",
                    name: j.name.clone(),
                });
            }
            let lookup = |name: &str| {
                link_index
                    .get(name)
                    .copied()
                    .ok_or_else(|| ModelError::DanglingJoint {
                        joint: j.name.clone(),
                        link: name.to_string(),
                    })
            };
            let p = lookup(&j.parent.link)?;
            let c = lookup(&j.child.link)?;
            if parent_joint[c].is_some() {
                return Err(ModelError::NotATree {
                    link: j.child.link.clone(),
                });
            }
            parent_joint[c] = Some(ji);
            child_joints[p].push(ji);
        }
        let roots: Vec<String> = robot
            .links
            .iter()
            .zip(&parent_joint)
            .filter(|(_, p)| p.is_none())
            .map(|(l, _)| l.name.clone())
            .collect();
        if roots.len() != 1 {
            // No root at all means a cycle; several mean a forest.
            return Err(ModelError::RootCount { roots });
        }
        Ok(Self {
            robot,
            link_index,
            parent_joint,
            child_joints,
        })
    }

    fn link_names(&self) -> Vec<String> {
        self.robot.links.iter().map(|l| l.name.clone()).collect()
    }

    fn find(&self, role: &'static str, name: &str) -> Result<usize, ModelError> {
        self.link_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::UnknownLink {
                role,
                name: name.to_string(),
                available: self.link_names(),
            })
    }

    fn root(&self) -> usize {
        self.parent_joint
            .iter()
            .position(|p| p.is_none())
            .unwrap_or(0)
    }

    fn leaves_below(&self, link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut stack = vec![link];
        while let Some(l) = stack.pop() {
            if self.child_joints[l].is_empty() {
                out.push(l);
            }
            for &j in &self.child_joints[l] {
                stack.push(self.link_index[self.robot.joints[j].child.link.as_str()]);
            }
        }
        out.sort();
        out
    }

    fn child_of(&self, joint: usize) -> usize {
        self.link_index[self.robot.joints[joint].child.link.as_str()]
    }
    fn parent_of(&self, joint: usize) -> usize {
        self.link_index[self.robot.joints[joint].parent.link.as_str()]
    }
}

fn joint_type_name(t: &urdf_rs::JointType) -> &'static str {
    match t {
        urdf_rs::JointType::Revolute => "revolute",
        urdf_rs::JointType::Continuous => "continuous",
        urdf_rs::JointType::Prismatic => "prismatic",
        urdf_rs::JointType::Fixed => "fixed",
        urdf_rs::JointType::Floating => "floating",
        urdf_rs::JointType::Planar => "planar",
        urdf_rs::JointType::Spherical => "spherical",
    }
}

fn build(
    robot: &urdf_rs::Robot,
    spec: &ChainSpec,
    mesh_root: Option<&Path>,
) -> Result<Model, ModelError> {
    let tree = Tree::new(robot)?;
    let base = match &spec.base {
        Some(name) => tree.find("base", name)?,
        None => tree.root(),
    };
    let base_name = robot.links[base].name.clone();
    let tip = match &spec.tip {
        Some(name) => tree.find("tip", name)?,
        None => {
            let leaves = tree.leaves_below(base);
            if leaves.len() != 1 {
                return Err(ModelError::AmbiguousTip {
                    base: base_name,
                    candidates: leaves
                        .iter()
                        .map(|&l| robot.links[l].name.clone())
                        .collect(),
                });
            }
            leaves[0]
        }
    };
    let tip_name = robot.links[tip].name.clone();

    // Chain joints, walking up from the tip to the base.
    let mut chain = Vec::new();
    let mut link = tip;
    while link != base {
        match tree.parent_joint[link] {
            Some(j) => {
                chain.push(j);
                link = tree.parent_of(j);
            }
            None => {
                return Err(ModelError::NoPath {
                    base: base_name,
                    tip: tip_name,
                })
            }
        }
    }
    chain.reverse();
    let mut on_chain = vec![false; robot.links.len()];
    on_chain[base] = true;
    for &j in &chain {
        on_chain[tree.child_of(j)] = true;
    }

    let mut warnings = Vec::new();
    let mut joints: Vec<Joint> = Vec::new();
    let mut bodies: Vec<Body> = Vec::new();
    let mut frames: Vec<Frame> = Vec::new();
    let mut payloads: Vec<Payload> = Vec::new();
    // Frame of each link: (body, body_from_link), for links below the base.
    let mut link_frame: Vec<Option<(Option<usize>, IsometryMatrix3<f64>)>> =
        vec![None; robot.links.len()];

    link_frame[base] = Some((None, IsometryMatrix3::identity()));
    frames.push(Frame {
        name: base_name.clone(),
        body: None,
        body_from_frame: IsometryMatrix3::identity(),
        on_chain: true,
        inertia: Inertia::ZERO,
    });

    let mut current_body: Option<usize> = None;
    let mut body_from_link = IsometryMatrix3::identity();
    for &ji in &chain {
        let j = &robot.joints[ji];
        let origin = pose_to_isometry(&j.origin, "joint", &j.name)?;
        let child = tree.child_of(ji);
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
            urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            ref other => {
                return Err(ModelError::UnsupportedJoint {
                    joint: j.name.clone(),
                    kind: joint_type_name(other),
                })
            }
        };
        let placement = body_from_link * origin;
        match kind {
            None => {
                body_from_link = placement;
            }
            Some(kind) => {
                let axis = parse_axis(j)?;
                let limits = parse_limits(j, kind, &mut warnings)?;
                let (damping, friction) = match &j.dynamics {
                    Some(d) => {
                        check_finite("joint", &j.name, "dynamics", &[d.damping, d.friction])?;
                        (d.damping, d.friction)
                    }
                    None => (0.0, 0.0),
                };
                if j.mimic.is_some() {
                    warnings.push(format!(
                        "joint `{}` is a mimic joint on the chain; it is treated as an independent joint",
                        j.name
                    ));
                }
                let (axis_kind, axis_sign) = classify_axis(&axis);
                joints.push(Joint {
                    name: j.name.clone(),
                    kind,
                    axis,
                    axis_kind,
                    axis_sign,
                    parent_from_joint: placement,
                    origin_axes: Joint::origin_axes_of(&placement.rotation),
                    limits,
                    damping,
                    friction,
                    child_link: robot.links[child].name.clone(),
                });
                bodies.push(Body {
                    inertia: Inertia::ZERO,
                    com: Vector3::zeros(),
                    inertia_about_com: Matrix3::zeros(),
                    inertia_factor: Matrix3::zeros(),
                    payload_mass: 0.0,
                });
                current_body = Some(bodies.len() - 1);
                body_from_link = IsometryMatrix3::identity();
            }
        }
        link_frame[child] = Some((current_body, body_from_link));
        frames.push(Frame {
            name: robot.links[child].name.clone(),
            body: current_body,
            body_from_frame: body_from_link,
            on_chain: true,
            inertia: Inertia::ZERO,
        });
    }
    if joints.is_empty() {
        return Err(ModelError::NoMovableJoint {
            base: base_name,
            tip: tip_name,
        });
    }

    // Inertia of the chain links.
    for (li, l) in robot.links.iter().enumerate() {
        if !on_chain[li] {
            continue;
        }
        let inertia = link_inertia(l)?;
        if let Some((Some(b), body_from_this)) = link_frame[li] {
            let moved = inertia.transformed(
                body_from_this.rotation.matrix(),
                &body_from_this.translation.vector,
            );
            bodies[b].inertia.add_assign(&moved);
        }
    }

    // Off-chain subtrees hanging from chain links: rigid payload, joints locked at zero.
    let chain_links: Vec<usize> = (0..robot.links.len()).filter(|&l| on_chain[l]).collect();
    for &cl in &chain_links {
        let (body, body_from_cl) = link_frame[cl].expect("chain links have frames");
        for &ji in &tree.child_joints[cl] {
            let child = tree.child_of(ji);
            if on_chain[child] {
                continue;
            }
            // Depth-first over the subtree.
            let mut stack = vec![(ji, body_from_cl, Vec::<String>::new())];
            while let Some((ji, parent_placement, mut locked)) = stack.pop() {
                let j = &robot.joints[ji];
                let origin = pose_to_isometry(&j.origin, "joint", &j.name)?;
                let placement = parent_placement * origin;
                if !matches!(j.joint_type, urdf_rs::JointType::Fixed) {
                    locked.push(j.name.clone());
                }
                let li = tree.child_of(ji);
                let link = &robot.links[li];
                link_frame[li] = Some((body, placement));
                frames.push(Frame {
                    name: link.name.clone(),
                    body,
                    body_from_frame: placement,
                    on_chain: false,
                    inertia: Inertia::ZERO,
                });
                if let Some(b) = body {
                    let inertia = link_inertia(link)?;
                    let moved = inertia
                        .transformed(placement.rotation.matrix(), &placement.translation.vector);
                    bodies[b].inertia.add_assign(&moved);
                    bodies[b].payload_mass += inertia.mass;
                    payloads.push(Payload {
                        link: link.name.clone(),
                        body: b,
                        mass: inertia.mass,
                        locked_joints: locked.clone(),
                    });
                }
                for &cj in &tree.child_joints[li] {
                    stack.push((cj, placement, locked.clone()));
                }
            }
        }
    }

    for b in bodies.iter_mut() {
        b.com = b.inertia.com();
        b.inertia_about_com = b.inertia.rotational_about_com();
    }
    // Moving bodies must have mass and a physical inertia (and so a
    // Cholesky factor, which the kinematics uses).
    for (j, b) in joints.iter().zip(bodies.iter_mut()) {
        if b.inertia.mass <= 0.0 {
            return Err(ModelError::BadMass {
                what: "moving body",
                name: j.child_link.clone(),
                mass: b.inertia.mass,
                allowed: "a moving body (its link plus fixed and payload links) must have mass > 0",
            });
        }
        check_inertia(
            "moving body",
            &j.child_link,
            &b.inertia.rotational_about_com(),
            true,
        )?;
        b.inertia_factor = match b.inertia_about_com.cholesky() {
            Some(chol) => chol.l(),
            None => {
                return Err(ModelError::BadInertia {
                    what: "moving body",
                    name: j.child_link.clone(),
                    principal: principal_moments(&b.inertia_about_com),
                    problem: "is too close to singular for a Cholesky factor",
                })
            }
        };
    }

    let (tip_body, body_from_tip) = link_frame[tip].expect("tip is on the chain");
    let body_from_tip = match tip_body {
        Some(b) if b + 1 == bodies.len() => body_from_tip,
        _ => unreachable!("the tip follows the last movable joint"),
    };

    for f in frames.iter_mut() {
        let link = &robot.links[tree.link_index[f.name.as_str()]];
        f.inertia = link_inertia(link)?;
    }
    let visuals = collect_visuals(robot, &frames, mesh_root, &mut warnings)?;

    Ok(Model {
        name: robot.name.clone(),
        base_link: base_name,
        tip_link: tip_name,
        joints,
        bodies,
        body_from_tip,
        gravity: Vector3::new(0.0, 0.0, -9.81),
        frames,
        payloads,
        visuals,
        warnings,
    })
}

fn classify_axis(axis: &Unit<Vector3<f64>>) -> (AxisKind, f64) {
    let a = axis.into_inner();
    for (k, kind) in [AxisKind::X, AxisKind::Y, AxisKind::Z]
        .into_iter()
        .enumerate()
    {
        let others: f64 = (0..3).filter(|&i| i != k).map(|i| a[i].abs()).sum();
        if others == 0.0 {
            return (kind, a[k].signum());
        }
    }
    (AxisKind::General, 1.0)
}

fn parse_axis(j: &urdf_rs::Joint) -> Result<Unit<Vector3<f64>>, ModelError> {
    let a = j.axis.xyz.0;
    check_finite("joint", &j.name, "axis", &a)?;
    let v = Vector3::new(a[0], a[1], a[2]);
    if v.norm() < 1e-12 {
        return Err(ModelError::ZeroAxis {
            joint: j.name.clone(),
            axis: a,
        });
    }
    Ok(Unit::new_normalize(v))
}

fn parse_limits(
    j: &urdf_rs::Joint,
    kind: JointKind,
    warnings: &mut Vec<String>,
) -> Result<JointLimits, ModelError> {
    let l = &j.limit;
    for (field, v) in [("limit velocity", l.velocity), ("limit effort", l.effort)] {
        if v.is_nan() {
            return Err(ModelError::NonFinite {
                element: "joint",
                name: j.name.clone(),
                field,
                value: v,
            });
        }
    }
    if l.lower.is_nan() || l.upper.is_nan() {
        return Err(ModelError::NonFinite {
            element: "joint",
            name: j.name.clone(),
            field: "limit lower/upper",
            value: f64::NAN,
        });
    }
    let bad = |problem| {
        Err(ModelError::BadLimits {
            joint: j.name.clone(),
            problem,
            lower: l.lower,
            upper: l.upper,
            velocity: l.velocity,
            effort: l.effort,
        })
    };
    if l.velocity < 0.0 {
        return bad("velocity limit must be ≥ 0");
    }
    if l.effort < 0.0 {
        return bad("effort limit must be ≥ 0");
    }
    let (lower, upper) = match kind {
        JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        _ if l.lower > l.upper => return bad("lower limit must not exceed upper limit"),
        _ if l.lower == l.upper => {
            warnings.push(format!(
                "joint `{}` has no position range (lower = upper = {}); treated as unlimited",
                j.name, l.lower
            ));
            (f64::NEG_INFINITY, f64::INFINITY)
        }
        _ => (l.lower, l.upper),
    };
    let unlimited_if_zero = |v: f64, what: &str, warnings: &mut Vec<String>| {
        if v == 0.0 {
            warnings.push(format!(
                "joint `{}` has a zero {what} limit; treated as unlimited",
                j.name
            ));
            f64::INFINITY
        } else {
            v
        }
    };
    let velocity = unlimited_if_zero(l.velocity, "velocity", warnings);
    let effort = unlimited_if_zero(l.effort, "effort", warnings);
    Ok(JointLimits {
        lower,
        upper,
        velocity,
        effort,
    })
}

fn collect_visuals(
    robot: &urdf_rs::Robot,
    frames: &[Frame],
    mesh_root: Option<&Path>,
    warnings: &mut Vec<String>,
) -> Result<Vec<Visual>, ModelError> {
    let materials: HashMap<&str, [f32; 4]> = robot
        .materials
        .iter()
        .filter_map(|m| m.color.as_ref().map(|c| (m.name.as_str(), rgba(&c.rgba.0))))
        .collect();
    let mut out = Vec::new();
    for (fi, frame) in frames.iter().enumerate() {
        let Some(link) = robot.links.iter().find(|l| l.name == frame.name) else {
            continue;
        };
        for v in &link.visual {
            let frame_from_visual = pose_to_isometry(&v.origin, "link", &link.name)?;
            let geometry = match &v.geometry {
                urdf_rs::Geometry::Box { size } => Geometry::Box {
                    size: Vector3::from(size.0),
                },
                urdf_rs::Geometry::Cylinder { radius, length } => Geometry::Cylinder {
                    radius: *radius,
                    length: *length,
                },
                urdf_rs::Geometry::Capsule { radius, length } => Geometry::Capsule {
                    radius: *radius,
                    length: *length,
                },
                urdf_rs::Geometry::Sphere { radius } => Geometry::Sphere { radius: *radius },
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let resolved = resolve_mesh(filename, mesh_root);
                    if resolved.is_none() {
                        let hint = match filename
                            .strip_prefix("package://")
                            .and_then(|rest| rest.split('/').next())
                        {
                            Some(package) => format!(
                                "; searched for `{package}/` beside the URDF and in its parent folders, then in ROS_PACKAGE_PATH's folders"
                            ),
                            None => "; relative paths are taken from the URDF's folder".into(),
                        };
                        warnings.push(format!(
                            "link `{}`: mesh `{}` not found (it will not be drawn){hint}",
                            link.name, filename
                        ));
                    }
                    Geometry::Mesh {
                        path: filename.clone(),
                        resolved,
                        scale: scale
                            .map(|s| Vector3::from(s.0))
                            .unwrap_or(Vector3::repeat(1.0)),
                    }
                }
            };
            let colour = v.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(|c| rgba(&c.rgba.0))
                    .or_else(|| materials.get(m.name.as_str()).copied())
            });
            out.push(Visual {
                frame: fi,
                frame_from_visual,
                geometry,
                rgba: colour,
            });
        }
    }
    Ok(out)
}

fn rgba(c: &[f64; 4]) -> [f32; 4] {
    [c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32]
}

/// Resolves `package://pkg/rel`, `file://abs` and relative mesh paths.
///
/// `package://pkg/rel` is looked up, without ROS, as `<dir>/pkg/rel` and
/// `<dir>/rel` for `dir` the URDF's folder and each of its ancestors (so a
/// description package laid out as `pkg/urdf/robot.urdf` + `pkg/meshes/…`
/// resolves), then along `ROS_PACKAGE_PATH` if set.
pub fn resolve_mesh(filename: &str, root: Option<&Path>) -> Option<PathBuf> {
    if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, rel) = rest.split_once('/')?;
        let mut dirs: Vec<PathBuf> = Vec::new();
        if let Some(root) = root {
            let mut d = Some(root);
            while let Some(dir) = d {
                dirs.push(dir.to_path_buf());
                d = dir.parent();
            }
        }
        if let Ok(paths) = std::env::var("ROS_PACKAGE_PATH") {
            dirs.extend(std::env::split_paths(&paths));
        }
        for dir in dirs {
            for candidate in [dir.join(pkg).join(rel), dir.join(rel)] {
                if candidate.is_file() {
                    return Some(candidate);
                }
            }
            if dir.file_name().is_some_and(|n| n == pkg) && dir.join(rel).is_file() {
                return Some(dir.join(rel));
            }
        }
        None
    } else if let Some(abs) = filename.strip_prefix("file://") {
        let p = PathBuf::from(abs);
        p.is_file().then_some(p)
    } else {
        let p = Path::new(filename);
        let p = if p.is_absolute() {
            p.to_path_buf()
        } else {
            root.map(|r| r.join(p)).unwrap_or_else(|| p.to_path_buf())
        };
        p.is_file().then_some(p)
    }
}

/// Unit rotation from URDF roll-pitch-yaw, R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    Rotation3::from_euler_angles(roll, pitch, yaw)
}
