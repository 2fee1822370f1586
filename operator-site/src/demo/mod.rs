//! `operator-site demo`: both sites on this machine as separate Zenoh
//! sessions over loopback TCP, the remote site as a child process; prints
//! the run in a few lines and writes both summaries as one JSON file.

use std::path::PathBuf;
use std::process::{Command, Stdio};

use anyhow::{Context, Result};
use teleop_site::site_loop::RunEnd;
use teleop_site::viz::Sink;

use crate::cli::DemoArgs;

pub mod report;

pub use report::{RemoteView, Verdict};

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
        robot,
        expect_faults,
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
    if let Some(r) = &robot {
        cmd.args(["--robot", r]);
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
    // Ended early (a signal, the keyboard's quit, a failure): the remote
    // ends its run too, winding down as it does on SIGTERM. (Ctrl-C in a
    // terminal reaches both already; a SIGTERM to the demo reaches only it.)
    if !s.as_ref().is_ok_and(|s| s.run.ended_by == RunEnd::Duration) {
        let pid = nix::unistd::Pid::from_raw(child.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).ok();
    }
    let status = child.wait()?;
    let s = s?;
    let remote: serde_json::Value = std::fs::read_to_string(&remote_summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    std::fs::remove_file(&remote_summary).ok();
    let view: Option<RemoteView> = serde_json::from_value(remote.clone()).ok();
    let created = view.as_ref().map_or(f64::NAN, |v| {
        s.passivity.energy_out + v.passivity.energy_out
            - s.passivity.energy_in
            - v.passivity.energy_in
    });
    let remote_ok = if status.success() {
        Ok(())
    } else {
        Err(format!("the remote site ended with {status}"))
    };
    let verdict = Verdict::of(&s, view.as_ref(), remote_ok, created);
    report::print(&s, view.as_ref(), created, &verdict);
    let all = serde_json::json!({
        "operator": s,
        "remote": remote,
        "remote_exit": status.code(),
        "channel_created_j": created,
        "verdict": verdict,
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
    // The run's summary is written either way; a run that was not clean
    // fails the demo, unless its faults were expected.
    anyhow::ensure!(
        status.success(),
        "the remote site ended with {status} (its error is in the log above; the summary, with \"remote_exit\", is {})",
        path.display()
    );
    anyhow::ensure!(
        verdict.is_clean() || expect_faults,
        "the run was not clean: {} (the summary is {}; --expect-faults when they are meant)",
        verdict.line(),
        path.display()
    );
    Ok(())
}
