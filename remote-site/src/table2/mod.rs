//! Table 2 of the report by measurement: the five controllers in simulation
//! over configurations spread across the workspace.
//!
//! Joints are ideal (no friction), as the report assumes for Table 2.
//!
//! Columns (each measured, not looked up):
//! - `stiffness_cv`: coefficient of variation, across configurations, of the
//!   steady-state tip stiffness along x, y and z (a 5 N probe force on the
//!   tool, 2 s to settle), averaged over the three axes;
//! - `coupling`: peak motion along the other axes of the same kind divided by
//!   the commanded step, for steps of 1 cm along x, y, z and 0.05 rad about
//!   each axis (1 s each), the largest over steps and configurations;
//! - `mean_eigenvalue_spread`: (max − min)/|mean| across configurations of the
//!   mean eigenvalue σ = trace(A)/(2n) of the closed loop linearised at rest
//!   (report eq. 4.6 / 4.13);
//! - `local_stable` / `max_eigenvalue_real`: the eigenvalues of the whole
//!   linearised closed loop A (2n × 2n, state (q, q̇), reference fixed at
//!   the configuration's own tool pose, A by central differences of
//!   controller + forward dynamics) at every configuration: locally stable
//!   when every eigenvalue has a negative real part, except the n − 6 zero
//!   eigenvalues of a redundant arm's self-motion (a manifold of equilibria:
//!   moving along it changes no task error, and the laws that leave it
//!   undriven have exactly 0 there; they are counted, not judged). The
//!   worst real part over configurations is reported;
//! - `large_perturbation_converged_fraction`: a global proxy: from starts
//!   perturbed by 0.5–1 rad on every joint (random sign, inside the URDF's
//!   limits; several seeds per configuration), the fraction of runs whose
//!   tool reaches 1 mm / 0.01 rad of the fixed target and rests there for
//!   the last second of 10 s, on the arm as the report's analysis has it:
//!   no joint stops, no torque or speed limits ([`far`]), the loop at
//!   4 kHz, the controller's safety limits off. The runs that fail are
//!   classified: left the report's domain (a singular configuration along
//!   the way, or a start near a half turn), or failed inside it (stopped
//!   by the speed guard, stalled at a singular configuration, other);
//!   position-position also runs the printed law with q_D held;
//! - `converged` / `settle_s`: from a start perturbed by up to 0.08 rad per
//!   joint with the reference fixed, whether every configuration reaches
//!   1 mm and 0.01 rad within a 5 s run (and stays, at rest, for its last
//!   0.5 s), and the largest time after which the error stays inside that
//!   band. This is a local test, evidence for "Local", not for "Global";
//! - `tick_ns`: median wall time of one controller step (this machine).
//!
//! Every configuration runs one gain set: the arm's own setup at its chosen
//! start (task gains, the joint gains of position-position and hybrid, and
//! their null damping), so that the spread of σ is eq. 4.6's M(q) effect
//! alone.

pub mod far;
mod local;
pub mod model_error;
mod report;

pub use local::{
    linearisation, local_analysis, mean_eigenvalue_closed_form, report_local_matrix, rest_terms,
    sampled_linearisation, sampled_local_analysis, settle, spectrum, stiffness_mean_eigenvalue,
    unbalanced_load, SETTLE_WINDOW,
};
pub use report::print_report;

use std::sync::Arc;

use nalgebra::{DVector, IsometryMatrix3, Rotation3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use teleop_core::{
    jacobian::tip_jacobian, opspace::sigma_min_from_transpose, pose_error, Data, Model, Wrench,
};
use teleop_sim::{Environment, FtSensorSettings, SimArmSettings};

use crate::config::{ControllerKind, RemoteConfig};
use crate::lockstep::{fixed, Plant, SlaveRig};

/// `count` configurations spread over the workspace of `model`, deterministic
/// in `seed`: inside the joint limits with a margin of 0.3 rad, the tool
/// above z = 0.15 m and away from singularities (σ_min(J) > 0.05).
pub fn spread_configurations(model: &Arc<Model>, count: usize, seed: u64) -> Vec<DVector<f64>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut data = Data::new(model);
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < count && tries < 100_000 {
        tries += 1;
        let q = DVector::from_iterator(
            model.nv(),
            model.joints.iter().map(|j| {
                let (lo, hi) = teleop_core::model::finite_range(&j.limits, std::f64::consts::PI);
                let margin = (0.3f64).min(0.25 * (hi - lo));
                rng.random_range(lo + margin..=hi - margin)
            }),
        );
        tip_jacobian(model, &mut data, &q);
        let z = data.base_from_tip.translation.z;
        let jt = data.jacobian.transpose();
        if z > 0.15 && sigma_min_from_transpose(&jt) > 0.05 {
            out.push(q);
        }
    }
    out
}

/// One row of the table.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Row {
    pub stiffness_cv: f64,
    pub coupling: f64,
    pub mean_eigenvalue_spread: f64,
    pub local_stable: bool,
    pub max_eigenvalue_real: f64,
    /// The sampled loop's worst rate ln|λ|/T (1/s) over configurations,
    /// with the wrist wrench fed back a tick late as the runs have it
    /// ([`sampled_local_analysis`]); `local_stable` needs it below 0 too.
    pub sampled_max_rate: f64,
    /// The largest share of a unit tip load's joint torque that no rest
    /// balances, over configurations ([`unbalanced_load`]): above
    /// [`NO_EQUILIBRIUM_ABOVE`] the
    /// law has no equilibrium under a general load (hybrid, errata 16) and
    /// `stiffness_cv` is read while the arm creeps.
    pub unbalanced_load: f64,
    pub large_perturbation_converged_fraction: f64,
    /// Runs from far that failed after leaving the report's domain
    /// ([`far`]: σ_min(J) < 0.02 along the way, or a start rotated more
    /// than 0.9π from the target).
    pub large_perturbation_left_domain: usize,
    /// Runs from far that failed inside it: stopped by the simulator's speed
    /// guard (a joint past 100 rad/s), stopped away from the target at a
    /// singular configuration (σ_min(J) < 0.02), or otherwise (stopped
    /// elsewhere, or still moving after 10 s).
    pub large_perturbation_speed_guard: usize,
    pub large_perturbation_singular_stalls: usize,
    pub large_perturbation_other_failures: usize,
    /// Position-position only: the same far starts under the report's law
    /// for a fixed target, q_D held at the configuration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub large_perturbation_fixed_joint_target: Option<far::FarCounts>,
    pub converged: bool,
    pub settle_s: f64,
    pub tick_ns: f64,
    /// Stiffness and coupling measured the same way on MuJoCo, same
    /// configurations (`--driver mujoco`); absent from the JSON otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mujoco: Option<PlantRow>,
    /// The columns on plants off the controllers' model (`--model-error`),
    /// by error; absent from the JSON otherwise.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub model_error: std::collections::BTreeMap<&'static str, model_error::ErrorRow>,
}

/// Above this [`Row::unbalanced_load`] a law has no rest under a general
/// tip load.
pub const NO_EQUILIBRIUM_ABOVE: f64 = 1e-3;

impl Row {
    /// Whether every tip load has a rest (to first order) at every
    /// configuration: the stiffness column is then a steady state's.
    pub fn has_equilibrium(&self) -> bool {
        self.unbalanced_load <= NO_EQUILIBRIUM_ABOVE
    }
}

/// What the report's Table 2 says, for comparison.
pub fn report_row(kind: ControllerKind) -> [&'static str; 4] {
    match kind {
        ControllerKind::PositionPosition => ["No", "Global", "No", "Low"],
        ControllerKind::Hybrid => ["No", "Local", "No", "Moderate"],
        ControllerKind::Stiffness => ["No", "Global", "Yes", "Moderate"],
        ControllerKind::Impedance => ["Yes", "Global", "Yes", "High"],
        ControllerKind::Roic => ["Approximately", "Local", "Yes", "Moderate"],
    }
}

/// Which of the stiffness and coupling verdicts this project measures
/// (docs/REPORT.md) `rows` (controller, stiffness cv, coupling) break:
/// constant stiffness for stiffness, impedance and ROIC (cv < 0.05), not
/// for position-position and hybrid (cv > 0.2); a decoupled transient for
/// impedance alone (coupling < 0.05, and position-position, hybrid and
/// stiffness more than 4 × its). Empty when all hold.
pub fn broken_verdicts(rows: &[(ControllerKind, f64, f64)]) -> Vec<String> {
    use ControllerKind::*;
    let Some(im_coupling) = rows.iter().find(|r| r.0 == Impedance).map(|r| r.2) else {
        return vec!["no impedance row".into()];
    };
    let mut broken = Vec::new();
    for (k, cv, coupling) in rows {
        let constant = matches!(k, Stiffness | Impedance | Roic);
        if constant && *cv >= 0.05 {
            broken.push(format!("{}: stiffness cv {cv} is not < 0.05", k.name()));
        }
        if !constant && *cv <= 0.2 {
            broken.push(format!("{}: stiffness cv {cv} is not > 0.2", k.name()));
        }
        if *k == Impedance && *coupling >= 0.05 {
            broken.push(format!("impedance: coupling {coupling} is not < 0.05"));
        }
        if matches!(k, PositionPosition | Hybrid | Stiffness) && *coupling <= 4.0 * im_coupling {
            broken.push(format!(
                "{}: coupling {coupling} is not > 4 × impedance's {im_coupling}",
                k.name()
            ));
        }
    }
    broken
}

/// Options of a Table 2 run.
#[derive(Clone, Debug)]
pub struct Options {
    pub configurations: usize,
    pub seed: u64,
    /// Large-perturbation starts per configuration.
    pub large_perturbations: usize,
    /// Also measure stiffness and coupling on MuJoCo, compiling this URDF.
    pub mujoco: Option<UrdfText>,
    /// Also measure stiffness, coupling and stability on plants off the model.
    pub model_errors: Vec<model_error::ModelError>,
    /// Feed the wrist wrench back in impedance and ROIC (the project's
    /// amended laws, errata 3) [true]; false: the laws as printed.
    pub wrench_feedback: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            configurations: 20,
            seed: 2,
            large_perturbations: 4,
            mujoco: None,
            model_errors: Vec::new(),
            wrench_feedback: true,
        }
    }
}

/// The arm's own setup (its chosen start's gains, elbow and sensor) and the
/// joint gains and null damping derived there, pinned so that every
/// configuration runs with the same gains; the wrench feedback only on an
/// arm with a sensor link of its own.
pub fn config_for(model: &Arc<Model>) -> RemoteConfig {
    let mut cfg = RemoteConfig::default();
    if let Ok(setup) = crate::arm_setup::SlaveSetup::resolve(model, &cfg, None) {
        setup.pin(&mut cfg);
        if let Ok(c) =
            crate::controller::SlaveController::new(model.clone(), cfg.clone(), &setup.start)
        {
            let (k, d) = c.joint_gains();
            cfg.joint.stiffness = k.as_slice().to_vec();
            cfg.joint.damping = d.as_slice().to_vec();
            cfg.redundancy.null_joint_damping = Some(c.null_joint_damping());
        }
        cfg.arm.start.clear();
    }
    // The laws alone, as the report studies them: its configurations span
    // the workspace, beyond where the programs' slave follows, and the
    // joint-limit hold (a safety layer under every law) is off.
    cfg.safety.follow_radius = Some(10.0);
    cfg.safety.limit_hold = false;
    if !crate::arm_setup::SlaveSetup::has_named_sensor(model) {
        cfg.impedance.wrench_feedback = false;
    }
    cfg
}

/// The report's Table 2 assumes rigid bodies with ideal actuators (§4.7):
/// the simulated joints here have no friction. (With the URDF's 0.1 N·m·s/rad
/// of uncompensated viscous friction, near-singular configurations show
/// large cross-axis rotation even under impedance control: friction is
/// unmodelled dynamics, the subject of report §6.)
pub fn rig(
    model: &Arc<Model>,
    config: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> SlaveRig {
    let config = config.clone();
    let settings = ideal_arm(model.nv(), &config);
    SlaveRig::with_arm_settings(
        model.clone(),
        config,
        kind,
        q,
        Environment::default(),
        settings,
    )
    .expect("a rig for a validated model")
}

/// The simulated arm of Table 2's rigs: `n` joints without friction, a
/// wrist sensor at the configured frame when the wrench is fed back.
fn ideal_arm(n: usize, config: &RemoteConfig) -> SimArmSettings {
    SimArmSettings {
        viscous_friction: vec![0.0; n],
        coulomb_friction: vec![0.0; n],
        sensor: config.impedance.wrench_feedback.then(|| FtSensorSettings {
            frame: config.arm.sensor_frame.clone().unwrap_or_default(),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// The steady-state tip stiffness along `axis` of the rig's controller
/// on its plant: a 5 N probe on the tool, 2 s to settle.
pub fn stiffness_on<A: Plant>(r: SlaveRig<A>, axis: usize) -> f64 {
    stiffness_after(r, axis, 0.0)
}

/// Peak motion along the other axes of the same kind over the commanded
/// step `step` (0–2: 1 cm along x, y, z; 3–5: 0.05 rad about them), 1 s.
pub fn coupling_on<A: Plant>(r: SlaveRig<A>, step: usize) -> f64 {
    coupling_after(r, step, 0.0)
}

/// The tool's pose after `settle` s holding its start pose as target (the
/// start itself when `settle` is 0): where a plant off its model rests.
fn settled<A: Plant>(r: &mut SlaveRig<A>, settle: f64) -> IsometryMatrix3<f64> {
    let target = r.arm.tool_pose();
    if settle > 0.0 {
        r.run(settle, |_| Some(fixed(target)));
    }
    r.arm.tool_pose()
}

/// [`stiffness_on`] measured from the rest after `settle` s: 5 N over the
/// displacement from there. NaN when the simulation failed.
fn stiffness_after<A: Plant>(mut r: SlaveRig<A>, axis: usize, settle: f64) -> f64 {
    let target = r.arm.tool_pose();
    let rest = settled(&mut r, settle);
    let mut f = Vector3::zeros();
    f[axis] = 5.0;
    r.arm.set_probe(Wrench::new(f, Vector3::zeros()));
    r.run(2.0, |_| Some(fixed(target)));
    if r.arm.failure().is_some() {
        return f64::NAN;
    }
    let dx = r.arm.tool_pose().translation.vector - rest.translation.vector;
    5.0 / dx[axis]
}

/// [`coupling_on`] after `settle` s: the step commanded from the target,
/// the motion measured from the rest. NaN when the simulation failed.
fn coupling_after<A: Plant>(mut r: SlaveRig<A>, step: usize, settle: f64) -> f64 {
    let start = r.arm.tool_pose();
    let rest = settled(&mut r, settle);
    let (amount, target) = step_target(&start, step);
    let trace = r.run(1.0, |_| Some(fixed(target)));
    if r.arm.failure().is_some() {
        return f64::NAN;
    }
    let kind_offset = if step < 3 { 0 } else { 3 };
    let mut peak: f64 = 0.0;
    for s in &trace {
        let d = pose_error(&s.tool_pose, &rest); // motion from the rest
        let mut cross = 0.0;
        for k in 0..3 {
            if kind_offset + k != step {
                cross += d[kind_offset + k].powi(2);
            }
        }
        peak = peak.max(cross.sqrt());
    }
    peak / amount
}

/// Step `step` from `start` (0–2: 1 cm along x, y, z; 3–5: 0.05 rad
/// about them): its size and the target.
fn step_target(start: &IsometryMatrix3<f64>, step: usize) -> (f64, IsometryMatrix3<f64>) {
    if step < 3 {
        let mut d = Vector3::zeros();
        d[step] = 0.01;
        let at = Translation3::from(start.translation.vector + d);
        (0.01, IsometryMatrix3::from_parts(at, start.rotation))
    } else {
        let mut w = Vector3::zeros();
        w[step - 3] = 0.05;
        let turned = Rotation3::new(w) * start.rotation;
        (0.05, IsometryMatrix3::from_parts(start.translation, turned))
    }
}

/// The arm's URDF as MuJoCo reads it, for Table 2 on MuJoCo.
#[derive(Clone, Debug)]
pub struct UrdfText {
    pub text: String,
    /// Where it came from (named in errors).
    pub origin: String,
}

/// As [`rig`] on MuJoCo: the same configuration, ideal joints (no
/// friction), a wrist sensor when the wrench feedback is on, no scene.
#[cfg(feature = "mujoco")]
pub fn mujoco_rig(
    model: &Arc<Model>,
    urdf: &UrdfText,
    config: &RemoteConfig,
    kind: ControllerKind,
    q: &DVector<f64>,
) -> Result<SlaveRig<teleop_sim::mujoco::MujocoArm>, String> {
    use teleop_sim::mujoco::{MujocoArm, MujocoSettings};
    let n = model.nv();
    let settings = MujocoSettings {
        sensor_frame: config
            .impedance
            .wrench_feedback
            .then(|| config.arm.sensor_frame.clone().unwrap_or_default()),
        viscous_friction: vec![0.0; n],
        coulomb_friction: vec![0.0; n],
        ..Default::default()
    };
    let arm = MujocoArm::new(
        model.clone(),
        &urdf.text,
        &urdf.origin,
        settings,
        &Environment::default(),
        q,
        config.controller.period,
    )
    .map_err(|e| e.to_string())?;
    let zeros = vec![0.0; n];
    SlaveRig::on_plant(arm, model.clone(), config.clone(), kind, q, &zeros, &zeros)
        .map_err(|e| e.to_string())
}

/// Table 2's stiffness and coupling columns over `configs`, each run on a
/// fresh rig from `rig_at` (the stiffness along x, y, z; the six steps).
pub fn plant_row<A: Plant>(
    configs: &[DVector<f64>],
    mut rig_at: impl FnMut(&DVector<f64>) -> anyhow::Result<SlaveRig<A>>,
) -> anyhow::Result<PlantRow> {
    let mut per_axis = [Vec::new(), Vec::new(), Vec::new()];
    let mut coupling: f64 = 0.0;
    for q in configs {
        for (axis, values) in per_axis.iter_mut().enumerate() {
            values.push(stiffness_on(rig_at(q)?, axis));
        }
        for step in 0..6 {
            coupling = coupling.max(coupling_on(rig_at(q)?, step));
        }
    }
    Ok(PlantRow {
        stiffness_cv: per_axis.iter().map(|v| cv(v)).sum::<f64>() / 3.0,
        coupling,
    })
}

/// [`plant_row`] on MuJoCo ([`mujoco_rig`]).
#[cfg(feature = "mujoco")]
pub fn mujoco_row(
    model: &Arc<Model>,
    urdf: &UrdfText,
    cfg: &RemoteConfig,
    kind: ControllerKind,
    configs: &[DVector<f64>],
) -> anyhow::Result<PlantRow> {
    plant_row(configs, |q| {
        mujoco_rig(model, urdf, cfg, kind, q).map_err(anyhow::Error::msg)
    })
}

#[cfg(not(feature = "mujoco"))]
fn mujoco_row(
    _: &Arc<Model>,
    _: &UrdfText,
    _: &RemoteConfig,
    _: ControllerKind,
    _: &[DVector<f64>],
) -> anyhow::Result<PlantRow> {
    anyhow::bail!(
        "table2 --driver mujoco: this remote-site was built without the `mujoco` feature; \
         build it with `cargo build -p remote-site --features mujoco` (README, \"The slave in MuJoCo\")"
    )
}

/// Table 2's stiffness and coupling columns on a second plant.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PlantRow {
    pub stiffness_cv: f64,
    pub coupling: f64,
}

fn cv(values: &[f64]) -> f64 {
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
    var.sqrt() / mean.abs()
}

/// Measures the table; `progress` receives a line per controller and stage.
pub fn run(
    model: &Arc<Model>,
    options: &Options,
    mut progress: impl FnMut(&str),
) -> anyhow::Result<Vec<(ControllerKind, Row)>> {
    let configs = spread_configurations(model, options.configurations, options.seed);
    let mut cfg = config_for(model);
    // The printed laws (no wrist wrench fed back, errata 3) on request.
    cfg.impedance.wrench_feedback &= options.wrench_feedback;
    let mut out = Vec::new();
    for kind in ControllerKind::ALL {
        progress(&format!("{}: stiffness and coupling", kind.name()));
        let sim = plant_row(&configs, |q| Ok(rig(model, &cfg, kind, q)))?;
        let mujoco = match &options.mujoco {
            Some(urdf) => {
                progress(&format!(
                    "{}: stiffness and coupling on MuJoCo",
                    kind.name()
                ));
                Some(mujoco_row(model, urdf, &cfg, kind, &configs)?)
            }
            None => None,
        };
        progress(&format!("{}: linearised closed loop", kind.name()));
        let local: Vec<(f64, usize, f64)> = configs
            .iter()
            .map(|q| local_analysis(model, &cfg, kind, q))
            .collect();
        let sampled_max_rate = configs
            .iter()
            .map(|q| sampled_local_analysis(model, &cfg, kind, q))
            .fold(f64::MIN, f64::max);
        let unbalanced = configs
            .iter()
            .map(|q| unbalanced_load(model, &cfg, kind, q))
            .fold(0.0, f64::max);
        let sigmas: Vec<f64> = local.iter().map(|l| l.2).collect();
        let max_eigenvalue_real = local.iter().map(|l| l.0).fold(f64::MIN, f64::max);
        let mean = sigmas.iter().sum::<f64>() / sigmas.len() as f64;
        let (lo, hi) = sigmas
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), s| (a.min(*s), b.max(*s)));
        progress(&format!(
            "{}: settling from small perturbations",
            kind.name()
        ));
        let mut converged = true;
        let mut settle_s: f64 = 0.0;
        let mut ticks = Vec::new();
        for (i, q) in configs.iter().enumerate() {
            let (c, t, mut tk) = settle(model, &cfg, kind, q, options.seed + i as u64);
            converged &= c;
            settle_s = settle_s.max(t);
            ticks.append(&mut tk);
        }
        progress(&format!(
            "{}: {} runs from large perturbations",
            kind.name(),
            configs.len() * options.large_perturbations
        ));
        let laws: &[far::JointTarget] = if kind == ControllerKind::PositionPosition {
            &[far::JointTarget::FollowsTask, far::JointTarget::Fixed]
        } else {
            &[far::JointTarget::FollowsTask]
        };
        let mut counts = [far::FarCounts::default(); 2];
        for (law, count) in laws.iter().zip(&mut counts) {
            for (i, q) in configs.iter().enumerate() {
                for j in 0..options.large_perturbations {
                    let seed = options.seed * 1000 + (i * options.large_perturbations + j) as u64;
                    count.add(&far::converges_from_far(model, &cfg, kind, q, seed, *law));
                }
            }
        }
        let far = counts[0];
        let mut model_error = std::collections::BTreeMap::new();
        for e in &options.model_errors {
            progress(&format!(
                "{}: stiffness, coupling and rest with the plant off the model ({})",
                kind.name(),
                e.name()
            ));
            let row = model_error::error_row(model, &cfg, kind, &configs, *e, options.seed);
            model_error.insert(e.name(), row);
        }
        ticks.sort_by(|a, b| a.total_cmp(b));
        out.push((
            kind,
            Row {
                stiffness_cv: sim.stiffness_cv,
                coupling: sim.coupling,
                mean_eigenvalue_spread: (hi - lo) / mean.abs(),
                local_stable: max_eigenvalue_real < 0.0 && sampled_max_rate < 0.0,
                max_eigenvalue_real,
                sampled_max_rate,
                unbalanced_load: unbalanced,
                large_perturbation_converged_fraction: far.converged_fraction(),
                large_perturbation_left_domain: far.left_domain,
                large_perturbation_speed_guard: far.speed_guard,
                large_perturbation_singular_stalls: far.singular_stalls,
                large_perturbation_other_failures: far.other,
                large_perturbation_fixed_joint_target: (laws.len() > 1).then_some(counts[1]),
                converged,
                settle_s,
                tick_ns: ticks[ticks.len() / 2],
                mujoco,
                model_error,
            },
        ));
    }
    Ok(out)
}
