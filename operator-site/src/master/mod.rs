//! The operator site's control laws (report §3): the probe-method master,
//! the map between the dissimilar workspaces, the coupling's gain check of
//! eq. 3.15, and adaptive impedance (§3.3).
//!
//! - [`probe`]: τ_m = J_mᵀ (F_r + F_c + F_b) + τ_grav (3.1–3.8), the master
//!   port of the passivity layer.
//! - [`mapping`]: task = s R_map · master + offset, clutch re-indexing.
//! - [`coupling`]: K_pm = α s² K_ps under the map's rotation (3.15).
//! - [`adaptive`]: the hand's stiffness estimated at the handle and given
//!   to the slave, paid from an energy tank.

pub mod adaptive;
pub mod coupling;
pub mod mapping;
pub mod probe;

pub use mapping::TaskMap;
pub use probe::{MappedSlave, MasterStatus, ProbeMaster, MASTER_KEPT_VISCOUS};
