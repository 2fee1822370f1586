//! `joint-analysis`: the single-joint analysis of report §6 for a joint described in TOML.
//!
//! Usage: joint-analysis config/joints/geared_joint.toml [--json summary.json] [--quick]

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use serde_json::json;
use teleop_sim::joint::analysis::*;
use teleop_sim::joint::linear::{characteristic_polynomial, routh_hurwitz_stable};
use teleop_sim::joint::model::Sensor;
use teleop_sim::joint::JointParams;

#[derive(Parser, Debug)]
#[command(
    name = "joint-analysis",
    version,
    about = "Linear analysis, describing-function limit cycles, a K_tor sweep checked by simulation, a lead/lag compensator and the unmodeled-dynamics estimate of a geared joint (report §6)"
)]
struct Cli {
    /// Joint description (TOML), e.g. config/joints/geared_joint.toml.
    joint: PathBuf,
    /// Write the results as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Lowest and highest limit-cycle frequency searched (rad/s).
    #[arg(long, num_args = 2, default_values_t = [5.0, 5000.0])]
    band: Vec<f64>,
    /// K_tor values of the sweep (A/(N·m)).
    #[arg(long, num_args = 1.., default_values_t = [0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0])]
    sweep: Vec<f64>,
    /// Folder for the pictures (nichols.png: G₃ and −1/N_B, the report's Fig. 6.5; sweep.png; traces.png).
    #[arg(long, default_value = "joint-analysis-out")]
    out: PathBuf,
    /// Fewer sweep points and frequencies (for CI).
    #[arg(long)]
    quick: bool,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let p = JointParams::from_file(&cli.joint).context("loading the joint")?;
    anyhow::ensure!(
        cli.band[0] > 0.0 && cli.band[1] > cli.band[0],
        "--band needs 0 < low < high (rad/s)"
    );
    let band = (cli.band[0], cli.band[1]);
    println!(
        "joint {:?}: n = {}, K_s = {} N·m/rad, J_m = {} kg·m², J_L = {} kg·m²",
        p.name, p.gear_ratio, p.stiffness, p.motor_inertia, p.load_inertia
    );

    // Linear analysis.
    println!("\nlinear analysis (nonlinearities off)");
    let mut linear = Vec::new();
    for sensor in [Sensor::JointTorque, Sensor::Wrist] {
        let mut q = p.clone();
        q.sensor = sensor;
        let closed = backdrive_closed_form(&q);
        let simulated = simulated_backdrive(&q, None);
        let poly = characteristic_polynomial(&q);
        let stable = routh_hurwitz_stable(&poly);
        let label = if sensor == Sensor::JointTorque {
            "case 1 (joint torque sensor)"
        } else {
            "case 2 (wrist sensor)"
        };
        println!("  {label}: backdrive velocity under 1 N·m: {closed:.4} rad/s (closed form), {simulated:.4} rad/s (simulated); p(s) = {}; Routh–Hurwitz: {}", poly.iter().map(|c| format!("{c:.4e}")).collect::<Vec<_>>().join(" "), if stable { "stable" } else { "unstable" });
        linear.push(json!({"sensor": format!("{sensor:?}"), "backdrive_closed_form": closed, "backdrive_simulated": simulated, "characteristic_polynomial": poly, "stable": stable}));
    }

    // Limit cycles at the configured K_tor.
    println!(
        "\npredicted limit cycles at K_tor = {} (case 1), checked by simulation",
        p.ktor
    );
    let cycles = check_cycles(&p, band, None);
    for c in &cycles {
        let l = &c.predicted;
        println!(
            "  α {:.3}: amplitude {:.3e} rad, {:.2} Hz → {}",
            l.alpha,
            l.gear_angle_amplitude,
            l.frequency_hz,
            match (c.stable, c.simulated) {
                (true, Some((a, f))) => format!("stable (simulated {a:.3e} rad, {f:.2} Hz)"),
                _ => "unstable (the simulation leaves it)".to_string(),
            }
        );
    }
    let mut case2 = p.clone();
    case2.sensor = Sensor::Wrist;
    let cycles2 = check_cycles(&case2, band, None);
    println!(
        "  case 2 (wrist sensor): {} predicted, {} stable (K_tor does not enter, eq. 6.76)",
        cycles2.len(),
        cycles2.iter().filter(|c| c.stable).count()
    );

    // Sweep.
    let values: Vec<f64> = if cli.quick {
        vec![0.25, 1.0]
    } else {
        cli.sweep.clone()
    };
    println!("\nK_tor sweep (case 1): prediction against simulation");
    eprintln!("sweeping {} values…", values.len());
    let rows = sweep_ktor(&p, &values, band, |k, n| eprintln!("  [{}/{}]", k + 1, n));
    println!(
        "  {:>6}  {:>26}  {:>26}  {:>9} {:>9}",
        "K_tor", "predicted (rad, Hz)", "simulated (rad, Hz)", "Δamp", "Δfreq"
    );
    for r in &rows {
        let pr = r
            .predicted
            .map(|c| format!("{:.3e}, {:.2}", c.gear_angle_amplitude, c.frequency_hz))
            .unwrap_or("none".into());
        let si = r
            .simulated
            .map(|(a, f)| format!("{a:.3e}, {f:.2}"))
            .unwrap_or("none (at rest)".into());
        let pct = |x: Option<f64>| {
            x.map(|v| format!("{:+.1}%", 100.0 * v))
                .unwrap_or("-".into())
        };
        println!(
            "  {:>6.3}  {:>26}  {:>26}  {:>9} {:>9}",
            r.ktor,
            pr,
            si,
            pct(r.amplitude_error),
            pct(r.frequency_error)
        );
    }
    let onset = rows.iter().find(|r| r.simulated.is_some()).map(|r| r.ktor);
    std::fs::create_dir_all(&cli.out).with_context(|| format!("creating {:?}", cli.out))?;
    match teleop_sim::joint::plot::sweep(&rows, &cli.out.join("sweep.png")) {
        Ok(()) => println!("  picture: {:?}", cli.out.join("sweep.png")),
        Err(e) => eprintln!("warning: sweep.png not drawn: {e}"),
    }
    println!(
        "  limit cycles start at K_tor ≈ {}",
        onset
            .map(|k| format!("{k}"))
            .unwrap_or("— (none in the sweep)".into())
    );

    // Lead/lag compensator at the highest K_tor of the sweep that limit-cycles (with a prediction).
    let mut compensation = json!(null);
    if let Some(r) = rows
        .iter()
        .rev()
        .find(|r| r.predicted.is_some() && r.amplitude_error.is_some_and(|e| e.abs() < 0.15))
    {
        let lc = r.predicted.unwrap();
        let mut q = p.clone();
        q.ktor = r.ktor;
        eprintln!("designing a compensator at K_tor = {}…", r.ktor);
        if let Some(c) = design_compensator(&q, &lc, band) {
            let best_plain = rows
                .iter()
                .filter(|r| r.simulated.is_none())
                .map(|r| r.ktor)
                .fold(0.0, f64::max);
            let mut plain = p.clone();
            plain.ktor = best_plain;
            let backdrive_plain = simulated_backdrive(&plain, None);
            let kind = if c.compensator.zero > c.compensator.pole {
                "lead"
            } else {
                "lag"
            };
            println!("\n{kind} compensator C(s) = ({:.4} s + 1)/({:.4} s + 1) on the torque feedback at K_tor = {}", c.compensator.zero, c.compensator.pole, r.ktor);
            println!(
                "  without: limit cycle {:.3e} rad at {:.2} Hz",
                lc.gear_angle_amplitude, lc.frequency_hz
            );
            println!(
                "  with:    predicted {}; simulated {}",
                c.predicted
                    .map(|l| format!(
                        "{:.3e} rad at {:.2} Hz",
                        l.gear_angle_amplitude, l.frequency_hz
                    ))
                    .unwrap_or("no stable limit cycle".into()),
                c.simulated
                    .map(|(a, f)| format!("{a:.3e} rad at {f:.2} Hz"))
                    .unwrap_or("at rest".into())
            );
            println!(
                "  backdrive velocity under 1 N·m (PD off): {:.4} rad/s with it at K_tor = {}, against {backdrive_plain:.4} rad/s at K_tor = {best_plain}, the largest K_tor without a limit cycle ({:.1}× less friction felt)",
                c.backdrive, r.ktor, c.backdrive / backdrive_plain
            );
            let mut q2 = q.clone();
            q2.ktor = r.ktor;
            std::fs::create_dir_all(&cli.out).with_context(|| format!("creating {:?}", cli.out))?;
            for (name, result) in [
                (
                    "nichols.png",
                    teleop_sim::joint::plot::nichols(&q2, band, None, &cli.out.join("nichols.png")),
                ),
                (
                    "traces.png",
                    teleop_sim::joint::plot::traces(
                        &q2,
                        1.5 * lc.gear_angle_amplitude,
                        Some(&c.compensator),
                        &cli.out.join("traces.png"),
                    ),
                ),
            ] {
                match result {
                    Ok(()) => println!("  picture: {:?}", cli.out.join(name)),
                    Err(e) => eprintln!("warning: {name} not drawn: {e}"),
                }
            }
            compensation = json!({"ktor": r.ktor, "kind": kind, "compensator": c.compensator, "uncompensated": lc,
                "predicted_with": c.predicted, "simulated_with": c.simulated, "backdrive_with": c.backdrive,
                "backdrive_best_plain": backdrive_plain, "best_plain_ktor": best_plain});
        }
    }

    // Unmodeled dynamics.
    println!("\nunmodeled dynamics E(jω) (eq. 6.86) from sine sweeps of 0.02 rad on θ_d, robustness test |E| < |1 + G⁻¹| (6.87)");
    let freqs: Vec<f64> = if cli.quick {
        vec![2.0, 20.0]
    } else {
        vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
    };
    let mut e_rows = Vec::new();
    for f in &freqs {
        let w = 2.0 * std::f64::consts::PI * f;
        let h_nom = linear_closed_loop(&p, w);
        let h = measured_closed_loop(&p, w, 0.02);
        if h.norm() < 1e-9 {
            println!("  {f:>5.1} Hz: the joint does not move (friction holds it)");
            continue;
        }
        let (e, margin) = unmodeled(h_nom, h);
        println!(
            "  {f:>5.1} Hz: |H_nom| {:.3}, |H| {:.3}, |E| {:.3}, |1 + G⁻¹| {:.3} → {}",
            h_nom.norm(),
            h.norm(),
            e.norm(),
            margin,
            if e.norm() < margin {
                "robust"
            } else {
                "NOT robust"
            }
        );
        e_rows.push(json!({"hz": f, "h_nominal": [h_nom.re, h_nom.im], "h_measured": [h.re, h.im], "e": [e.re, e.im], "margin": margin, "robust": e.norm() < margin}));
    }

    if let Some(path) = &cli.json {
        let summary = json!({"joint": p.name, "linear": linear, "limit_cycles": cycles, "case2_limit_cycles": cycles2, "sweep": rows, "limit_cycle_onset_ktor": onset, "compensation": compensation, "unmodeled": e_rows});
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("writing {path:?}"))?;
        println!("\nsummary written to {path:?}");
    }
    Ok(())
}
