//! The coupling condition of report eq. 3.15 between the master's gains and
//! the slave's: the Liapunov function of eq. 3.12 does not grow.

/// The outcome of the coupling check of report eq. 3.15.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coupling {
    /// α (same on every axis).
    pub alpha: f64,
    /// K_pm in use.
    pub stiffness: [f64; 6],
    /// K_vm in use.
    pub damping: [f64; 6],
}

/// Checks K_pm = α K_ps (eq. 3.15) and K_vm = α K_vs given both gain sets.
///
/// The task axes, in the order of the gains.
const AXES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

/// Why the master's gains break eq. 3.15: α and each offending axis with
/// its ratio (the master's gain over the slave's, translation over s²).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CouplingError {
    #[error("master stiffness is not a positive multiple of the slave's (report eq. 3.15, α = {alpha:.5} on x): offending axes {}", axes_list(.axes, "K_pm/K_ps"))]
    Stiffness { alpha: f64, axes: Vec<(usize, f64)> },
    #[error("master damping is not α = {alpha:.5} times the slave's (needed for L̇ ≤ 0 with relative damping): offending axes {}", axes_list(.axes, "K_vm/K_vs"))]
    Damping { alpha: f64, axes: Vec<(usize, f64)> },
    #[error("the slave's {block} gains {gains:?} are not the same on every axis, and `mapping.rotation_rpy` turns them off the master's axes: R_mapᵀ K R_map is not diagonal, so no diagonal master gain satisfies eq. 3.15 (make that block isotropic or the rotation a permutation of axes)")]
    RotatedAnisotropic {
        block: &'static str,
        gains: [f64; 3],
    },
}

/// The slave's task gains (stiffness or damping, task axes) seen in the
/// master's axes: the master's error is e_m = R_mapᵀ e (translation also
/// divided by s), so the energy ½ eᵀ K e is ½ e_mᵀ (R_mapᵀ K R_map) e_m and
/// eq. 3.15 compares the master's diagonal with R_mapᵀ K R_map. Each 3×3
/// block must stay diagonal (isotropic gains, or a rotation that permutes
/// axes); otherwise the error says which block.
pub fn in_master_axes(
    rotation: &nalgebra::Rotation3<f64>,
    gains: &[f64; 6],
) -> Result<[f64; 6], CouplingError> {
    let mut out = [0.0; 6];
    for (b, block) in ["translational", "rotational"].into_iter().enumerate() {
        let k = nalgebra::Vector3::new(gains[3 * b], gains[3 * b + 1], gains[3 * b + 2]);
        let r = rotation.matrix();
        let m = r.transpose() * nalgebra::Matrix3::from_diagonal(&k) * r; // R_mapᵀ K R_map
        let off = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .filter(|(i, j)| i != j)
            .map(|(i, j)| m[(i, j)].abs())
            .fold(0.0, f64::max);
        if off > 1e-9 * k.amax().max(f64::MIN_POSITIVE) {
            return Err(CouplingError::RotatedAnisotropic {
                block,
                gains: k.into(),
            });
        }
        for i in 0..3 {
            out[3 * b + i] = m[(i, i)];
        }
    }
    Ok(out)
}

fn axes_list(axes: &[(usize, f64)], ratio: &str) -> String {
    let items: Vec<String> = axes
        .iter()
        .map(|(i, r)| format!("{} ({ratio} = {r:.5})", AXES[*i]))
        .collect();
    items.join(", ")
}

/// Derivation (stated here because the report's proof uses absolute
/// damping, eq. 3.10–3.11, while the laws 3.4 and 4.14 damp relative
/// velocity): with L = ½α ẋ_sᵀ M_d ẋ_s + ½ ẋ_mᵀ M_m ẋ_m + ½ eᵀ K_pm e and both
/// damping terms on ẋ_m − ẋ_s, the position terms of L̇ cancel when
/// K_pm = α K_ps, and the damping terms are
/// −[ẋ_s; ẋ_m]ᵀ [[αD, −(αD + K_vm)/2], [·, K_vm]] [ẋ_s; ẋ_m], which is ≤ 0 for
/// every velocity only when K_vm = α D, giving L̇ = −α ėᵀ D ė ≤ 0.
/// Translational gains compare in the task frame: K_pm/s² against K_ps
/// (s the position scale). Errors name the offending axes.
pub fn check_coupling(
    master_stiffness: &[f64; 6],
    master_damping: &[f64; 6],
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
    position_scale: f64,
) -> Result<Coupling, CouplingError> {
    let scale = |i: usize| {
        if i < 3 {
            position_scale * position_scale
        } else {
            1.0
        }
    };
    let ratios: Vec<f64> = (0..6)
        .map(|i| master_stiffness[i] / scale(i) / slave_stiffness[i])
        .collect();
    let alpha = ratios[0];
    let bad: Vec<(usize, f64)> = (0..6)
        .filter(|&i| !(ratios[i] > 0.0 && ((ratios[i] - alpha) / alpha).abs() < 1e-6))
        .map(|i| (i, ratios[i]))
        .collect();
    if !bad.is_empty() || alpha.is_nan() || alpha <= 0.0 {
        return Err(CouplingError::Stiffness { alpha, axes: bad });
    }
    let bad_d: Vec<(usize, f64)> = (0..6)
        .map(|i| (i, master_damping[i] / scale(i) / slave_damping[i]))
        .filter(|&(_, r)| ((r - alpha) / alpha).abs() >= 1e-6 || r.is_nan())
        .collect();
    if !bad_d.is_empty() {
        return Err(CouplingError::Damping { alpha, axes: bad_d });
    }
    Ok(Coupling {
        alpha,
        stiffness: *master_stiffness,
        damping: *master_damping,
    })
}

/// K_pm and K_vm from α and the slave's gains (the inverse of [`check_coupling`]).
pub fn gains_from_alpha(
    alpha: f64,
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
    position_scale: f64,
) -> ([f64; 6], [f64; 6]) {
    let scale = |i: usize| {
        if i < 3 {
            position_scale * position_scale
        } else {
            1.0
        }
    };
    (
        std::array::from_fn(|i| alpha * slave_stiffness[i] * scale(i)),
        std::array::from_fn(|i| alpha * slave_damping[i] * scale(i)),
    )
}
