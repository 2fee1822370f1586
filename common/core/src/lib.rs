//! Rigid-body core of the teleoperation stack: robot models from URDF,
//! kinematics, dynamics and operational-space quantities of serial arms,
//! the task-space types both sites share, and [`arm_io::ArmIo`], the arm as
//! a control loop sees it. No networking, viewer or command line here: those
//! are `teleop-link` and `teleop-site` (docs/ARCHITECTURE.md).
//!
//! # Conventions
//!
//! - Units SI: m, rad, s, N, N·m, kg. Gravity 9.81 m/s² along −z of the base
//!   frame unless configured ([`Model::gravity`]).
//! - Joint order is base to tip; `q, qd, qdd, tau` are n-vectors.
//! - Transforms are named `a_from_b`: a point in b mapped into a;
//!   products read right to left (`base_from_tip = base_from_body * body_from_tip`).
//! - A task-space vector x ∈ ℝ⁶ is position (3) then orientation (3).
//!   Orientation errors use the SO(3) log map ([`pose::pose_error`]).
//! - The Jacobian J (6×n): rows 0–2 the linear velocity of the frame's
//!   origin (or of the chosen point), rows 3–5 the angular velocity, both in
//!   the base frame.
//! - Twist = [v; ω]; wrench = [f; τ] at the same point and in the same frame,
//!   so power = twistᵀ·wrench.
//! - Inside the algorithms, spatial vectors are Featherstone's (angular,
//!   linear) in base coordinates ([`spatial`]).
//!
//! # Model and Data
//!
//! A [`Model`] is built once from a URDF and never changes; a [`Data`] holds
//! every buffer the algorithms write. Algorithms are free functions
//! `algorithm(&model, &mut data, …)` whose results land in `data`; after
//! `Data::new` none of them allocates.
//!
//! ```no_run
//! use teleop_core::{Model, Data, ChainSpec, rnea::rnea};
//! let model = Model::from_urdf_file("robots/slave7.urdf", &ChainSpec::default()).unwrap();
//! let mut data = Data::new(&model);
//! let q = model.neutral_configuration();
//! let zero = nalgebra::DVector::zeros(model.nv());
//! let tau = rnea(&model, &mut data, &q, &zero, &zero);
//! ```

pub mod aba;
pub mod arm_defaults;
pub mod arm_io;
pub mod bias_acceleration;
pub mod coriolis;
pub mod crba;
pub mod data;
pub mod error;
pub mod friction;
pub mod jacobian;
pub mod jacobian_derivative;
pub mod kinematics;
pub mod kinetic_energy;
pub mod ldlt;
pub mod manipulability;
pub mod model;
pub mod opspace;
pub mod pose;
pub mod reach;
pub mod rnea;
pub mod serde_nan;
pub mod spatial;
pub mod urdf;

pub use data::Data;
pub use error::{Invalid, ModelError};
pub use model::Model;
pub use pose::{pose_error, Twist, Wrench};
pub use urdf::ChainSpec;
