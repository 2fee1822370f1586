//! `soak`: both sites as separate processes over Zenoh for a configured time,
//! with jitter and loss inserted in both receive paths, reporting memory, late
//! ticks, rejected messages and tracking error per interval, then the trends.
//!
//! ```text
//! cargo build --release -p remote-site -p operator-site
//! cargo run --release -p teleop-tests --bin soak -- --duration 3600
//! ```
//!
//! The site programs are taken from the folder this program was built into
//! (`target/<profile>/`). Each site appends one JSON line per interval to its
//! own file (`--stats`), so a run that dies still leaves its finished intervals.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use teleop_site::interval_stats::{read_rows, IntervalRow};

#[derive(Parser, Debug)]
#[command(
    name = "soak",
    about = "Run both sites for a long time with jitter and loss; report memory, late ticks, rejected messages and tracking per interval"
)]
struct Args {
    /// Length of the run (s).
    #[arg(long, default_value_t = 3600.0)]
    duration: f64,
    /// Statistics interval (s).
    #[arg(long, default_value_t = 60.0)]
    every: f64,
    /// Delay inserted in each receive path (ms).
    #[arg(long, default_value_t = 5.0)]
    delay_ms: f64,
    /// Jitter half-width inserted in each receive path (ms).
    #[arg(long, default_value_t = 2.0)]
    jitter_ms: f64,
    /// Loss probability inserted in each receive path.
    #[arg(long, default_value_t = 0.01)]
    loss: f64,
    /// Seed of the inserted jitter and loss.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the sites' statistics and summaries [a temporary one].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// A least-squares line through (t, y): slope per hour, and the mean.
fn trend(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    if points.len() < 2 {
        return (0.0, points.first().map(|p| p.1).unwrap_or(0.0));
    }
    let (mt, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = points.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mt) * (p.0 - mt)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (slope * 3600.0, my)
}

#[derive(Debug, serde::Serialize)]
struct SiteReport {
    site: String,
    intervals: usize,
    rss_first_kib: u64,
    rss_last_kib: u64,
    rss_max_kib: u64,
    /// Memory trend after the first interval (KiB per hour).
    rss_slope_kib_per_h: f64,
    late_ticks_total: u64,
    late_per_interval_mean: f64,
    late_slope_per_interval_per_h: f64,
    late_first_half_mean: f64,
    late_second_half_mean: f64,
    worst_lateness_ms: f64,
    max_consecutive_late: u64,
    reordered_total: u64,
    refused_total: u64,
    accepted_total: u64,
    holding_ticks_total: u64,
    tracking_rms_first_mm: f64,
    tracking_rms_last_mm: f64,
    tracking_rms_slope_mm_per_h: f64,
    tracking_max_mm: f64,
}

fn report(site: &str, rows: &[IntervalRow]) -> SiteReport {
    let after_warmup = if rows.len() > 2 { &rows[1..] } else { rows };
    let rss: Vec<(f64, f64)> = after_warmup
        .iter()
        .map(|r| (r.t_s, r.rss_kib as f64))
        .collect();
    let late: Vec<(f64, f64)> = rows.iter().map(|r| (r.t_s, r.late_ticks as f64)).collect();
    let tracking: Vec<(f64, f64)> = after_warmup
        .iter()
        .map(|r| (r.t_s, r.tracking_rms_mm))
        .collect();
    let half = rows.len() / 2;
    let mean = |rs: &[IntervalRow]| {
        if rs.is_empty() {
            0.0
        } else {
            rs.iter().map(|r| r.late_ticks as f64).sum::<f64>() / rs.len() as f64
        }
    };
    SiteReport {
        site: site.into(),
        intervals: rows.len(),
        rss_first_kib: rows.first().map(|r| r.rss_kib).unwrap_or(0),
        rss_last_kib: rows.last().map(|r| r.rss_kib).unwrap_or(0),
        rss_max_kib: rows.iter().map(|r| r.rss_kib).max().unwrap_or(0),
        rss_slope_kib_per_h: trend(&rss).0,
        late_ticks_total: rows.iter().map(|r| r.late_ticks).sum(),
        late_per_interval_mean: trend(&late).1,
        late_slope_per_interval_per_h: trend(&late).0,
        late_first_half_mean: mean(&rows[..half]),
        late_second_half_mean: mean(&rows[half..]),
        worst_lateness_ms: rows.iter().map(|r| r.worst_lateness_ms).fold(0.0, f64::max),
        max_consecutive_late: rows
            .iter()
            .map(|r| r.max_consecutive_late)
            .max()
            .unwrap_or(0),
        reordered_total: rows.iter().map(|r| r.reordered).sum(),
        refused_total: rows.iter().map(|r| r.refused).sum(),
        accepted_total: rows.iter().map(|r| r.accepted).sum(),
        holding_ticks_total: rows.iter().map(|r| r.holding_ticks).sum(),
        tracking_rms_first_mm: after_warmup
            .first()
            .map(|r| r.tracking_rms_mm)
            .unwrap_or(0.0),
        tracking_rms_last_mm: after_warmup
            .last()
            .map(|r| r.tracking_rms_mm)
            .unwrap_or(0.0),
        tracking_rms_slope_mm_per_h: trend(&tracking).0,
        tracking_max_mm: rows.iter().map(|r| r.tracking_max_mm).fold(0.0, f64::max),
    }
}

fn print_row(r: &IntervalRow) {
    println!(
        "{:>8} {:>8.0} s  rss {:>7} KiB  late {:>5} (run {:>4}, worst {:>6.1} ms)  accepted {:>6}  reordered/stale {:>4}  refused {:>3}  holding {:>5}  tracking rms {:>5.2} max {:>5.2} mm",
        r.site, r.t_s, r.rss_kib, r.late_ticks, r.max_consecutive_late, r.worst_lateness_ms,
        r.accepted, r.reordered, r.refused, r.holding_ticks, r.tracking_rms_mm, r.tracking_max_mm
    );
}

fn site(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.parent().unwrap().join(name);
    if !p.is_file() {
        bail!(
            "{p:?} is missing: build both sites in this profile first (cargo build [--release] -p remote-site -p operator-site)"
        );
    }
    Ok(p)
}

fn main() -> Result<()> {
    let a = Args::parse();
    anyhow::ensure!(
        a.duration.is_finite() && a.duration >= 2.0 * a.every && a.every > 0.0,
        "--duration must be at least two --every intervals (got {} s and {} s)",
        a.duration,
        a.every
    );
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = a.out.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("teleop-soak-{}", std::process::id()))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {out:?}"))?;
    let port = teleop_link::transport::free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let prefix = format!("teleop/soak-{}", std::process::id());
    // What both sites get: the link's faults, where their statistics and summary go.
    let link = |c: &mut Command, site: &str| {
        c.args(["--prefix", &prefix])
            .arg("--stats")
            .arg(out.join(format!("{site}.jsonl")))
            .arg("--summary")
            .arg(out.join(format!("{site}-summary.json")))
            .args(["--delay-ms", &a.delay_ms.to_string()])
            .args(["--jitter-ms", &a.jitter_ms.to_string()])
            .args(["--loss", &a.loss.to_string()])
            .args(["--seed", &a.seed.to_string()])
            .args(["--stats-every", &a.every.to_string()])
            .current_dir(&repo)
            .stdout(Stdio::null());
    };
    let (rs, os) = (out.join("remote.jsonl"), out.join("operator.jsonl"));
    let mut remote = Command::new(site("remote-site")?);
    remote
        .args(["run", "--listen", &endpoint])
        .args(["--duration", &(a.duration + 3.0).to_string()]);
    link(&mut remote, "remote");
    let mut remote: Child = remote.spawn().context("starting remote-site")?;
    std::thread::sleep(Duration::from_millis(500));
    let mut operator = Command::new(site("operator-site")?);
    operator
        .args(["run", "--connect", &endpoint])
        .args(["--scenario", "config/scenarios/soak.toml"])
        .args(["--duration", &a.duration.to_string()]);
    link(&mut operator, "operator");
    let mut operator: Child = operator.spawn().context("starting operator-site")?;
    println!(
        "soak: {} s, {} ms delay ± {} ms jitter, {} % loss each way; statistics every {} s in {}",
        a.duration,
        a.delay_ms,
        a.jitter_ms,
        100.0 * a.loss,
        a.every,
        out.display()
    );
    let t0 = Instant::now();
    let mut shown = (0usize, 0usize);
    let mut op_status = None;
    let mut remote_status = None;
    while op_status.is_none() || remote_status.is_none() {
        std::thread::sleep(Duration::from_millis(500));
        for (path, n) in [(&os, &mut shown.0), (&rs, &mut shown.1)] {
            if let Ok(rows) = read_rows(path) {
                for r in &rows[(*n).min(rows.len())..] {
                    print_row(r);
                }
                *n = rows.len();
            }
        }
        if op_status.is_none() {
            op_status = operator.try_wait()?;
        }
        if remote_status.is_none() {
            remote_status = remote.try_wait()?;
        }
        if t0.elapsed().as_secs_f64() > a.duration + 60.0 {
            let _ = operator.kill();
            let _ = remote.kill();
            bail!("the sites did not end within 60 s of the run's length");
        }
    }
    let (op_status, remote_status) = (op_status.unwrap(), remote_status.unwrap());
    let op_rows = read_rows(&os).with_context(|| format!("reading {os:?}"))?;
    let remote_rows = read_rows(&rs).with_context(|| format!("reading {rs:?}"))?;
    let reports = [report("operator", &op_rows), report("remote", &remote_rows)];
    println!();
    for r in &reports {
        println!(
            "{:>8}: {} intervals; memory {} → {} KiB (max {}), trend {:+.0} KiB/h; late ticks {} ({:.1}/interval, first half {:.1}, second half {:.1}, trend {:+.1}/interval per h; worst {:.1} ms, longest run {}); reordered/stale {}, refused {}; tracking rms {:.2} → {:.2} mm (trend {:+.2} mm/h, max {:.2} mm)",
            r.site, r.intervals, r.rss_first_kib, r.rss_last_kib, r.rss_max_kib, r.rss_slope_kib_per_h,
            r.late_ticks_total, r.late_per_interval_mean, r.late_first_half_mean, r.late_second_half_mean,
            r.late_slope_per_interval_per_h, r.worst_lateness_ms, r.max_consecutive_late, r.reordered_total, r.refused_total,
            r.tracking_rms_first_mm, r.tracking_rms_last_mm, r.tracking_rms_slope_mm_per_h, r.tracking_max_mm
        );
    }
    let json = serde_json::json!({
        "duration_s": a.duration,
        "every_s": a.every,
        "delay_ms": a.delay_ms,
        "jitter_ms": a.jitter_ms,
        "loss": a.loss,
        "operator_exit": op_status.code(),
        "remote_exit": remote_status.code(),
        "sites": reports,
        "operator_rows": op_rows,
        "remote_rows": remote_rows,
    });
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {p:?}"))?;
    }
    if !op_status.success() || !remote_status.success() {
        bail!("a site failed: operator {op_status}, remote {remote_status}");
    }
    Ok(())
}
