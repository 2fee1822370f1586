//! `operator-site demo`: both sites on this machine as separate Zenoh
//! sessions over loopback TCP, the remote site as a child process; prints
//! the run in a few lines and writes both summaries as one JSON file.

use std::path::PathBuf;
use std::process::{Command, Stdio};

use anyhow::{Context, Result};
use teleop_link::passivity::PortEnergy;
use teleop_link::wire::RejectCounts;
use teleop_site::viz::Sink;

use crate::cli::DemoArgs;
use crate::telemetry::RunSummary;

/// What the demo reads back from the remote site's summary (the operator
/// site does not depend on the remote site's crate).
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(default)]
struct RemoteView {
    late_ticks: u64,
    link_contact_peak_n: f64,
    passivity: PortEnergy,
    rejected: RejectCounts,
    phase_lock: teleop_site::phase_lock::PhaseLockReport,
}

/// Where each site's recording goes for the `--rerun` asked: each site
/// writes its own file (one recording id: a viewer opening both shows one
/// scene), or both talk to one viewer. The files, when saved.
fn sinks(requested: &Sink) -> (Sink, Sink, Option<(PathBuf, PathBuf)>) {
    match requested {
        Sink::Save(p) => {
            let stem = p.with_extension("");
            let f = |site: &str| PathBuf::from(format!("{}-{site}.rrd", stem.display()));
            (
                Sink::Save(f("operator")),
                Sink::Save(f("remote")),
                Some((f("operator"), f("remote"))),
            )
        }
        Sink::Spawn => (Sink::Spawn, Sink::Connect(None), None),
        other => (other.clone(), other.clone(), None),
    }
}

/// Runs the demo with `d` (its endpoints and prefix are the demo's own).
pub fn run(d: DemoArgs) -> Result<()> {
    let DemoArgs {
        slave_urdf,
        slave_tip,
        phase_lock,
        slave,
        run: mut a,
    } = d;
    let port = teleop_link::transport::free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let pid = std::process::id();
    a.site.link.connect = vec![endpoint.clone()];
    a.site.link.prefix = format!("teleop/demo-{pid}");
    let requested = a
        .site
        .viz
        .rerun
        .clone()
        .unwrap_or_else(|| Sink::Save("demo.rrd".into()));
    let (operator_sink, remote_sink, files) = sinks(&requested);
    a.site.viz.rerun = Some(operator_sink);
    let recording_id = a
        .site
        .viz
        .recording_id
        .clone()
        .unwrap_or_else(|| format!("teleop-demo-{pid}"));
    a.site.viz.recording_id = Some(recording_id.clone());
    let mut o = a.options()?;
    let duration = o
        .duration
        .or(o.scenario.as_ref().map(|s| s.duration))
        .unwrap_or(6.0);
    o.duration = Some(duration);
    let scenario = a.scenario_path(&o.config);
    let remote_bin = std::env::current_exe()?.with_file_name("remote-site");
    anyhow::ensure!(
        remote_bin.is_file(),
        "the demo starts {}; build it first (cargo build --release -p remote-site)",
        remote_bin.display()
    );
    let remote_summary = std::env::temp_dir().join(format!("remote-summary-{pid}.json"));
    let link = &a.site.link;
    let mut cmd = Command::new(&remote_bin);
    cmd.args(["run", "--listen", &endpoint, "--prefix", &link.prefix])
        .arg("--duration")
        .arg(format!("{}", duration + 1.0))
        .arg("--summary")
        .arg(&remote_summary)
        .args(["--delay-ms", &link.delay_ms.to_string()])
        .args(["--jitter-ms", &link.jitter_ms.to_string()])
        .args(["--loss", &link.loss.to_string()])
        .args(["--seed", &(link.seed + 1).to_string()])
        .args(["--rerun", &remote_sink.to_string()])
        .args(["--recording-id", &recording_id])
        .args(a.site.realtime.to_args())
        .stdout(Stdio::null());
    if let Some(m) = link.passivity {
        cmd.args(["--passivity", m.name()]);
    }
    if let Some(s) = &scenario {
        cmd.arg("--scenario").arg(s);
    }
    if let Some(u) = &slave_urdf {
        cmd.arg("--urdf").arg(u);
    }
    if let Some(t) = &slave_tip {
        cmd.args(["--tip", t]);
    }
    if let Some(p) = phase_lock {
        cmd.args(["--phase-lock", p.name()]);
    }
    if let Some(d) = slave {
        cmd.args(["--driver", d.cli_name()]);
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", remote_bin.display()))?;
    tracing::info!(
        "demo: remote site (pid {}) on {endpoint}, operator site connecting; {duration} s of {}",
        child.id(),
        scenario
            .as_ref()
            .map_or("free motion".into(), |p| p.display().to_string())
    );
    let s = crate::run::run(o);
    let status = child.wait()?;
    let s = s?;
    let remote: serde_json::Value = std::fs::read_to_string(&remote_summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    std::fs::remove_file(&remote_summary).ok();
    let view: RemoteView = serde_json::from_value(remote.clone()).unwrap_or_default();
    let created = s.passivity.energy_out + view.passivity.energy_out
        - s.passivity.energy_in
        - view.passivity.energy_in;
    print(&s, &view, created);
    let all = serde_json::json!({
        "operator": s,
        "remote": remote,
        "remote_exit": status.code(),
        "channel_created_j": created,
    });
    let path = a
        .site
        .run
        .summary
        .clone()
        .unwrap_or_else(|| PathBuf::from("demo-summary.json"));
    std::fs::write(&path, serde_json::to_string_pretty(&all)?)
        .with_context(|| format!("writing {}", path.display()))?;
    println!("  summary written to {}", path.display());
    if let Some((op, re)) = files {
        let (op, re) = (op.display(), re.display());
        println!("  Rerun recording: {op} and {re} (one recording id); open both with");
        println!("    rerun {op} {re}        (viewer: pip install rerun-sdk==0.36.3)");
    }
    // The run's summary is written either way; a remote that failed fails the demo.
    anyhow::ensure!(
        status.success(),
        "the remote site ended with {status} (its error is in the log above; the summary, with \"remote_exit\", is {})",
        path.display()
    );
    Ok(())
}

fn print(s: &RunSummary, remote: &RemoteView, created: f64) {
    println!("demo summary (both sites, real Zenoh sessions over loopback TCP)");
    println!(
        "  tracking error          rms {:.2} mm, max {:.2} mm",
        s.tracking_rms_m * 1e3,
        s.tracking_max_m * 1e3
    );
    if remote.link_contact_peak_n > 0.0 {
        println!(
            "  contact force (slave)   peak {:.2} N at the tool, {:.2} N on the links",
            s.contact_peak_n, remote.link_contact_peak_n
        );
    } else {
        println!("  contact force (slave)   peak {:.2} N", s.contact_peak_n);
    }
    println!("  force felt (operator)   peak {:.2} N", s.felt_peak_n);
    println!(
        "  round trip              p50 {:.2} ms, p99 {:.2} ms (a command's tick to the tick using its answer; at arrival {:.2} / {:.2} ms)",
        s.round_trip_p50_ms,
        s.round_trip_p99_ms,
        s.round_trip_at_arrival.p50_ms,
        s.round_trip_at_arrival.p99_ms
    );
    let p = &remote.phase_lock;
    println!(
        "  remote tick phase       lock {}, margin {:.2} ms: commands waited p50 {:.2} ms, p99 {:.2} ms; {} of {} ticks locked, {} missed",
        if p.enabled { "on" } else { "off" },
        p.margin_ms,
        p.command_wait.p50_ms,
        p.command_wait.p99_ms,
        p.locked_ticks,
        p.locked_ticks + p.free_ticks,
        p.missed_ticks
    );
    println!(
        "  passivity ({:<4})        channel created {:+.3} J; dissipated operator {:.3} J, remote yielded {} ticks",
        s.passivity_mode, created, s.passivity.dissipated, remote.passivity.active_steps
    );
    println!(
        "  late ticks              operator {}, remote {}",
        s.run.late_ticks, remote.late_ticks
    );
    let c = &s.clock_sync;
    if let (Some(theta), Some(up), Some(down)) =
        (c.remote_offset_ms, c.up_delay_ms, c.down_delay_ms)
    {
        println!(
            "  clocks and delays       remote clock {theta:+.1} ms from ours; one way {up:.1} ms out, {down:.1} ms back (NTP exchange)"
        );
    }
    println!(
        "  rejected messages       operator {}, remote {}",
        s.rejected.rejected(),
        remote.rejected.rejected()
    );
    if let Some(a) = &s.adaptive {
        println!(
            "  adaptive ({})       hand stiffness per phase: true / estimated / slave (N/m); tank paid {:.4} J, {} rises cut",
            a.mode, a.tank_paid_j, a.cut_rises
        );
        for p in &a.phases {
            println!(
                "    {:>5.1}–{:<5.1} s         {:7.1} / {:7.1} / {:7.1}",
                p.start_s,
                p.end_s,
                p.true_stiffness_n_per_m,
                p.estimated_stiffness_n_per_m,
                p.slave_stiffness_n_per_m
            );
        }
    }
}
