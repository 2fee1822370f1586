//! What the demo says about a run: the remote's summary as far as the
//! operator site reads it, the verdict, and the printed lines.
//!
//! ```text
//! verdict   remote failed   the remote site exited non-zero or wrote no summary
//!           unstable        the channel created more than UNSTABLE_ENERGY (docs/COMPONENTS.md)
//!           faults          the remote held or refused for a fault (by kind), or an arm stopped
//!           clean           no fault, no safety hold but the intended ones, the channel passive
//! ```
//! (the first that holds, in this order).
//! A run that is not clean fails the demo (exit 1) unless `--expect-faults`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use teleop_link::passivity::PortEnergy;
use teleop_link::site_clock::CutReport;
use teleop_link::wire::RejectCounts;

use crate::telemetry::RunSummary;

/// Energy the channel may create before a run counts as unstable (J): the
/// delay study's line (docs/COMPONENTS.md, "Stability versus delay").
pub const UNSTABLE_ENERGY: f64 = 0.01;

/// What the demo reads back from the remote site's summary (the operator
/// site does not depend on the remote site's crate).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default)]
pub struct RemoteView {
    pub ticks: u64,
    pub late_ticks: u64,
    pub holding_ticks: u64,
    pub contact_peak_n: f64,
    pub link_contact_peak_n: f64,
    pub tool_speed_max: f64,
    pub passivity: PortEnergy,
    pub rejected: RejectCounts,
    pub phase_lock: teleop_site::phase_lock::PhaseLockReport,
    /// Fault counts by kind (the gain refusals by reason, nested).
    pub faults: BTreeMap<String, serde_json::Value>,
    pub arm: teleop_core::arm_io::ArmReport,
    pub failure: Option<String>,
}

impl RemoteView {
    /// The faults that counted, by kind (`gains_refused.underdamped`, …).
    pub fn faults_by_kind(&self) -> Vec<(String, u64)> {
        let mut out = Vec::new();
        for (k, v) in &self.faults {
            match v {
                serde_json::Value::Object(m) => {
                    for (r, n) in m {
                        if let Some(n) = n.as_u64().filter(|n| *n > 0) {
                            out.push((format!("{k}.{r}"), n));
                        }
                    }
                }
                v => {
                    if let Some(n) = v.as_u64().filter(|n| *n > 0) {
                        out.push((k.clone(), n));
                    }
                }
            }
        }
        out
    }
}

/// The run's verdict (module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Verdict {
    Clean,
    Faults { faults: Vec<(String, u64)> },
    Unstable { created_j: f64 },
    RemoteFailed { why: String },
}

impl Verdict {
    /// Judges a run: the remote's view (None: it wrote no summary), its
    /// exit, the operator's summary and the channel's created energy.
    pub fn of(
        operator: &RunSummary,
        remote: Option<&RemoteView>,
        remote_ok: Result<(), String>,
        created: f64,
    ) -> Self {
        let remote = match (remote, remote_ok) {
            (_, Err(why)) => return Verdict::RemoteFailed { why },
            (None, Ok(())) => {
                return Verdict::RemoteFailed {
                    why: "it wrote no summary".into(),
                }
            }
            (Some(r), Ok(())) => r,
        };
        let mut faults = remote.faults_by_kind();
        let stop = |who: &str, a: &teleop_core::arm_io::ArmReport| {
            a.stop_reason
                .filter(|r| *r != teleop_core::arm_io::StopReason::Shutdown)
                .map(|r| (format!("{who} arm stopped: {r}"), 1))
        };
        faults.extend(stop("slave", &remote.arm));
        faults.extend(stop("master", &operator.arm));
        if let Some(f) = &operator.run.failure {
            faults.push((f.clone(), 1));
        }
        // An unstable channel first: the faults it causes follow from it.
        if created > UNSTABLE_ENERGY {
            Verdict::Unstable { created_j: created }
        } else if !faults.is_empty() {
            Verdict::Faults { faults }
        } else {
            Verdict::Clean
        }
    }

    pub fn is_clean(&self) -> bool {
        *self == Verdict::Clean
    }

    /// The verdict line's text.
    pub fn line(&self) -> String {
        match self {
            Verdict::Clean => "clean: no fault, no unintended hold, the channel passive".into(),
            Verdict::Faults { faults } => {
                let list: Vec<String> = faults.iter().map(|(k, n)| format!("{k} {n}")).collect();
                format!("FAULTS: {}", list.join(", "))
            }
            Verdict::Unstable { created_j } => format!(
                "UNSTABLE: the channel created {created_j:+.3} J (above {UNSTABLE_ENERGY} J a run is unstable)"
            ),
            Verdict::RemoteFailed { why } => {
                format!("REMOTE FAILED: {why}; its numbers below are not measured")
            }
        }
    }
}

/// Prints the run: the verdict first, then what each site measured
/// (labelled by who measured it; "not measured" for a remote that wrote
/// nothing).
pub fn print(s: &RunSummary, remote: Option<&RemoteView>, created: f64, verdict: &Verdict) {
    let nm = "not measured";
    println!("demo summary (both sites, real Zenoh sessions over loopback TCP)");
    println!("  verdict                 {}", verdict.line());
    println!(
        "  tracking error          rms {:.2} mm, max {:.2} mm (at the operator: the slave's tool against the target)",
        s.tracking_rms_m * 1e3,
        s.tracking_max_m * 1e3
    );
    match remote {
        Some(r) if r.link_contact_peak_n > 0.0 => println!(
            "  contact force (remote)  peak {:.2} N at the tool, {:.2} N on the links",
            r.contact_peak_n, r.link_contact_peak_n
        ),
        Some(r) => println!(
            "  contact force (remote)  peak {:.2} N at the tool",
            r.contact_peak_n
        ),
        None => println!("  contact force (remote)  {nm}"),
    }
    println!(
        "  force felt (operator)   peak {:.2} N rendered at the handle; the slave's wrench as the operator heard it: peak {:.2} N",
        s.felt_peak_n, s.contact_peak_n
    );
    match remote {
        Some(r) => {
            println!(
                "  slave holding           {} of {} ticks (before the first command and after the last, and any fault's)",
                r.holding_ticks, r.ticks
            );
            let faults = r.faults_by_kind();
            if faults.is_empty() {
                println!("  remote faults           none");
            } else {
                let list: Vec<String> = faults.iter().map(|(k, n)| format!("{k} {n}")).collect();
                println!("  remote faults           {}", list.join(", "));
            }
            println!("  slave tool speed        max {:.3} m/s", r.tool_speed_max);
        }
        None => {
            println!("  slave holding           {nm}");
            println!("  remote faults           {nm}");
        }
    }
    println!(
        "  round trip              p50 {:.2} ms, p99 {:.2} ms (a command's tick to the tick using its answer; at arrival {:.2} / {:.2} ms)",
        s.round_trip_p50_ms,
        s.round_trip_p99_ms,
        s.round_trip_at_arrival.p50_ms,
        s.round_trip_at_arrival.p99_ms
    );
    match remote {
        Some(r) => {
            let p = &r.phase_lock;
            println!(
                "  remote tick phase       lock {}, margin {:.2} ms: commands waited p50 {:.2} ms, p99 {:.2} ms; {} of {} ticks locked, {} missed",
                if p.clocked_by_arm {
                    "off (the robot clocks the tick)"
                } else if p.enabled {
                    "on"
                } else {
                    "off"
                },
                p.margin_ms,
                p.command_wait.p50_ms,
                p.command_wait.p99_ms,
                p.locked_ticks,
                p.locked_ticks + p.free_ticks,
                p.missed_ticks
            );
            println!(
                "  passivity ({:<4})        channel created {:+.3} J ({}); dissipated operator {:.3} J, remote yielded {} ticks",
                s.passivity_mode,
                created,
                if created > UNSTABLE_ENERGY {
                    "above the 0.01 J of an unstable run"
                } else {
                    "passive: at most 0.01 J"
                },
                s.passivity.dissipated,
                r.passivity.active_steps
            );
            println!(
                "  late ticks              operator {}, remote {}",
                s.run.late_ticks, r.late_ticks
            );
        }
        None => {
            println!("  remote tick phase       {nm}");
            println!(
                "  passivity ({:<4})        the operator's port alone: dissipated {:.3} J; the channel {nm}",
                s.passivity_mode, s.passivity.dissipated
            );
            println!(
                "  late ticks              operator {}, remote {nm}",
                s.run.late_ticks
            );
        }
    }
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
        remote.map_or_else(|| nm.to_string(), |r| r.rejected.rejected().to_string())
    );
    if let Some(cut) = &s.cut {
        print_cut(cut);
    }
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

fn print_cut(cut: &CutReport) {
    let last = cut
        .last_follow_s
        .map_or("none".into(), |t| format!("{t:.3} s"));
    println!(
        "  link cut (--cut-after)  the slave's states stopped at {:.3} s; the last engaged command {last}",
        cut.at_s
    );
}
