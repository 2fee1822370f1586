//! What the operator site runs its master with: the configuration's values
//! where it gives them, otherwise chosen from the two arms. The master's
//! start configuration comes from the master itself
//! ([`teleop_core::arm_defaults::start_configuration`]); the position scale
//! and the workspace boundary from the slave's shoulder and reach, which the
//! remote site says in its session-start answer:
//!
//! ```text
//! s = reach_slave / reach_master        boundary: centre = shoulder_slave, radius = 0.75 reach_slave
//! ```
//! The offset between the two start poses is the clutch's: engaging maps
//! the handle onto the slave's tool (see [`crate::mapping`]).

use std::fmt;

use nalgebra::{DVector, Vector3};
use teleop_core::arm_defaults::{self, Workspace};
use teleop_core::{Data, Invalid, Model};

use crate::config::{OperatorConfig, BOUNDARY_REACH_FRACTION};

/// Where a value came from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// The configuration file.
    Config,
    /// Chosen; the text says how.
    Chosen(String),
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Config => write!(f, "from the configuration"),
            Source::Chosen(why) => write!(f, "chosen: {why}"),
        }
    }
}

/// The master's start configuration and workspace (a Cartesian device's:
/// the `[device]` sphere; its model only names the frames).
#[derive(Clone, Debug)]
pub struct MasterArm {
    pub start: DVector<f64>,
    pub start_source: Source,
    pub workspace: Workspace,
}

impl MasterArm {
    /// The configuration's `[arm] start`, else chosen from the arm.
    pub fn resolve(model: &Model, config: &OperatorConfig) -> Result<Self, Invalid> {
        let (start, start_source) = match arm_defaults::start_or_chosen(model, &config.arm.start)? {
            (q, None) => (q, Source::Config),
            (q, Some(why)) => (q, Source::Chosen(why)),
        };
        let mut data = Data::new(model);
        let workspace = match config.arm.driver {
            teleop_site::config_file::ArmDriver::HapticRos2 => Workspace {
                shoulder: config.device.workspace_center.into(),
                reach: config.device.workspace_radius,
            },
            _ => arm_defaults::workspace(model, &mut data, &start),
        };
        Ok(Self {
            start,
            start_source,
            workspace,
        })
    }
}

/// The map between the two arms: what was set, and why.
#[derive(Clone, Debug)]
pub struct PairMap {
    pub scale_source: Source,
    pub boundary_source: Source,
}

/// What the operator knows of the slave's geometry from its session-start answer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveGeometry {
    pub workspace: Workspace,
    /// The tool's position at start (task frame, m).
    pub tool_start: Vector3<f64>,
    /// The sphere the slave follows in (m; inside its stretch).
    pub follow_center: Vector3<f64>,
    pub follow_radius: f64,
}

/// Fills the configuration's open `[mapping] position_scale` and
/// `[boundary] center`, `radius` from the slave's geometry (None: the
/// slave's gains came from a file, its reach is not known; the fallbacks of
/// [`crate::config`] stay). The boundary holds the tool's start with 5 cm
/// to spare, within the reach, and never beyond the slave's follow radius
/// (a configured radius included: the slave would refuse those targets).
pub fn map_to_slave(
    config: &mut OperatorConfig,
    master: &Workspace,
    slave: Option<&SlaveGeometry>,
) -> PairMap {
    let scale_source = match (config.mapping.position_scale, slave.map(|s| &s.workspace)) {
        (Some(_), _) => Source::Config,
        (None, Some(s)) if master.reach > 0.0 => {
            config.mapping.position_scale = Some(s.reach / master.reach); // s = reach_s / reach_m
            Source::Chosen(format!(
                "the slave's reach {:.3} m over the master's {:.3} m",
                s.reach, master.reach
            ))
        }
        (None, _) => Source::Chosen("the slave's reach is not known: the fallback".into()),
    };
    let boundary_source = match (config.boundary.center, config.boundary.radius, slave) {
        (Some(_), Some(_), None) => Source::Config,
        (center, radius, Some(g)) => {
            let s = &g.workspace;
            // Centred where the slave's follow sphere is, unless configured.
            let c = center.map_or(g.follow_center, Vector3::from);
            let start_out = (g.tool_start - c).norm() + 0.05;
            let wanted =
                radius.unwrap_or((BOUNDARY_REACH_FRACTION * s.reach).max(start_out.min(s.reach)));
            let within = g.follow_radius - (c - g.follow_center).norm();
            config.boundary.center = Some(c.into());
            config.boundary.radius = Some(wanted.min(within));
            let follows = if wanted > within {
                format!(
                    ", kept within the {:.3} m the slave follows",
                    g.follow_radius
                )
            } else {
                String::new()
            };
            match (center, radius) {
                (Some(_), Some(_)) => Source::Chosen(format!("the configuration's{follows}")),
                _ => Source::Chosen(format!(
                    "the slave's follow sphere's centre, {BOUNDARY_REACH_FRACTION} × its reach (at least its tool's start + 5 cm){follows}"
                )),
            }
        }
        (_, _, None) => Source::Chosen("the slave's workspace is not known: the fallback".into()),
    };
    PairMap {
        scale_source,
        boundary_source,
    }
}

/// Refuses a boundary that does not hold the slave's tool at its start (by
/// 1 cm): every target would be clipped away from the tool and the slave
/// would refuse to engage, forever (seen with a configured radius, and
/// before the start search kept the tip in, with a Kinova).
pub fn check_engageable(config: &OperatorConfig, slave: &SlaveGeometry) -> Result<(), Invalid> {
    let c = Vector3::from(config.boundary.center());
    let d = (slave.tool_start - c).norm();
    let r = config.boundary.radius();
    if d > r - 0.01 {
        return Err(Invalid::new(
            "boundary.radius",
            r,
            format!(
                "must hold the slave's tool, which starts {d:.3} m from the boundary's centre {:?}: no target could reach it",
                config.boundary.center()
            ),
        ));
    }
    Ok(())
}

/// The bound on the master's sampled coupling: on each task axis the
/// coupling damping over the master's lightest apparent inertia along it,
/// K_vm h / Λ_min ≤ 0.5, and the stiffness K_pm h² / Λ_min ≤ 0.1 (the joint
/// gains of the slave obey the same; beyond them the handle chatters at the
/// Nyquist rate, as measured on master6 at α = 0.012).
pub const MASTER_DAMPING_BOUND: f64 = 0.5;
pub const MASTER_STIFFNESS_BOUND: f64 = 0.1;

/// α lowered, where needed, so that the gains it derives (K_pm = α s² K_ps,
/// K_vm = α s² K_vs, rotation without s²) fit this master's apparent
/// inertia at its start within [`MASTER_DAMPING_BOUND`] and
/// [`MASTER_STIFFNESS_BOUND`]: an arm's from its model at `start`, a
/// Cartesian device's handle mass and rotational inertia from `[device]`
/// (the rotation only when it renders moments). Returns the α used and,
/// when it was lowered, the configured one. A configured α of 0 (gains
/// given by hand) is kept.
pub fn limit_alpha(
    config: &mut OperatorConfig,
    model: &Model,
    start: &DVector<f64>,
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
) -> (f64, Option<f64>) {
    if config.master.alpha <= 0.0 {
        return (config.master.alpha, None);
    }
    if config.arm.driver == teleop_site::config_file::ArmDriver::HapticRos2 {
        let d = &config.device;
        let rotation = (d.torque_limit > 0.0).then_some(d.rotational_inertia);
        let mass = d.mass;
        return limit_alpha_to(config, mass, rotation, slave_stiffness, slave_damping);
    }
    let mut data = Data::new(model);
    let Some((lv, lw)) = arm_defaults::apparent_inertia(model, &mut data, start) else {
        return (config.master.alpha, None);
    };
    let lightest = |m: &nalgebra::Matrix3<f64>| m.symmetric_eigenvalues().min();
    limit_alpha_to(
        config,
        lightest(&lv),
        Some(lightest(&lw)),
        slave_stiffness,
        slave_damping,
    )
}

/// α within the bounds for the lightest translational inertia `lv` and
/// rotational `lw` (None: no rotational coupling is rendered).
fn limit_alpha_to(
    config: &mut OperatorConfig,
    lv: f64,
    lw: Option<f64>,
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
) -> (f64, Option<f64>) {
    let alpha = config.master.alpha;
    if alpha <= 0.0 {
        return (alpha, None);
    }
    let (h, s) = (config.period.0, config.mapping.scale());
    let mut limit = f64::INFINITY;
    for i in 0..6 {
        let (lambda, s2) = if i < 3 {
            (lv, s * s)
        } else {
            match lw {
                Some(lw) => (lw, 1.0),
                None => continue,
            }
        };
        if !(lambda.is_finite() && lambda > 0.0) {
            continue;
        }
        limit = limit
            .min(MASTER_DAMPING_BOUND * lambda / (s2 * slave_damping[i] * h))
            .min(MASTER_STIFFNESS_BOUND * lambda / (s2 * slave_stiffness[i] * h * h));
    }
    if limit < alpha {
        config.master.alpha = limit;
        (limit, Some(alpha))
    } else {
        (alpha, None)
    }
}

fn list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", items.join(", "))
}

impl fmt::Display for MasterArm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "start      {} ({})",
            list(self.start.as_slice()),
            self.start_source
        )?;
        write!(
            f,
            "workspace  shoulder {} m, reach {:.3} m",
            list(self.workspace.shoulder.as_slice()),
            self.workspace.reach
        )
    }
}

impl PairMap {
    /// Two lines: the scale and the boundary in use.
    pub fn describe(&self, config: &OperatorConfig) -> String {
        format!(
            "scale      s = {:.4} ({})\nboundary   centre {}, radius {:.3} m ({})",
            config.mapping.scale(),
            self.scale_source,
            list(&config.boundary.center()),
            config.boundary.radius(),
            self.boundary_source
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slave() -> SlaveGeometry {
        SlaveGeometry {
            workspace: Workspace {
                shoulder: Vector3::new(0.0, 0.0, 0.3),
                reach: 1.0,
            },
            tool_start: Vector3::new(0.7, 0.0, 0.3),
            follow_center: Vector3::new(0.0, 0.0, 0.3),
            follow_radius: 1.0,
        }
    }

    #[test]
    fn the_derived_boundary_holds_the_tool_and_a_small_one_is_refused() {
        let master = Workspace {
            shoulder: Vector3::zeros(),
            reach: 0.5,
        };
        let mut config = OperatorConfig::default();
        map_to_slave(&mut config, &master, Some(&slave()));
        assert_eq!(config.mapping.position_scale, Some(2.0));
        // 0.75 × 1 m would leave the tool (0.7 m out) 5 cm inside: kept.
        assert!((config.boundary.radius() - 0.75).abs() < 1e-12);
        check_engageable(&config, &slave()).unwrap();
        // A tool farther out than 0.75 of the reach widens the boundary.
        let far = SlaveGeometry {
            tool_start: Vector3::new(0.9, 0.0, 0.3),
            ..slave()
        };
        let mut wide = OperatorConfig::default();
        map_to_slave(&mut wide, &master, Some(&far));
        assert!((wide.boundary.radius() - 0.95).abs() < 1e-12);
        check_engageable(&wide, &far).unwrap();
        // A configured radius that leaves the tool out: refused, naming the field.
        let mut small = OperatorConfig::default();
        small.boundary.radius = Some(0.5);
        map_to_slave(&mut small, &master, Some(&slave()));
        let err = check_engageable(&small, &slave()).unwrap_err().to_string();
        assert!(
            err.contains("boundary.radius") && err.contains("0.700 m"),
            "{err}"
        );
    }

    #[test]
    fn the_boundary_stays_inside_what_the_slave_follows() {
        let master = Workspace {
            shoulder: Vector3::zeros(),
            reach: 0.5,
        };
        // The slave stretches 0.78 m out: the derived 0.75 stays (inside) …
        let stretched = SlaveGeometry {
            follow_radius: 0.78,
            ..slave()
        };
        let mut config = OperatorConfig::default();
        map_to_slave(&mut config, &master, Some(&stretched));
        assert!((config.boundary.radius() - 0.75).abs() < 1e-12);
        // … at 0.73 m the boundary comes in to it, …
        let near = SlaveGeometry {
            follow_radius: 0.73,
            ..slave()
        };
        let mut config = OperatorConfig::default();
        let map = map_to_slave(&mut config, &master, Some(&near));
        assert!((config.boundary.radius() - 0.73).abs() < 1e-12);
        assert!(
            map.boundary_source.to_string().contains("0.730 m"),
            "{}",
            map.boundary_source
        );
        // … and a configured centre 2 cm off the shoulder and a wide radius
        // are kept within it too.
        let mut config = OperatorConfig::default();
        config.boundary.center = Some([0.02, 0.0, 0.3]);
        config.boundary.radius = Some(1.0);
        map_to_slave(&mut config, &master, Some(&near));
        assert!((config.boundary.radius() - 0.71).abs() < 1e-12);
    }
}
