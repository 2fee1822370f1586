//! `remote-site table2`'s printed table, its legend and its JSON.

use std::sync::Arc;
use std::time::Instant;

use teleop_core::Model;

use super::{far, report_row, run, Options, NO_EQUILIBRIUM_ABOVE};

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
    let rows = run(model, options, |msg| tracing::info!("  {msg}"))?;
    println!();
    println!("{:<18} {:>12} {:>9} {:>14} {:>6} {:>11} {:>11} {:>7} {:>8} {:>8} {:>9} {:>9} {:>9}   report: decoupled / stability / constant stiffness / complexity",
        "controller", "stiffness_cv", "coupling", "mean_eig_sprd", "local", "max_re_eig", "sampled_re", "unbal", "far_conv", "far_in", "converged", "settle_s", "tick_ns");
    for (kind, r) in &rows {
        let rep = report_row(*kind);
        println!(
            "{:<18} {:>12.4} {:>9.4} {:>14.4} {:>6} {:>11.3e} {:>11.3e} {:>7.3} {:>8.3} {:>8} {:>9} {:>9.3} {:>9.0}   {} / {} / {} / {}",
            kind.name(),
            r.stiffness_cv,
            r.coupling,
            r.mean_eigenvalue_spread,
            r.local_stable,
            r.max_eigenvalue_real,
            r.sampled_max_rate,
            r.unbalanced_load,
            r.large_perturbation_converged_fraction,
            format!(
                "{}/{}",
                r.large_perturbation_speed_guard
                    + r.large_perturbation_singular_stalls
                    + r.large_perturbation_other_failures,
                r.large_perturbation_left_domain
            ),
            r.converged,
            r.settle_s,
            r.tick_ns,
            rep[0],
            rep[1],
            rep[2],
            rep[3]
        );
    }
    if rows.iter().any(|(_, r)| r.mujoco.is_some()) {
        println!();
        println!(
            "{:<18} {:>12} {:>9} {:>14} {:>9}   (same configurations, gains and probes)",
            "on MuJoCo", "stiffness_cv", "coupling", "simulator_cv", "sim_coupl"
        );
        for (kind, r) in &rows {
            if let Some(m) = &r.mujoco {
                println!(
                    "{:<18} {:>12.4} {:>9.4} {:>14.4} {:>9.4}",
                    kind.name(),
                    m.stiffness_cv,
                    m.coupling,
                    r.stiffness_cv,
                    r.coupling
                );
            }
        }
    }
    for e in &options.model_errors {
        println!();
        println!(
            "{:<18} {:>12} {:>9} {:>11} {:>11} {:>7}   exact model: stiffness_cv coupling",
            format!("plant: {}", e.name()),
            "stiffness_cv",
            "coupling",
            "static_mm",
            "end_rad_s",
            "failed"
        );
        for (kind, r) in &rows {
            if let Some(m) = r.model_error.get(e.name()) {
                println!(
                    "{:<18} {:>12.4} {:>9.4} {:>11.2} {:>11.4} {:>7}   {:.4} {:.4}",
                    kind.name(),
                    m.stiffness_cv,
                    m.coupling,
                    1e3 * m.static_error_m,
                    m.final_speed,
                    m.failed_runs,
                    r.stiffness_cv,
                    r.coupling
                );
            }
        }
    }
    if !options.model_errors.is_empty() {
        println!();
        println!("plant: inertia: every link's mass and inertia ×1.2 / ×0.8 alternately; payload: 0.5 kg at the tool, unmodelled; tilt: gravity 2° off the model's (the controllers keep the nominal model)");
        println!("static_mm: the largest rest offset of the tool from its target, unloaded; end_rad_s: from ≤ 0.08 rad per joint, the fastest joint over the last 0.5 s of 5 s (at rest below 0.05); failed: runs (of 10 per configuration) the simulator's speed guard stopped, left out; stiffness and coupling measured from the rest");
    }
    println!();
    println!("stiffness_cv: coefficient of variation across configurations of the tip stiffness along x, y, z (5 N probe, steady state), mean of the axes");
    println!("coupling: peak motion along the other axes / commanded step (1 cm along x, y, z; 0.05 rad about x, y, z), largest over steps and configurations");
    println!("mean_eig_sprd: (max − min)/|mean| of the mean eigenvalue trace(A)/2n of the closed loop linearised at rest (eq. 4.6 / 4.13)");
    println!("local, max_re_eig: every eigenvalue of the closed loop linearised at rest (2n × 2n, by central differences) in the left half-plane at every configuration, self-motion zeros of a redundant arm aside; the largest real part (1/s)");
    println!("sampled_re: the sampled loop as the runs have it (one controller period, the wrist wrench fed back a tick late in impedance and ROIC), linearised at rest: the largest ln|λ|/T (1/s), self-motion aside; local needs it below 0 too");
    println!("unbal: the largest share of a unit tip load's joint torque no rest displacement balances (linearised at rest, over configurations and the six load axes); above {NO_EQUILIBRIUM_ABOVE} the law has no equilibrium under a general load and its stiffness_cv is read while the arm creeps");
    for (kind, r) in &rows {
        if !r.has_equilibrium() {
            println!(
                "{}: no equilibrium under a general tip load ({:.0} % of it unbalanced): its stiffness is not a steady state's",
                kind.name(),
                100.0 * r.unbalanced_load
            );
        }
    }
    println!("far_conv: fraction of runs from starts perturbed 0.5–1 rad per joint that reach 1 mm / 0.01 rad and rest there for the last 1 s of 10 s (global proxy)");
    println!("far_in: of the runs that did not converge, those that stayed inside the report's domain / those that left it (σ_min(J) < {} along the way, or a start more than 0.9π from the target's rotation)", far::DOMAIN_SIGMA_MIN);
    for (kind, r) in &rows {
        if let Some(f) = &r.large_perturbation_fixed_joint_target {
            println!(
                "{}, the report's law (q_D held at the configuration): far_conv {:.3}, far_in {}/{}",
                kind.name(),
                f.converged_fraction(),
                f.failed_inside_domain(),
                f.left_domain
            );
        }
    }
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
