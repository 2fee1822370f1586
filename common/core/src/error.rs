//! Errors of model construction.

use std::path::PathBuf;

/// Why a [`Model`](crate::Model) could not be built from a URDF.
///
/// Every variant names what a person needs to fix the file: the link or joint,
/// the field, the value and what would have been accepted.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read at all.
    #[error("cannot read URDF file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid URDF XML.
    #[error("invalid URDF{}: {message}", source_name(.path))]
    Parse {
        path: Option<PathBuf>,
        message: String,
    },
    /// The robot has no links.
    #[error("the URDF has no links")]
    NoLinks,
    /// Two links or two joints share a name.
    #[error("the URDF names {kind} `{name}` twice")]
    DuplicateName { kind: &'static str, name: String },
    /// A joint names a link that does not exist.
    #[error("joint `{joint}` refers to link `{link}`, which the URDF does not define")]
    DanglingJoint { joint: String, link: String },
    /// A link is the child of more than one joint, or the joints form a loop.
    #[error("link `{link}` has more than one parent joint (the URDF must be a tree)")]
    NotATree { link: String },
    /// The links do not have exactly one root.
    #[error("the URDF must have exactly one root link; found {}", names(.roots))]
    RootCount { roots: Vec<String> },
    /// The requested base or tip is not a link of the robot.
    #[error("unknown {role} link `{name}`; available links: {}", names(.available))]
    UnknownLink {
        role: &'static str,
        name: String,
        available: Vec<String>,
    },
    /// No tip was given and the base has several leaves below it.
    #[error(
        "the tip link is ambiguous: {} are all leaves below `{base}`; choose one with --tip", names(.candidates)
    )]
    AmbiguousTip {
        base: String,
        candidates: Vec<String>,
    },
    /// The tip is not below the base in the kinematic tree.
    #[error("there is no path from base {base:?} down to tip {tip:?}")]
    NoPath { base: String, tip: String },
    /// A joint on the chain is of a type the serial-chain algorithms do not handle.
    #[error("joint {joint:?} on the chain is {kind}; only revolute, continuous, prismatic and fixed joints are supported on the chain")]
    UnsupportedJoint { joint: String, kind: &'static str },
    /// The chain between base and tip has no movable joint.
    #[error("the chain from {base:?} to {tip:?} has no movable joint")]
    NoMovableJoint { base: String, tip: String },
    /// A number in the file is NaN or infinite.
    #[error("{element} {name:?}: field `{field}` is not finite ({value})")]
    NonFinite {
        element: &'static str,
        name: String,
        field: &'static str,
        value: f64,
    },
    /// A movable joint's axis has zero length.
    #[error("joint {joint:?}: axis {axis:?} has zero length")]
    ZeroAxis { joint: String, axis: [f64; 3] },
    /// A link's mass is negative, or a moving body has no mass.
    #[error("{what} {name:?}: mass {mass} kg is not allowed ({allowed})")]
    BadMass {
        what: &'static str,
        name: String,
        mass: f64,
        allowed: &'static str,
    },
    /// A rotational inertia is not positive (semi-)definite or breaks the triangle inequality.
    #[error(
        "{what} `{name}`: rotational inertia with principal moments {} {} {} kg·m² {problem}", .principal[0], .principal[1], .principal[2]
    )]
    BadInertia {
        what: &'static str,
        name: String,
        principal: [f64; 3],
        problem: &'static str,
    },
    /// Joint limits are inconsistent.
    #[error("joint `{joint}`: {problem} (lower {lower}, upper {upper}, velocity {velocity}, effort {effort})")]
    BadLimits {
        joint: String,
        problem: &'static str,
        lower: f64,
        upper: f64,
        velocity: f64,
        effort: f64,
    },
}

fn source_name(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => format!(" in {}", p.display()),
        None => String::new(),
    }
}

/// Names as `a`, `b`, `c`, for messages.
fn names(list: &[String]) -> String {
    let quoted: Vec<String> = list.iter().map(|n| format!("`{n}`")).collect();
    quoted.join(", ")
}

/// A value outside what is allowed: the option or field, its value, and
/// what is allowed. The one shape of the stack's range checks (the link's
/// options, the simulated arm's settings, a configuration that does not
/// fit the arm).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value}: {allowed}")]
pub struct Invalid {
    /// The option (`--delay-ms`) or field (`sensor.frame`).
    pub field: String,
    pub value: String,
    pub allowed: String,
}

impl Invalid {
    pub fn new(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}
