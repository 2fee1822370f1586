//! Every buffer the algorithms write, created once from a [`Model`].
//!
//! Results land here (Pinocchio's `Data`): after `rnea(&model, &mut data, …)`
//! the torque is in `data.tau`, after `crba` the inertia in `data.mass_matrix`,
//! and so on. Nothing here is resized after [`Data::new`].

use nalgebra::{DMatrix, DVector, IsometryMatrix3, Matrix6, Matrix6xX, MatrixXx6, Vector6};

use crate::spatial::{Force, Inertia, Motion};
use crate::Model;

/// Scratch and result buffers for one [`Model`].
#[derive(Clone, Debug)]
pub struct Data {
    /// Pose of each body frame in the base frame (forward kinematics).
    pub base_from_body: Vec<IsometryMatrix3<f64>>,
    /// Pose of the tip frame in the base frame.
    pub base_from_tip: IsometryMatrix3<f64>,
    /// Joint motion subspace S_i in base coordinates at the base origin,
    /// (angular, linear) (Featherstone 2008, §3.5).
    pub motion_subspace: Vec<Motion>,
    /// Each body's spatial inertia in base coordinates about the base origin.
    pub body_inertia: Vec<Inertia>,
    /// Body spatial velocities V_i (base coordinates).
    pub velocity: Vec<Motion>,
    /// Body spatial accelerations A_i (base coordinates).
    pub acceleration: Vec<Motion>,
    /// Net spatial force transmitted across each joint (RNEA).
    pub force: Vec<Force>,
    /// Composite inertia of the subtree from body i to the tip (CRBA).
    pub composite_inertia: Vec<Inertia>,

    /// Joint torques τ from the last RNEA call (report eq. 2.1), n.
    pub tau: DVector<f64>,
    /// Gravity torque g(q), n.
    pub gravity_torque: DVector<f64>,
    /// Coriolis and centrifugal torque C(q, q̇) q̇, n.
    pub coriolis_torque: DVector<f64>,
    /// Nonlinear effects h = C(q, q̇) q̇ + g(q), n.
    pub nonlinear_effects: DVector<f64>,
    /// Joint-space inertia M(q), n×n (report eq. 2.1).
    pub mass_matrix: DMatrix<f64>,
    /// Coriolis matrix C(q, q̇) with Ṁ − 2C skew-symmetric, n×n.
    pub coriolis_matrix: DMatrix<f64>,
    /// Tip Jacobian J(q), 6×n: rows 0–2 linear velocity of the tip origin,
    /// rows 3–5 angular velocity, both in the base frame.
    pub jacobian: Matrix6xX<f64>,
    /// Tip bias acceleration J̇(q, q̇) q̇, (linear, angular) in the base frame.
    pub bias_acceleration: Vector6<f64>,
    /// Joint accelerations q̈ from forward dynamics, n.
    pub qdd: DVector<f64>,

    /// Operational-space inertia Λ = (J M⁻¹ Jᵀ)⁻¹, regularised near
    /// singularities (report eq. 2.2, M_x).
    pub lambda: Matrix6<f64>,
    /// Λ⁻¹ = J M⁻¹ Jᵀ, unregularised.
    pub lambda_inv: Matrix6<f64>,
    /// M⁻¹ Jᵀ, n×6 (NaN when neither J̄ nor N was asked of the
    /// operational-space bundle: see `OpSpaceSettings`).
    pub minv_jt: MatrixXx6<f64>,
    /// Dynamically consistent inverse J̄ = M⁻¹ Jᵀ Λ, n×6 (report eq. 2.13).
    pub jbar: MatrixXx6<f64>,
    /// Torque null-space projector N = I − Jᵀ J̄ᵀ, n×n (report eq. 2.11, errata 4).
    pub nullspace: DMatrix<f64>,
    /// Operational-space Coriolis/centrifugal force μ = Λ (J M⁻¹ C q̇ − J̇ q̇)
    /// (report eq. 2.2, C_x ẋ term, errata 1).
    pub opspace_coriolis: Vector6<f64>,
    /// Operational-space gravity force p = J̄ᵀ g.
    pub opspace_gravity: Vector6<f64>,
    /// Smallest singular value of J (NaN when not requested, see `OpSpaceSettings::sigma_min`).
    pub jacobian_sigma_min: f64,
    /// Whether Λ was regularised on the last call (an eigenvalue of Λ⁻¹ below the threshold).
    pub lambda_regularised: bool,

    // Scratch.
    /// M = L D Lᵀ, packed as `ldlt::factor` leaves it.
    pub(crate) mass_factor: DMatrix<f64>,
    /// L⁻¹ Jᵀ with the L of `mass_factor`, n×6.
    pub(crate) l_inv_jt: MatrixXx6<f64>,
    pub(crate) jacobian_t: MatrixXx6<f64>,
    pub(crate) aba_inertia: Vec<Matrix6<f64>>,
    pub(crate) aba_bias: Vec<Vector6<f64>>,
    pub(crate) aba_u: Vec<Vector6<f64>>,
    pub(crate) aba_d: Vec<f64>,
    pub(crate) aba_torque: Vec<f64>,
    pub(crate) aba_c: Vec<Motion>,
    pub(crate) subspace_dot: Vec<Motion>,
    pub(crate) composite_b: Vec<Matrix6<f64>>,
}

impl Data {
    /// Allocates every buffer for `model`. The only allocation the algorithms ever cause.
    pub fn new(model: &Model) -> Self {
        let n = model.nv();
        Self {
            base_from_body: vec![IsometryMatrix3::identity(); n],
            base_from_tip: IsometryMatrix3::identity(),
            motion_subspace: vec![Motion::ZERO; n],
            body_inertia: vec![Inertia::ZERO; n],
            velocity: vec![Motion::ZERO; n],
            acceleration: vec![Motion::ZERO; n],
            force: vec![Force::ZERO; n],
            composite_inertia: vec![Inertia::ZERO; n],
            tau: DVector::zeros(n),
            gravity_torque: DVector::zeros(n),
            coriolis_torque: DVector::zeros(n),
            nonlinear_effects: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            coriolis_matrix: DMatrix::zeros(n, n),
            jacobian: Matrix6xX::zeros(n),
            bias_acceleration: Vector6::zeros(),
            qdd: DVector::zeros(n),
            lambda: Matrix6::zeros(),
            lambda_inv: Matrix6::zeros(),
            minv_jt: MatrixXx6::zeros(n),
            jbar: MatrixXx6::zeros(n),
            nullspace: DMatrix::identity(n, n),
            opspace_coriolis: Vector6::zeros(),
            opspace_gravity: Vector6::zeros(),
            jacobian_sigma_min: 0.0,
            lambda_regularised: false,
            mass_factor: DMatrix::zeros(n, n),
            l_inv_jt: MatrixXx6::zeros(n),
            jacobian_t: MatrixXx6::zeros(n),
            aba_inertia: vec![Matrix6::zeros(); n],
            aba_bias: vec![Vector6::zeros(); n],
            aba_u: vec![Vector6::zeros(); n],
            aba_d: vec![0.0; n],
            aba_torque: vec![0.0; n],
            aba_c: vec![Motion::ZERO; n],
            subspace_dot: vec![Motion::ZERO; n],
            composite_b: vec![Matrix6::zeros(); n],
        }
    }

    /// Number of joints this Data was made for.
    pub fn nv(&self) -> usize {
        self.tau.len()
    }
}
