//! What the remote site runs its arm with: the configuration's values where
//! it gives them, otherwise chosen from the arm itself
//! ([`teleop_core::arm_defaults`]): the start configuration, the elbow link,
//! the wrist sensor's link and the task gains. `remote-site check-config
//! --urdf FILE` prints the result; the program prints it at start.
//!
//! The derived gains aim at the closed loop of the shipped slave (slave7 as
//! tuned by hand): bandwidth √(K/M_d) = 18.3 rad/s in translation and
//! 7.7 rad/s in rotation, ζ = 1, M_d the same multiple of the arm's largest
//! apparent inertia as slave7's 3 kg and 0.5 kg·m² at its home, and the
//! stiffness lowered (same ζ) where a 2 cm and 0.1 rad error together would ask
//! a joint for more than 85 % of its torque limit with gravity.

use std::fmt;

use nalgebra::DVector;
use teleop_core::arm_defaults::{self, DerivedGains, GainTargets, Workspace};
use teleop_core::reach::StretchStop;
use teleop_core::{Data, Invalid, Model};

use crate::config::RemoteConfig;

/// The closed loop the derived gains aim at (module documentation).
pub const SHIPPED_TARGETS: GainTargets = GainTargets {
    bandwidth: [18.257_418_583_505_537, 7.745_966_692_414_834], // √(1000/3), √(30/0.5)
    damping_ratio: 1.0,
    inertia_ratio: [INERTIA_RATIO_TRANSLATION, INERTIA_RATIO_ROTATION],
    design_error: [0.02, 0.1],
    torque_fraction: 0.85,
};

/// slave7's M_d (3 kg, 0.5 kg·m²) over the largest eigenvalue of its Λ_v
/// (4.8213 kg) and Λ_ω (0.035227 kg·m²) at its home (test
/// `derived_gains_reproduce_the_shipped_tuning`).
const INERTIA_RATIO_TRANSLATION: f64 = 3.0 / 4.8213;
const INERTIA_RATIO_ROTATION: f64 = 0.5 / 0.035227;

/// The fewest joints a slave may have: it follows a 6-D pose.
pub const MIN_SLAVE_JOINTS: usize = 6;

/// Where a value came from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// The configuration file.
    Config,
    /// The caller (a test or an analysis rig).
    Given,
    /// Chosen from the arm; the text says how.
    Chosen(String),
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Config => write!(f, "from the configuration"),
            Source::Given => write!(f, "given"),
            Source::Chosen(why) => write!(f, "chosen: {why}"),
        }
    }
}

/// The impedance law's gains (eq. 4.14, 4.15): translation ×3 then rotation ×3.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImpedanceLaw {
    /// K (N/m, N·m/rad).
    pub stiffness: [f64; 6],
    /// D (N·s/m, N·m·s/rad).
    pub damping: [f64; 6],
    /// M_d (kg, kg·m²).
    pub inertia: [f64; 6],
}

/// The gains the controllers use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveGains {
    /// Impedance and ROIC.
    pub impedance: ImpedanceLaw,
    /// K_ps and K_vs of the stiffness controller (eq. 4.10), and the task
    /// gains the joint gains of position-position and hybrid come from.
    pub task_stiffness: [f64; 6],
    pub task_damping: [f64; 6],
}

/// Everything chosen for the slave arm.
#[derive(Clone, Debug)]
pub struct SlaveSetup {
    pub start: DVector<f64>,
    pub start_source: Source,
    pub elbow: String,
    pub elbow_source: Source,
    pub sensor: String,
    pub sensor_source: Source,
    pub gains: SlaveGains,
    pub gains_source: Source,
    /// The derivation, when any gain was derived.
    pub derived: Option<DerivedGains>,
    pub workspace: Workspace,
    /// Targets must lie within `follow_radius` of `follow_center` (m, base
    /// frame): inside the arm's stretch (`safety.follow_radius`,
    /// `follow_center`, else chosen).
    pub follow_center: nalgebra::Vector3<f64>,
    pub follow_radius: f64,
    pub follow_source: Source,
}

/// How far inside its stretch the slave follows (m) …
pub const FOLLOW_MARGIN: f64 = 0.02;
/// … and at least this far beyond its tool's start (m), so it can engage.
pub const FOLLOW_BEYOND_START: f64 = 0.03;

/// Whether a frame can carry the wrist sensor: on the chain after the last joint.
fn after_last_joint(model: &Model, frame: usize) -> bool {
    let f = &model.frames[frame];
    f.on_chain && f.body == Some(model.nv() - 1)
}

/// Index of a link after the last joint named like a force/torque sensor (`*ft_sensor*`).
fn named_sensor(model: &Model) -> Option<usize> {
    (0..model.frames.len())
        .find(|&k| model.frames[k].name.contains("ft_sensor") && after_last_joint(model, k))
}

fn link_names(model: &Model) -> String {
    let names: Vec<String> = model
        .frames
        .iter()
        .filter(|f| f.on_chain)
        .map(|f| format!("`{}`", f.name))
        .collect();
    names.join(", ")
}

impl SlaveSetup {
    /// Resolves the setup for `model`: `start` given by the caller, else the
    /// configuration's `[arm] start`, else chosen. Refuses an arm of fewer
    /// than six joints, names the configuration field that does not fit.
    pub fn resolve(
        model: &Model,
        config: &RemoteConfig,
        start: Option<&DVector<f64>>,
    ) -> Result<Self, Invalid> {
        let n = model.nv();
        if n < MIN_SLAVE_JOINTS {
            return Err(Invalid::new(
                "urdf",
                format!("`{}` with {n} joints from {} to {}", model.name, model.base_link, model.tip_link),
                format!("a slave needs at least {MIN_SLAVE_JOINTS} joints to follow the master's 6-D pose (a longer chain: --base / --tip)"),
            ));
        }
        let (start, start_source) = match start {
            Some(q) => (q.clone(), Source::Given),
            None => match arm_defaults::start_or_chosen(model, &config.arm.start)? {
                (q, None) => (q, Source::Config),
                (q, Some(why)) => (q, Source::Chosen(why)),
            },
        };
        let (elbow, elbow_source) = match &config.redundancy.elbow_frame {
            Some(name) => {
                if model.frame_index(name).is_none() {
                    return Err(Invalid::new(
                        "redundancy.elbow_frame",
                        format!("`{name}`"),
                        format!("must be a link of the chain: {}", link_names(model)),
                    ));
                }
                (name.clone(), Source::Config)
            }
            None => match arm_defaults::elbow_link(model, &start) {
                Some((name, d)) => (
                    name,
                    Source::Chosen(format!("{d:.3} m from the base–tip line at the start")),
                ),
                None => (
                    model.joints[n / 2].child_link.clone(),
                    Source::Chosen("the middle joint's link".into()),
                ),
            },
        };
        let (sensor, sensor_source) = match &config.arm.sensor_frame {
            Some(name) => {
                if !model
                    .frame_index(name)
                    .is_some_and(|k| after_last_joint(model, k))
                {
                    let after: Vec<String> = (0..model.frames.len())
                        .filter(|&k| after_last_joint(model, k))
                        .map(|k| format!("`{}`", model.frames[k].name))
                        .collect();
                    return Err(Invalid::new(
                        "arm.sensor_frame",
                        format!("`{name}`"),
                        format!("must be a link after the last joint: {}", after.join(", ")),
                    ));
                }
                (name.clone(), Source::Config)
            }
            None => match named_sensor(model) {
                Some(k) => (
                    model.frames[k].name.clone(),
                    Source::Chosen("the chain's link named *ft_sensor*".into()),
                ),
                None => (model.tip_link.clone(), Source::Chosen("the tip".into())),
            },
        };
        let imp = &config.impedance;
        let task = &config.stiffness;
        let all_given = imp.stiffness.is_some()
            && imp.damping.is_some()
            && imp.inertia.is_some()
            && task.stiffness.is_some()
            && task.damping.is_some();
        let derived = if all_given {
            None
        } else {
            Some(
                arm_defaults::task_gains(model, &start, &SHIPPED_TARGETS).map_err(|e| {
                    Invalid::new(
                        "impedance",
                        "derived from the arm",
                        format!("{e}: give [impedance] and [stiffness] gains in the configuration"),
                    )
                })?,
            )
        };
        let pick = |given: Option<[f64; 6]>, derived_value: fn(&DerivedGains) -> [f64; 6]| {
            given
                .unwrap_or_else(|| derived_value(derived.as_ref().expect("derived when not given")))
        };
        let inertia = pick(imp.inertia, |d| d.inertia);
        let stiffness = pick(imp.stiffness, |d| d.stiffness);
        let damping = imp.damping.unwrap_or_else(|| {
            std::array::from_fn(|i| {
                2.0 * SHIPPED_TARGETS.damping_ratio * (stiffness[i] * inertia[i]).sqrt()
                // D = 2ζ√(K M_d)
            })
        });
        let gains = SlaveGains {
            impedance: ImpedanceLaw {
                stiffness,
                damping,
                inertia,
            },
            task_stiffness: task.stiffness.unwrap_or(stiffness),
            task_damping: task.damping.unwrap_or(damping),
        };
        let gains_source = match &derived {
            None => Source::Config,
            Some(d) => {
                let mut why = format!(
                    "apparent inertia {:.2} kg, {:.3} kg·m² at the start",
                    d.apparent_inertia[0], d.apparent_inertia[1]
                );
                if let Some(j) = d.limiting_joint.filter(|_| d.scale < 1.0) {
                    why += &format!(
                        "; stiffness ×{:.2} for joint {}'s torque limit",
                        d.scale, model.joints[j].name
                    );
                }
                Source::Chosen(why)
            }
        };
        let mut data = Data::new(model);
        let workspace = arm_defaults::workspace(model, &mut data, &start);
        teleop_core::kinematics::forward_kinematics(model, &mut data, &start);
        let tool_start = data.base_from_tip.translation.vector;
        let (follow_center, follow_radius, follow_source) = match config.safety.follow_radius {
            Some(r) => {
                let c = config
                    .safety
                    .follow_center
                    .map_or(workspace.shoulder, nalgebra::Vector3::from);
                (c, r, Source::Config)
            }
            None => {
                let s = teleop_core::reach::follow_sphere(model, &start, &workspace.shoulder);
                let from_start = (tool_start - s.center).norm();
                let what = match s.stop {
                    StretchStop::JointLimit(i) => format!("{}'s limit", model.joints[i].name),
                    StretchStop::Singular => "a singularity".into(),
                    StretchStop::Unreachable => "the end of its reach".into(),
                    StretchStop::Reach => "its reach".into(),
                };
                let (d, c) = (s.direction, s.center);
                let around = if c == workspace.shoulder {
                    "the shoulder".to_string()
                } else {
                    format!("[{:.3}, {:.3}, {:.3}] m", c.x, c.y, c.z)
                };
                (
                    c,
                    (s.radius - FOLLOW_MARGIN).max(from_start + FOLLOW_BEYOND_START),
                    Source::Chosen(format!(
                        "the arm meets {what} {:.3} m from {around} towards [{:.2}, {:.2}, {:.2}], holding the tool's start orientation; {:.0} cm inside",
                        s.radius, d.x, d.y, d.z, FOLLOW_MARGIN * 100.0
                    )),
                )
            }
        };
        Ok(Self {
            start,
            start_source,
            elbow,
            elbow_source,
            sensor,
            sensor_source,
            gains,
            gains_source,
            derived,
            workspace,
            follow_center,
            follow_radius,
            follow_source,
        })
    }
}

impl SlaveSetup {
    /// Refuses a start whose tool lies outside the safety box
    /// (`safety.workspace_min`, `workspace_max`): every target would be
    /// refused and the slave would hold forever. The programs check it at
    /// start (analysis rigs start anywhere on purpose).
    pub fn check_start(&self, model: &Model, config: &RemoteConfig) -> Result<(), Invalid> {
        let mut data = Data::new(model);
        teleop_core::kinematics::forward_kinematics(model, &mut data, &self.start);
        let tool = data.base_from_tip.translation.vector;
        let (lo, hi) = (config.safety.workspace_min, config.safety.workspace_max);
        if (0..3).any(|i| !(lo[i] < tool[i] && tool[i] < hi[i])) {
            return Err(Invalid::new(
                "safety.workspace_min / workspace_max",
                format!("{lo:?} .. {hi:?}"),
                format!(
                    "must hold the tool, which starts at [{:.3}, {:.3}, {:.3}] m: every target would be refused",
                    tool.x, tool.y, tool.z
                ),
            ));
        }
        Ok(())
    }

    /// Writes every choice into `config`, so that it names them explicitly
    /// (`check-config --urdf` prints the result; an analysis keeps one
    /// gain set over many configurations).
    pub fn pin(&self, config: &mut RemoteConfig) {
        let g = &self.gains;
        config.arm.start = self.start.as_slice().to_vec();
        config.arm.sensor_frame = Some(self.sensor.clone());
        config.redundancy.elbow_frame = Some(self.elbow.clone());
        config.impedance.stiffness = Some(g.impedance.stiffness);
        config.impedance.damping = Some(g.impedance.damping);
        config.impedance.inertia = Some(g.impedance.inertia);
        config.stiffness.stiffness = Some(g.task_stiffness);
        config.stiffness.damping = Some(g.task_damping);
        config.safety.follow_radius = Some(self.follow_radius);
        config.safety.follow_center = Some(self.follow_center.into());
    }

    /// Whether the arm has a link named as a force/torque sensor (else the
    /// sensor is taken at the tip).
    pub fn has_named_sensor(model: &Model) -> bool {
        named_sensor(model).is_some()
    }
}

fn list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", items.join(", "))
}

fn six(v: &[f64; 6]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", items.join(", "))
}

impl fmt::Display for SlaveSetup {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let g = &self.gains;
        let w = &self.workspace;
        writeln!(
            f,
            "start      {} ({})",
            list(self.start.as_slice()),
            self.start_source
        )?;
        writeln!(f, "elbow      {} ({})", self.elbow, self.elbow_source)?;
        writeln!(f, "sensor     {} ({})", self.sensor, self.sensor_source)?;
        writeln!(
            f,
            "workspace  shoulder {} m, reach {:.3} m",
            list(w.shoulder.as_slice()),
            w.reach
        )?;
        writeln!(
            f,
            "follows    targets within {:.3} m of {} m ({})",
            self.follow_radius,
            list(self.follow_center.as_slice()),
            self.follow_source
        )?;
        writeln!(f, "gains      {}", self.gains_source)?;
        writeln!(f, "  impedance K   {}", six(&g.impedance.stiffness))?;
        writeln!(f, "  impedance D   {}", six(&g.impedance.damping))?;
        writeln!(f, "  impedance M_d {}", six(&g.impedance.inertia))?;
        writeln!(f, "  stiffness K_ps {}", six(&g.task_stiffness))?;
        write!(f, "  stiffness K_vs {}", six(&g.task_damping))
    }
}
