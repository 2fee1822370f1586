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
//!   (report eq. 4.6 / 4.13), with trace(A) = Σ ∂q̈_i/∂q̇_i by central
//!   differences of controller + forward dynamics;
//! - `converged` / `settle_s`: from a start perturbed by up to 0.08 rad per
//!   joint with the reference fixed, whether every configuration reaches
//!   1 mm and 0.01 rad within a 5 s run (and stays, at rest, for its last
//!   0.5 s), and the largest time after which the error stays inside that band;
//! - `tick_ns`: median wall time of one controller step (this machine).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{DVector, IsometryMatrix3, Rotation3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use teleop_core::{
    aba::aba, jacobian::tip_jacobian, opspace::sigma_min_from_transpose, pose_error, Data, Model,
    Wrench,
};
use teleop_sim::{Environment, FtSensorSettings, SimArmSettings};

use crate::config::{ControllerKind, RemoteConfig};
use crate::lockstep::{fixed, SlaveRig};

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
    pub converged: bool,
    pub settle_s: f64,
    pub tick_ns: f64,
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

/// Options of a Table 2 run.
#[derive(Clone, Debug)]
pub struct Options {
    pub configurations: usize,
    pub seed: u64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            configurations: 20,
            seed: 2,
        }
    }
}

/// The arm's own setup (its chosen start's gains, elbow and sensor), pinned
/// so that every configuration runs with the same gains; the wrench
/// feedback only on an arm with a sensor link of its own.
fn config_for(model: &Model) -> RemoteConfig {
    let mut cfg = RemoteConfig::default();
    if let Ok(setup) = crate::arm_setup::SlaveSetup::resolve(model, &cfg, None) {
        setup.pin(&mut cfg);
        cfg.arm.start.clear();
    }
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
fn rig(model: &Arc<Model>, kind: ControllerKind, q: &DVector<f64>) -> SlaveRig {
    let n = model.nv();
    let config = config_for(model);
    let settings = SimArmSettings {
        viscous_friction: vec![0.0; n],
        coulomb_friction: vec![0.0; n],
        sensor: config.impedance.wrench_feedback.then(|| FtSensorSettings {
            frame: config.arm.sensor_frame.clone().unwrap_or_default(),
            ..Default::default()
        }),
        ..Default::default()
    };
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

fn stiffness_along(model: &Arc<Model>, kind: ControllerKind, q: &DVector<f64>, axis: usize) -> f64 {
    let mut r = rig(model, kind, q);
    let target = r.arm.tool_pose();
    let mut f = Vector3::zeros();
    f[axis] = 5.0;
    r.arm.external_wrench = Wrench::new(f, Vector3::zeros());
    r.run(2.0, |_| Some(fixed(target)));
    let dx = r.arm.tool_pose().translation.vector - target.translation.vector;
    5.0 / dx[axis]
}

pub fn coupling_of_step(
    model: &Arc<Model>,
    kind: ControllerKind,
    q: &DVector<f64>,
    step: usize,
) -> f64 {
    let mut r = rig(model, kind, q);
    let start = r.arm.tool_pose();
    let (amount, target) = if step < 3 {
        let mut d = Vector3::zeros();
        d[step] = 0.01;
        (
            0.01,
            IsometryMatrix3::from_parts(
                Translation3::from(start.translation.vector + d),
                start.rotation,
            ),
        )
    } else {
        let mut w = Vector3::zeros();
        w[step - 3] = 0.05;
        (
            0.05,
            IsometryMatrix3::from_parts(start.translation, Rotation3::new(w) * start.rotation),
        )
    };
    let trace = r.run(1.0, |_| Some(fixed(target)));
    let kind_offset = if step < 3 { 0 } else { 3 };
    let mut peak: f64 = 0.0;
    for s in &trace {
        let d = pose_error(&s.tool_pose, &start); // motion from the start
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

/// In free space the impedance law's wrench estimate F̂_s is zero in closed
/// loop (the sensor sees −(I_t ẍ + b), removed exactly); with no sensor
/// reading in this linearisation the feedback is switched off to match.
fn mean_eigenvalue(model: &Arc<Model>, kind: ControllerKind, q: &DVector<f64>) -> f64 {
    let n = model.nv();
    let mut data = Data::new(model);
    let h = 1e-5;
    let mut trace = 0.0;
    for i in 0..n {
        let mut acc = [0.0; 2];
        for (slot, sign) in [(0, 1.0), (1, -1.0)] {
            let mut r = rig(model, kind, q);
            r.controller.config.impedance.wrench_feedback = false;
            let mut qd = DVector::zeros(n);
            // Enter hold at the current pose first (so the target is x(q)).
            r.controller.step(q, &qd, None, None, r.period);
            qd[i] = sign * h;
            let tau = r.controller.step(q, &qd, None, None, r.period).clone();
            acc[slot] = aba(model, &mut data, q, &qd, &tau)[i];
        }
        trace += (acc[0] - acc[1]) / (2.0 * h);
    }
    trace / (2.0 * n as f64)
}

/// Length of the settling run (s).
pub const SETTLE_WINDOW: f64 = 5.0;

/// (converged, settle time, controller tick times in ns) from a perturbed start.
pub fn settle(
    model: &Arc<Model>,
    kind: ControllerKind,
    q: &DVector<f64>,
    seed: u64,
) -> (bool, f64, Vec<f64>) {
    let mut r = rig(model, kind, q);
    let target = r.arm.tool_pose();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let perturbed = DVector::from_fn(q.len(), |i, _| q[i] + rng.random_range(-0.08..0.08));
    r.arm.reset(&perturbed, &DVector::zeros(q.len()));
    let mut last_outside = 0.0;
    let mut ticks = Vec::new();
    let period = r.period;
    let mut state = teleop_core::arm_io::JointState::zeros(q.len());
    let steps = (SETTLE_WINDOW / period) as usize;
    for _ in 0..steps {
        use teleop_core::arm_io::ArmIo;
        let _ = r.arm.read_state(&mut state);
        let w = r.arm.read_wrist_wrench();
        let start = Instant::now();
        let tau = r.controller.step(
            &state.q,
            &state.qd,
            w.as_ref(),
            Some(&fixed(target)),
            period,
        );
        ticks.push(start.elapsed().as_nanos() as f64);
        let _ = r.arm.write_torques(tau);
        r.arm.step(period);
        let e = pose_error(&target, &r.arm.tool_pose());
        if e.fixed_rows::<3>(0).norm() > 1e-3 || e.fixed_rows::<3>(3).norm() > 1e-2 {
            last_outside = r.arm.time;
        }
    }
    let converged = last_outside < SETTLE_WINDOW - 0.5 && r.arm.state.qd.amax() < 0.05;
    (converged, last_outside, ticks)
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
) -> Vec<(ControllerKind, Row)> {
    let configs = spread_configurations(model, options.configurations, options.seed);
    let mut out = Vec::new();
    for kind in ControllerKind::ALL {
        progress(&format!("{}: stiffness", kind.name()));
        let mut per_axis = [Vec::new(), Vec::new(), Vec::new()];
        for q in &configs {
            for (axis, values) in per_axis.iter_mut().enumerate() {
                values.push(stiffness_along(model, kind, q, axis));
            }
        }
        let stiffness_cv = per_axis.iter().map(|v| cv(v)).sum::<f64>() / 3.0;
        progress(&format!("{}: coupling", kind.name()));
        let mut coupling: f64 = 0.0;
        for q in &configs {
            for step in 0..6 {
                coupling = coupling.max(coupling_of_step(model, kind, q, step));
            }
        }
        progress(&format!("{}: eigenvalues and settling", kind.name()));
        let sigmas: Vec<f64> = configs
            .iter()
            .map(|q| mean_eigenvalue(model, kind, q))
            .collect();
        let mean = sigmas.iter().sum::<f64>() / sigmas.len() as f64;
        let (lo, hi) = sigmas
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), s| (a.min(*s), b.max(*s)));
        let mut converged = true;
        let mut settle_s: f64 = 0.0;
        let mut ticks = Vec::new();
        for (i, q) in configs.iter().enumerate() {
            let (c, t, mut tk) = settle(model, kind, q, options.seed + i as u64);
            converged &= c;
            settle_s = settle_s.max(t);
            ticks.append(&mut tk);
        }
        ticks.sort_by(|a, b| a.total_cmp(b));
        out.push((
            kind,
            Row {
                stiffness_cv,
                coupling,
                mean_eigenvalue_spread: (hi - lo) / mean.abs(),
                converged,
                settle_s,
                tick_ns: ticks[ticks.len() / 2],
            },
        ));
    }
    out
}

/// `remote-site table2`: measures the table on `model` and prints it with
/// its legend (progress on standard error); writes it as JSON to `json` too.
pub fn print_report(
    model: &Arc<Model>,
    options: &Options,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    anyhow::ensure!(
        options.configurations >= 2,
        "--configs must be at least 2 (got {})",
        options.configurations
    );
    tracing::info!(
        "measuring Table 2 on {} ({} joints), {} configurations…",
        model.name,
        model.nv(),
        options.configurations
    );
    let start = Instant::now();
    let rows = run(model, options, |msg| tracing::info!("  {msg}"));
    println!();
    println!("{:<18} {:>12} {:>9} {:>14} {:>9} {:>9} {:>9}   report: decoupled / stability / constant stiffness / complexity",
        "controller", "stiffness_cv", "coupling", "mean_eig_sprd", "converged", "settle_s", "tick_ns");
    for (kind, r) in &rows {
        let rep = report_row(*kind);
        println!(
            "{:<18} {:>12.4} {:>9.4} {:>14.4} {:>9} {:>9.3} {:>9.0}   {} / {} / {} / {}",
            kind.name(),
            r.stiffness_cv,
            r.coupling,
            r.mean_eigenvalue_spread,
            r.converged,
            r.settle_s,
            r.tick_ns,
            rep[0],
            rep[1],
            rep[2],
            rep[3]
        );
    }
    println!();
    println!("stiffness_cv: coefficient of variation across configurations of the tip stiffness along x, y, z (5 N probe, steady state), mean of the axes");
    println!("coupling: peak motion along the other axes / commanded step (1 cm along x, y, z; 0.05 rad about x, y, z), largest over steps and configurations");
    println!("mean_eig_sprd: (max − min)/|mean| of the mean eigenvalue trace(A)/2n of the closed loop linearised at rest (eq. 4.6 / 4.13)");
    println!("converged, settle_s: from a start perturbed ≤ 0.08 rad per joint, every configuration inside 1 mm / 0.01 rad and at rest for the last 0.5 s of 5 s, and the latest time the error left that band");
    println!("tick_ns: median wall time of one controller step on this machine");
    tracing::info!("done in {:.1} s", start.elapsed().as_secs_f64());
    if let Some(path) = json {
        let map: serde_json::Map<String, serde_json::Value> = rows
            .iter()
            .map(|(k, r)| {
                (
                    k.name().to_string(),
                    serde_json::to_value(r).expect("rows serialise"),
                )
            })
            .collect();
        std::fs::write(path, serde_json::to_string_pretty(&map)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
