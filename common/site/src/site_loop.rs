//! The fixed-rate loop both site programs run, in copper's two phases: each
//! period the site's tick (the critical path: receive, read the arm, step,
//! write, send), then its bookkeeping (summaries, plots, statistics), which
//! never holds the next tick up.
//!
//! ```text
//! let mut lp = SiteLoop::start("remote", period, clock, duration, &stats, &realtime)?;
//! while let Some(tick) = lp.wait_tick() {
//!     let out = node.tick(tick.now, rx.take(tick.now).as_ref(), arm, &mut state);   // tick
//!     tx.send(..);
//!     telemetry.observe(tick, &out, ..);                                          // bookkeeping
//!     lp.observed(tick.t, holding, || rx.try_counts());
//! }
//! let run = lp.finish(holding, counts);
//! ```
//!
//! Start order: the loop enters real-time scheduling last, after every other
//! thread (session, logger, workers) was made, so that they stay time-shared
//! (threads inherit their creator's policy; see [`crate::realtime`]).
//!
//! Ending: a run ends at its duration, or when SIGINT (Ctrl-C) or SIGTERM
//! asks it to ([`SiteLoop::stop_requested`]): each site then winds down on
//! its own ticks (the remote holds and brakes its slave, the operator
//! disengages it) and writes its summary; a second signal exits at once
//! (status 1). Once started, the loop says so on one line (`… site:
//! running …`), which is what a script or a test waits for.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};
use teleop_link::site_clock::SiteClock;
use teleop_link::wire::RejectCounts;

use crate::interval_stats::{IntervalStats, StatsArgs};
use crate::rate_loop::RateLoop;
use crate::realtime::RealtimeArgs;

/// One tick's times.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tick {
    /// Run time: seconds since the site started (run length, statistics, cuts).
    pub t: f64,
    /// Site time (what messages are stamped with): `t` through the site clock.
    pub now: f64,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunEnd {
    /// Its `--duration` (or the scenario's) was reached.
    #[default]
    Duration,
    /// SIGINT or SIGTERM asked it to end; it wound down first.
    Signal,
    /// The operator quit (the keyboard's `q`).
    Quit,
    /// The arm failed (the summary's `failure` says how).
    Failure,
}

/// The flag SIGINT and SIGTERM set, registered once per process: the
/// first signal sets it, a second one exits at once with status 1. One
/// thread of its own takes the signals in turn (signal-hook's iterator), so
/// of two signals handled at the same instant exactly one is the second (a
/// flag tested and then set in the handler, signal-hook's conditional
/// shutdown, lets both through when two threads take them at once).
fn stop_flag() -> &'static Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        let registered = signal_hook::iterator::Signals::new([
            signal_hook::consts::SIGINT,
            signal_hook::consts::SIGTERM,
        ])
        .and_then(|mut signals| {
            std::thread::Builder::new()
                .name("signals".into())
                .spawn(move || {
                    for _ in signals.forever() {
                        if f.swap(true, Ordering::SeqCst) {
                            std::process::exit(1);
                        }
                    }
                })
                .map(|_| ())
        });
        if let Err(e) = registered {
            tracing::warn!(
                "SIGINT and SIGTERM not handled ({e}): they will end the run without a summary"
            );
        }
        flag
    })
}

/// What every site's run reports about its loop; flattened into each
/// site's summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopSummary {
    /// How the control thread was scheduled: `fifo 80`, `normal`, `normal (refused: …)`.
    pub scheduling: String,
    pub ticks: u64,
    pub late_ticks: u64,
    pub max_consecutive_late: u64,
    /// The largest lateness of a tick (ms) and when it happened (s into the run).
    pub worst_lateness_ms: f64,
    pub worst_lateness_at_s: f64,
    /// Why the run ended, when (s into the run), and the arm's failure if
    /// that was why.
    pub ended_by: RunEnd,
    pub ended_at_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

/// The loop: its clock, its length, its statistics.
#[derive(Debug)]
pub struct SiteLoop {
    pub rate: RateLoop,
    pub clock: SiteClock,
    duration: Option<f64>,
    stats: Option<IntervalStats>,
    summary: LoopSummary,
}

impl SiteLoop {
    /// Enters the scheduling `realtime` asks for (last: module doc) and
    /// opens the interval statistics. `site` names the site in logs and
    /// statistics; `duration` None runs until killed.
    pub fn start(
        site: &'static str,
        period: f64,
        clock: SiteClock,
        duration: Option<f64>,
        stats: &StatsArgs,
        realtime: &RealtimeArgs,
    ) -> anyhow::Result<Self> {
        let stats = IntervalStats::open(site, stats)?;
        stop_flag();
        let scheduling = crate::realtime::enter(realtime)?.label();
        tracing::info!("{site} site: control thread {scheduling}");
        let length = duration.map_or_else(
            || "until Ctrl-C (SIGINT) or SIGTERM".to_string(),
            |d| format!("for {d} s (Ctrl-C ends it sooner)"),
        );
        tracing::info!(
            "{site} site: running at {:.0} Hz {length}; the summary comes at the end",
            1.0 / period
        );
        Ok(Self {
            rate: RateLoop::new(clock.epoch, period),
            clock,
            duration,
            stats,
            summary: LoopSummary {
                scheduling,
                ..Default::default()
            },
        })
    }

    /// Whether SIGINT or SIGTERM asked the run to end (the site winds
    /// down on its next ticks, then stops calling [`SiteLoop::wait_tick`]).
    pub fn stop_requested(&self) -> bool {
        stop_flag().load(Ordering::Relaxed)
    }

    /// Ends the run early, saying why (`failure`: the arm's).
    pub fn end(&mut self, why: RunEnd, failure: Option<String>) {
        self.summary.ended_by = why;
        self.summary.failure = failure;
    }

    /// Waits for the next tick; None when the run's length is reached.
    pub fn wait_tick(&mut self) -> Option<Tick> {
        let t = self.rate.wait_next();
        if self.duration.is_some_and(|d| t >= d) {
            return None;
        }
        self.summary.ended_at_s = t;
        self.summary.ticks += 1;
        Some(Tick {
            t,
            now: self.clock.at(t),
        })
    }

    /// Feeds the interval statistics the tracking error of a tick that had one.
    pub fn track(&mut self, error: f64) {
        if let Some(s) = &mut self.stats {
            s.track(error);
        }
    }

    /// The end of a tick's bookkeeping: closes an interval of the statistics
    /// when one is due, with the holding ticks so far and the receiver's
    /// counts (`counts` is asked only then; None: its mailbox was busy).
    pub fn observed(
        &mut self,
        t: f64,
        holding_ticks: u64,
        counts: impl FnOnce() -> Option<RejectCounts>,
    ) {
        if let Some(s) = self.stats.as_mut().filter(|s| s.due(t)) {
            s.emit_run(
                t,
                self.summary.ticks,
                holding_ticks,
                &mut self.rate,
                counts(),
            );
        }
    }

    /// Closes the last, partial interval and reports the loop.
    pub fn finish(mut self, holding_ticks: u64, counts: RejectCounts) -> LoopSummary {
        if let Some(s) = &mut self.stats {
            let t = self.clock.run_time();
            s.emit_run(
                t,
                self.summary.ticks,
                holding_ticks,
                &mut self.rate,
                Some(counts),
            );
        }
        let r = &self.rate;
        LoopSummary {
            late_ticks: r.late_ticks,
            max_consecutive_late: r.max_consecutive_late,
            worst_lateness_ms: r.worst_lateness * 1e3,
            worst_lateness_at_s: r.worst_lateness_at,
            ..self.summary
        }
    }
}
