//! The pair matrix: arms nobody here tuned, from `example-robot-data`, as
//! the slave against the shipped master and as the master against the
//! shipped slave, and a few third-party pairs, each run with only its URDF
//! and tip (everything else chosen from the arms, as the programs do), in
//! the circle and wall scenarios on the lock-step harness.
//!
//! `cargo run --release -p teleop-tests --bin pair-matrix` runs the whole
//! matrix and prints the table of `docs/PAIRS.md`; `tests/tests/pairs.rs`
//! runs a short form in CI.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;
use teleop_core::{ChainSpec, Model};

use crate::{peak_to_peak, repo, scenario, CoupledRun, Setup, OSCILLATION_LIMIT};

/// Free-motion tracking target: RMS of |x_m − x_s| in the circle scenario (m).
pub const TRACKING_RMS_TARGET: f64 = 5e-3;

/// An arm: a URDF and the chain in it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Arm {
    pub label: String,
    #[serde(skip)]
    pub urdf: PathBuf,
    pub tip: Option<String>,
}

impl Arm {
    pub fn new(label: &str, urdf: PathBuf, tip: Option<&str>) -> Self {
        Self {
            label: label.into(),
            urdf,
            tip: tip.map(str::to_string),
        }
    }

    pub fn load(&self) -> Result<Arc<Model>, String> {
        Model::from_urdf_file(&self.urdf, &ChainSpec::new(None, self.tip.as_deref()))
            .map(Arc::new)
            .map_err(|e| format!("{}: {e}", self.urdf.display()))
    }

    /// The shipped master and slave.
    pub fn master6() -> Self {
        Self::new("master6", repo().join("robots/master6.urdf"), None)
    }
    pub fn slave7() -> Self {
        Self::new("slave7", repo().join("robots/slave7.urdf"), None)
    }
}

/// The folder of `example-robot-data`'s robots (installed from PyPI by
/// `.ci/run`), asked of Python as the Pinocchio comparison does.
pub fn robots_dir() -> Result<PathBuf, String> {
    let out = std::process::Command::new("python3")
        .arg(repo().join("common/core/tests/pinocchio_reference.py"))
        .arg("--robots-dir")
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "example-robot-data is not installed (pip install example-robot-data): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// Every serial arm of `example-robot-data`, with the tip that makes it one
/// chain (a flange or tool link; grippers ride along as payload).
pub fn third_party_arms(dir: &Path) -> Vec<Arm> {
    let at = |p: &str| dir.join(p);
    vec![
        Arm::new(
            "panda",
            at("panda_description/urdf/panda.urdf"),
            Some("panda_hand"),
        ),
        Arm::new(
            "ur3",
            at("ur_description/urdf/ur3_robot.urdf"),
            Some("tool0"),
        ),
        Arm::new(
            "ur5",
            at("ur_description/urdf/ur5_robot.urdf"),
            Some("tool0"),
        ),
        Arm::new(
            "ur10",
            at("ur_description/urdf/ur10_robot.urdf"),
            Some("tool0"),
        ),
        Arm::new(
            "kinova j2s6s200",
            at("kinova_description/robots/kinova.urdf"),
            Some("j2s6s200_end_effector"),
        ),
        Arm::new("xarm7", at("xarm_description/urdf/xarm7.urdf"), None),
        Arm::new("z1", at("z1_description/urdf/z1.urdf"), Some("link06")),
        Arm::new(
            "so100",
            at("so_arm_description/urdf/so100.urdf"),
            Some("gripper"),
        ),
        Arm::new(
            "so101",
            at("so_arm_description/urdf/so101.urdf"),
            Some("gripper_frame_link"),
        ),
    ]
}

/// One row of the matrix.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PairRow {
    pub master: String,
    pub slave: String,
    pub master_joints: usize,
    pub slave_joints: usize,
    /// s = reach_slave / reach_master.
    pub position_scale: f64,
    /// The slave's derived translational stiffness (N/m) and its scale
    /// against the full bandwidth (1: not limited by a torque limit).
    pub slave_stiffness: f64,
    pub stiffness_scale: f64,
    /// Circle scenario: tracking RMS and largest error (m).
    pub circle_rms: f64,
    pub circle_max: f64,
    /// Wall scenario: peak contact force (N), its peak-to-peak over the hold (N).
    pub wall_peak: f64,
    pub wall_oscillation: f64,
    /// Ticks either scenario's slave torque hit a joint limit, and the
    /// largest |τ|/τ_max commanded.
    pub saturated_ticks: u64,
    pub torque_peak_fraction: f64,
    /// Why the pair did not run or stopped early (refused at start, diverged).
    pub failure: Option<String>,
}

impl PairRow {
    /// Whether every target holds: tracking ≤ 5 mm RMS, the wall held
    /// without oscillation, no divergence.
    pub fn meets_targets(&self) -> bool {
        self.failure.is_none()
            && self.circle_rms <= TRACKING_RMS_TARGET
            && self.wall_peak > 1.0
            && self.wall_oscillation < OSCILLATION_LIMIT
    }
}

/// Runs one pair in both scenarios with everything derived from the arms.
pub fn run_pair(master: &Arm, slave: &Arm) -> PairRow {
    let mut row = PairRow {
        master: master.label.clone(),
        slave: slave.label.clone(),
        ..Default::default()
    };
    let setup = match master.load().and_then(|m| {
        let s = slave.load()?;
        row.master_joints = m.nv();
        row.slave_joints = s.nv();
        Setup::from_arms(m, s)
    }) {
        Ok(s) => s,
        Err(e) => {
            row.failure = Some(e);
            return row;
        }
    };
    row.position_scale = setup.operator.mapping.scale();
    if let Ok(s) = remote_site::arm_setup::SlaveSetup::resolve(
        &setup.slave,
        &setup.remote,
        Some(&setup.slave_q0),
    ) {
        row.slave_stiffness = s.gains.impedance.stiffness[0];
        row.stiffness_scale = s.derived.map_or(1.0, |d| d.scale);
    }
    for name in ["circle", "wall"] {
        let sc = scenario(name);
        let window = sc
            .measure_window
            .unwrap_or([sc.duration - 0.5, sc.duration]);
        let s = match CoupledRun::new(setup.clone(), sc) {
            Ok(run) => run.run(),
            Err(e) => {
                row.failure = Some(e);
                return row;
            }
        };
        row.saturated_ticks += s.slave_saturated_ticks;
        row.torque_peak_fraction = row.torque_peak_fraction.max(s.slave_torque_peak_fraction);
        if let Some(f) = s.failure {
            row.failure = Some(format!("{name}: {f}"));
        }
        if name == "circle" {
            row.circle_rms = s.tracking_rms;
            row.circle_max = s.tracking_max;
        } else {
            row.wall_peak = s.contact_peak;
            row.wall_oscillation = peak_to_peak(&s.contact_series, window[0], window[1]);
        }
    }
    row
}

/// The whole matrix: every third-party arm of ≥ 6 joints as the slave
/// against master6, every arm of ≥ 5 joints as the master against slave7,
/// and the third-party pairs of [`third_party_pairs`].
pub fn matrix(dir: &Path, mut progress: impl FnMut(&PairRow)) -> Vec<PairRow> {
    let arms = third_party_arms(dir);
    let joints = |a: &Arm| a.load().map(|m| m.nv()).unwrap_or(0);
    let mut pairs: Vec<(Arm, Arm)> = Vec::new();
    for a in &arms {
        if joints(a) >= 6 {
            pairs.push((Arm::master6(), a.clone()));
        }
    }
    for a in &arms {
        if joints(a) >= 5 {
            pairs.push((a.clone(), Arm::slave7()));
        }
    }
    pairs.extend(third_party_pairs(dir));
    pairs
        .iter()
        .map(|(m, s)| {
            let row = run_pair(m, s);
            progress(&row);
            row
        })
        .collect()
}

/// Pairs with a third-party arm at both ends.
pub fn third_party_pairs(dir: &Path) -> Vec<(Arm, Arm)> {
    let arms = third_party_arms(dir);
    let get = |label: &str| {
        arms.iter()
            .find(|a| a.label == label)
            .cloned()
            .expect("a listed arm")
    };
    vec![
        (get("so101"), get("panda")),
        (get("ur5"), get("xarm7")),
        (get("z1"), get("kinova j2s6s200")),
        (get("panda"), get("ur10")),
    ]
}

/// The matrix as a Markdown table.
pub fn table(rows: &[PairRow]) -> String {
    let mut out = String::from(
        "| master → slave | joints | s | slave K (N/m) | circle RMS / max (mm) | wall peak (N) | wall p-p (N) | saturated ticks | peak τ/τ_max | targets |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let verdict = match &r.failure {
            Some(f) => format!("no: {f}"),
            None if r.meets_targets() => "met".into(),
            None => "no".into(),
        };
        out += &format!(
            "| {} → {} | {} → {} | {:.2} | {:.0} (×{:.2}) | {:.2} / {:.2} | {:.1} | {:.2} | {} | {:.2} | {} |\n",
            r.master,
            r.slave,
            r.master_joints,
            r.slave_joints,
            r.position_scale,
            r.slave_stiffness,
            r.stiffness_scale,
            r.circle_rms * 1e3,
            r.circle_max * 1e3,
            r.wall_peak,
            r.wall_oscillation,
            r.saturated_ticks,
            r.torque_peak_fraction,
            verdict
        );
    }
    out
}
