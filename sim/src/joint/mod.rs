//! The single geared joint of report §6.1.2 and its analysis.
//!
//! Block diagram (Fig. 6.1/6.2 are lost; reconstructed from eq. 6.1–6.4 and
//! 6.59–6.65, with errata 8 of docs/REPORT.md):
//! ```text
//!            θ_d ──►(+)── K_p ──►(+)──► K_T ──► NLSat ──► τ_e ─►(+)──► 1/(J_m s) ──► θ̇_m ──► 1/s ──► θ_m
//!                  ▲(−)          ▲(−) ▲(−)                      ▲(−) ▲(−) ▲(−)                      │
//!                  │        K_v θ̇_m   K_tor T_fb      K_vm θ̇_m ─┘    │    └── NLF_m(θ̇_m)            │
//!                  │                                     NLGB(T_s/n) ─┘                              │
//!                  │                                                                          θ_m/n ▼
//!                  └──────────────────────────────── θ'_m/n ◄───────── NLB (backlash, width b) ◄──────┘
//!                                                        │
//!                                       T_s = K_s (θ'_m/n − θ_L) ──► J_L θ̈_L = T_s − K_vL θ̇_L − NLF_L(θ̇_L) − T_L
//!
//! i   = K_p (θ_d − θ'_m/n) − K_v θ̇_m − K_tor T_fb      T_fb = T_s (Case 1, joint torque sensor)
//!                                                       T_fb = T_L (Case 2, wrist force/torque sensor)
//! τ_e = NLSat(K_T i)                                    (6.1, 6.29 errata 8, 6.33)
//! J_m θ̈_m = τ_e − K_vm θ̇_m − NLF_m(θ̇_m) − NLGB(T_s/n)   (6.2 errata 8: K_vm θ̇_m)
//! ```
//! Units: motor side rad, rad/s, N·m; joint side the same after the gear n;
//! current i in A, K_T in N·m/A, K_p in A/rad, K_v in A·s/rad, K_tor in A/(N·m).
//! T_L is the load torque (a disturbance opposing the joint, positive pushes
//! the joint negative).

pub mod analysis;
pub mod describing;
pub mod limit_cycle;
pub mod linear;
pub mod model;
pub mod plot;
pub mod simulate;

pub use model::JointParams;
