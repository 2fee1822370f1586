//! `teleop-model`: inspect, evaluate and time a robot model from a URDF.
//!
//! Usage:
//!   teleop-model inspect robots/slave7.urdf
//!   echo '{"q":[0,0,0,-1.5,0,1.5,0]}' | teleop-model eval robots/slave7.urdf
//!   teleop-model bench robots/slave7.urdf

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use nalgebra::DVector;
use rand::SeedableRng;
use serde::Deserialize;
use teleop_core::{
    aba::forward_dynamics,
    crba::crba,
    jacobian::tip_jacobian,
    kinematics::forward_kinematics,
    opspace::{operational_space, OpSpaceSettings},
    rnea::{coriolis_torque, gravity_torque, rnea},
    ChainSpec, Data, Model,
};

#[derive(Parser, Debug)]
#[command(
    name = "teleop-model",
    version,
    about = "Inspect, evaluate and time a serial-arm model built from a URDF",
    long_about = "Builds the serial chain from --base to --tip of a URDF (fixed joints merged, \
                  off-chain links carried as payload of the body they hang from) and inspects it, \
                  evaluates kinematics and dynamics for joint states read from stdin, or times the \
                  rigid-body algorithms. Units are SI; joint order is base to tip."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Debug)]
struct RobotArgs {
    /// URDF file of the robot.
    urdf: PathBuf,
    /// Base link of the chain [default: the URDF's root link].
    #[arg(long)]
    base: Option<String>,
    /// Tip link of the chain [default: the only leaf below the base].
    #[arg(long)]
    tip: Option<String>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print the chain: joints with type, axis and limits, masses, payload, tip pose at q = 0.
    Inspect(RobotArgs),
    /// Read JSON lines {"q":[..],"qd":[..],"qdd":[..]} on stdin (qd, qdd default to zero)
    /// and write one JSON line each with tip_pose (4×4 row-major, base frame),
    /// jacobian (6×n, rows: linear velocity then angular velocity, base frame),
    /// mass_matrix (n×n), rnea (τ), gravity (g) and coriolis (C q̇). A bad line gets
    /// {"line":N,"error":"…"} and the next line is read.
    Eval(RobotArgs),
    /// Time the rigid-body algorithms over random configurations and print one JSON line
    /// of median nanoseconds per call.
    Bench {
        #[command(flatten)]
        robot: RobotArgs,
        /// Total time budget in seconds (the run stays within it).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
    },
}

fn load(args: &RobotArgs) -> Result<Model> {
    let spec = ChainSpec::new(args.base.as_deref(), args.tip.as_deref());
    Model::from_urdf_file(&args.urdf, &spec).with_context(|| format!("loading {:?}", args.urdf))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Inspect(args) => inspect(&load(&args)?),
        Command::Eval(args) => eval(&load(&args)?),
        Command::Bench { robot, seconds } => bench(&load(&robot)?, seconds),
    }
}

fn fmt_limit(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "none".to_string()
    }
}

fn inspect(model: &Model) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "robot {:?}: chain {:?} → {:?}, {} joints",
        model.name,
        model.base_link,
        model.tip_link,
        model.nv()
    )?;
    writeln!(
        out,
        "gravity (m/s², base frame): {:?}",
        model.gravity.as_slice()
    )?;
    writeln!(out)?;
    writeln!(
        out,
        "{:>2}  {:<24} {:<10} {:<22} {:>9} {:>9} {:>9} {:>9} {:>9}  {:<20}",
        "#",
        "joint",
        "type",
        "axis",
        "lower",
        "upper",
        "velocity",
        "effort",
        "mass kg",
        "body link"
    )?;
    for (i, (j, b)) in model.joints.iter().zip(&model.bodies).enumerate() {
        let a = j.axis;
        writeln!(
            out,
            "{:>2}  {:<24} {:<10} {:<22} {:>9} {:>9} {:>9} {:>9} {:>9.4}  {:<20}",
            i,
            j.name,
            j.kind.name(),
            format!("({:.3}, {:.3}, {:.3})", a.x, a.y, a.z),
            fmt_limit(j.limits.lower),
            fmt_limit(j.limits.upper),
            fmt_limit(j.limits.velocity),
            fmt_limit(j.limits.effort),
            b.inertia.mass,
            j.child_link
        )?;
    }
    writeln!(out)?;
    writeln!(out, "moving mass: {:.4} kg", model.moving_mass())?;
    if model.payloads.is_empty() {
        writeln!(out, "payload from off-chain links: none")?;
    } else {
        writeln!(out, "payload from off-chain links:")?;
        for p in &model.payloads {
            let locked = if p.locked_joints.is_empty() {
                String::new()
            } else {
                format!(" (joints locked at 0: {})", p.locked_joints.join(", "))
            };
            writeln!(
                out,
                "  {:<28} {:>8.4} kg on body {} ({}){}",
                p.link, p.mass, p.body, model.joints[p.body].child_link, locked
            )?;
        }
    }
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &DVector::zeros(model.nv()));
    let tip = data.base_from_tip;
    let t = tip.translation.vector;
    let (r, p, y) = tip.rotation.euler_angles();
    writeln!(out)?;
    writeln!(out, "tip pose at q = 0 (base frame): xyz ({:.4}, {:.4}, {:.4}) m, rpy ({:.4}, {:.4}, {:.4}) rad", t.x, t.y, t.z, r, p, y)?;
    let m = model.frames.len();
    writeln!(
        out,
        "frames: {m} (use any as a Jacobian frame), visuals: {}",
        model.visuals.len()
    )?;
    for w in &model.warnings {
        writeln!(out, "warning: {w}")?;
    }
    Ok(())
}

/// (q, q̇, q̈) of one input line.
type JointState = (DVector<f64>, DVector<f64>, DVector<f64>);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EvalInput {
    q: Vec<f64>,
    #[serde(default)]
    qd: Option<Vec<f64>>,
    #[serde(default)]
    qdd: Option<Vec<f64>>,
}

fn vector(name: &str, v: Option<Vec<f64>>, n: usize) -> Result<DVector<f64>, String> {
    let v = v.unwrap_or_else(|| vec![0.0; n]);
    if v.len() != n {
        return Err(format!(
            "{name} has {} entries; the chain has {n} joints",
            v.len()
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(format!("{name}[{i}] is not finite"));
    }
    Ok(DVector::from_vec(v))
}

fn rows<'a>(m: impl Iterator<Item = nalgebra::RowDVector<f64>> + 'a) -> Vec<Vec<f64>> {
    m.map(|r| r.iter().copied().collect()).collect()
}

fn eval(model: &Model) -> Result<()> {
    let n = model.nv();
    let mut data = Data::new(model);
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for (index, line) in stdin.lock().lines().enumerate() {
        let line_no = index + 1;
        let line = line.context("reading stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        let parsed: Result<JointState, String> = serde_json::from_str::<EvalInput>(&line)
            .map_err(|e| format!("not a joint-state object: {e}"))
            .and_then(|i| {
                Ok((
                    vector("q", Some(i.q), n)?,
                    vector("qd", i.qd, n)?,
                    vector("qdd", i.qdd, n)?,
                ))
            });
        let value = match parsed {
            Err(e) => serde_json::json!({"line": line_no, "error": e}),
            Ok((q, qd, qdd)) => {
                tip_jacobian(model, &mut data, &q);
                let tip = data.base_from_tip.to_homogeneous();
                let tip_pose: Vec<Vec<f64>> = (0..4)
                    .map(|r| (0..4).map(|c| tip[(r, c)]).collect())
                    .collect();
                let jacobian: Vec<Vec<f64>> = (0..6)
                    .map(|r| data.jacobian.row(r).iter().copied().collect())
                    .collect();
                let mass_matrix = rows(
                    crba(model, &mut data, &q)
                        .row_iter()
                        .map(|r| r.into_owned()),
                );
                let tau: Vec<f64> = rnea(model, &mut data, &q, &qd, &qdd)
                    .iter()
                    .copied()
                    .collect();
                let gravity: Vec<f64> = gravity_torque(model, &mut data, &q)
                    .iter()
                    .copied()
                    .collect();
                let coriolis: Vec<f64> = coriolis_torque(model, &mut data, &q, &qd)
                    .iter()
                    .copied()
                    .collect();
                serde_json::json!({
                    "tip_pose": tip_pose,
                    "jacobian": jacobian,
                    "mass_matrix": mass_matrix,
                    "rnea": tau,
                    "gravity": gravity,
                    "coriolis": coriolis,
                })
            }
        };
        writeln!(out, "{value}")?;
    }
    Ok(())
}

/// Median nanoseconds per call of `f` over `configs`, in blocks, within `budget` seconds.
fn time_ns(budget: f64, configs: usize, mut f: impl FnMut(usize)) -> f64 {
    // Warm up and size the blocks to about 1 ms each.
    let start = Instant::now();
    let mut calls = 0usize;
    while start.elapsed().as_secs_f64() < 0.02 {
        f(calls % configs);
        calls += 1;
    }
    let per_call = start.elapsed().as_secs_f64() / calls as f64;
    let block = ((1e-3 / per_call) as usize).clamp(1, 100_000);
    let mut samples = Vec::new();
    let start = Instant::now();
    let mut k = 0usize;
    while start.elapsed().as_secs_f64() < budget && samples.len() < 2001 {
        let t = Instant::now();
        for _ in 0..block {
            f(k % configs);
            k += 1;
        }
        samples.push(t.elapsed().as_nanos() as f64 / block as f64);
    }
    samples.sort_by(|a, b| a.total_cmp(b));
    samples[samples.len() / 2]
}

fn bench(model: &Model, seconds: f64) -> Result<()> {
    let n = model.nv();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    const CONFIGS: usize = 256;
    let qs: Vec<DVector<f64>> = (0..CONFIGS)
        .map(|_| model.random_configuration(&mut rng))
        .collect();
    let vs: Vec<DVector<f64>> = (0..CONFIGS)
        .map(|_| DVector::from_fn(n, |_, _| rand::Rng::random_range(&mut rng, -1.0..1.0)))
        .collect();
    let mut data = Data::new(model);
    let settings = OpSpaceSettings {
        sigma_min: false,
        ..OpSpaceSettings::default()
    };
    let budget = (seconds / 6.0).max(0.05);
    let rnea_ns = time_ns(budget, CONFIGS, |i| {
        std::hint::black_box(rnea(
            model,
            &mut data,
            &qs[i],
            &vs[i],
            &vs[(i + 1) % CONFIGS],
        ));
    });
    let crba_ns = time_ns(budget, CONFIGS, |i| {
        std::hint::black_box(crba(model, &mut data, &qs[i]));
    });
    let aba_ns = time_ns(budget, CONFIGS, |i| {
        std::hint::black_box(forward_dynamics(
            model,
            &mut data,
            &qs[i],
            &vs[i],
            &vs[(i + 1) % CONFIGS],
        ));
    });
    let fk_ns = time_ns(budget, CONFIGS, |i| {
        forward_kinematics(model, &mut data, &qs[i]);
        std::hint::black_box(&data.base_from_tip);
    });
    let jacobian_ns = time_ns(budget, CONFIGS, |i| {
        tip_jacobian(model, &mut data, &qs[i]);
        std::hint::black_box(&data.jacobian);
    });
    let opspace_ns = time_ns(budget, CONFIGS, |i| {
        operational_space(model, &mut data, &qs[i], &vs[i], &settings);
        std::hint::black_box(&data.lambda);
    });
    let r = |x: f64| (x * 10.0).round() / 10.0;
    println!(
        "{}",
        serde_json::json!({
            "nv": n,
            "rnea_ns": r(rnea_ns),
            "crba_ns": r(crba_ns),
            "aba_ns": r(aba_ns),
            "fk_ns": r(fk_ns),
            "jacobian_ns": r(jacobian_ns),
            "opspace_ns": r(opspace_ns),
        })
    );
    Ok(())
}
