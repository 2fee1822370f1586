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
        let scheduling = crate::realtime::enter(realtime)?.label();
        tracing::info!("{site} site: control thread {scheduling}");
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

    /// Waits for the next tick; None when the run's length is reached.
    pub fn wait_tick(&mut self) -> Option<Tick> {
        let t = self.rate.wait_next();
        if self.duration.is_some_and(|d| t >= d) {
            return None;
        }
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
