//! Per-interval statistics of a long run (soak): memory, late ticks, messages
//! and tracking error, one JSON line per interval appended to a file and
//! flushed, so a run that dies still leaves every finished interval behind.
//!
//! The control loop calls [`IntervalStats::track`] each tick (a few flops) and
//! [`IntervalStats::due`]; once per interval (default 60 s) [`IntervalStats::emit`]
//! reads `/proc/self/status` and writes one line: the only allocation and I/O,
//! once a minute, never per tick.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// `--stats FILE --stats-every S`, the same on both site programs.
#[derive(Clone, Debug, clap::Args)]
#[command(next_help_heading = "Statistics")]
pub struct StatsArgs {
    /// Append one JSON line of statistics (memory, late ticks, messages, tracking) per
    /// interval to this file (soak runs).
    #[arg(long, value_name = "FILE")]
    pub stats: Option<std::path::PathBuf>,
    /// The --stats interval (s).
    #[arg(long, default_value_t = 60.0)]
    pub stats_every: f64,
}

impl Default for StatsArgs {
    fn default() -> Self {
        StatsArgs {
            stats: None,
            stats_every: 60.0,
        }
    }
}

/// Running totals a site passes at each interval's end.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Totals {
    pub ticks: u64,
    pub late_ticks: u64,
    pub accepted: u64,
    /// Out of order, duplicate or stale: what jitter and delay produce.
    pub reordered: u64,
    /// Malformed, wrong version, non-finite, absurd, from the future, a
    /// sequence jump, or from another session.
    pub refused: u64,
    pub holding_ticks: u64,
}

impl Totals {
    /// The message part of the totals from a stream's reject counts.
    pub fn messages(c: &teleop_link::wire::RejectCounts) -> (u64, u64, u64) {
        (
            c.accepted,
            c.out_of_order + c.duplicate + c.stale,
            c.malformed
                + c.version
                + c.non_finite
                + c.absurd
                + c.future
                + c.seq_jump
                + c.other_sender,
        )
    }
}

/// One interval's line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntervalRow {
    /// Which site wrote it.
    pub site: String,
    /// End of the interval (s since the run started).
    pub t_s: f64,
    /// Resident memory at the interval's end (KiB), 0 where /proc is missing.
    pub rss_kib: u64,
    pub ticks: u64,
    pub late_ticks: u64,
    /// Longest run of late ticks and the largest lateness in the interval.
    pub max_consecutive_late: u64,
    pub worst_lateness_ms: f64,
    /// Messages accepted, dropped as reordered/duplicate/stale, and refused as bad, in the interval.
    pub accepted: u64,
    pub reordered: u64,
    pub refused: u64,
    pub holding_ticks: u64,
    /// Tracking error over the ticks that tracked (mm): rms and largest.
    pub tracking_rms_mm: f64,
    pub tracking_max_mm: f64,
    /// Ticks that tracked (following, with a fresh peer): a dead link shows here.
    #[serde(default)]
    pub tracked_ticks: u64,
}

/// The per-interval accumulator of one site.
#[derive(Debug)]
pub struct IntervalStats {
    site: &'static str,
    every: f64,
    next: f64,
    out: Option<std::fs::File>,
    previous: Totals,
    /// The receiver's counts as last read (a busy mailbox keeps the previous).
    counts: teleop_link::wire::RejectCounts,
    sq: f64,
    n: u64,
    max: f64,
}

/// Resident set size of this process (KiB), from `/proc/self/status`.
pub fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

impl IntervalStats {
    /// Every `every` seconds (> 0), appending lines to `path` (created or truncated).
    pub fn new(site: &'static str, every: f64, path: &Path) -> std::io::Result<Self> {
        if !(every.is_finite() && every > 0.0) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("--stats-every must be > 0 s, got {every}"),
            ));
        }
        Ok(IntervalStats {
            site,
            every,
            next: every,
            out: Some(std::fs::File::create(path)?),
            previous: Totals::default(),
            counts: Default::default(),
            sq: 0.0,
            n: 0,
            max: 0.0,
        })
    }

    /// The site program's `--stats FILE --stats-every S`, when given.
    pub fn open(site: &'static str, stats: &StatsArgs) -> std::io::Result<Option<Self>> {
        stats
            .stats
            .as_ref()
            .map(|path| {
                Self::new(site, stats.stats_every, path).map_err(|e| {
                    std::io::Error::new(e.kind(), format!("--stats {}: {e}", path.display()))
                })
            })
            .transpose()
    }

    /// One tick's tracking error (m).
    #[inline]
    pub fn track(&mut self, error: f64) {
        self.sq += error * error;
        self.n += 1;
        self.max = self.max.max(error);
    }

    /// The interval ended at `now`.
    #[inline]
    pub fn due(&self, now: f64) -> bool {
        now >= self.next
    }

    /// Closes the interval at `now` with the run's totals and the interval's
    /// worst lateness (s) and longest late run; writes and flushes its line.
    pub fn emit(
        &mut self,
        now: f64,
        totals: Totals,
        worst_lateness: f64,
        max_consecutive_late: u64,
    ) -> IntervalRow {
        let p = self.previous;
        let row = IntervalRow {
            site: self.site.to_string(),
            t_s: now,
            rss_kib: rss_kib(),
            ticks: totals.ticks - p.ticks,
            late_ticks: totals.late_ticks - p.late_ticks,
            max_consecutive_late,
            worst_lateness_ms: worst_lateness * 1e3,
            accepted: totals.accepted - p.accepted,
            reordered: totals.reordered - p.reordered,
            refused: totals.refused - p.refused,
            holding_ticks: totals.holding_ticks - p.holding_ticks,
            tracking_rms_mm: if self.n > 0 {
                1e3 * (self.sq / self.n as f64).sqrt()
            } else {
                0.0
            },
            tracking_max_mm: 1e3 * self.max,
            tracked_ticks: self.n,
        };
        self.previous = totals;
        self.sq = 0.0;
        self.n = 0;
        self.max = 0.0;
        while self.next <= now {
            self.next += self.every;
        }
        if let Some(f) = &mut self.out {
            let ok = serde_json::to_writer(&mut *f, &row).is_ok()
                && f.write_all(b"\n").is_ok()
                && f.flush().is_ok();
            if !ok {
                tracing::warn!(
                    "{}: cannot write the interval statistics; stopped writing them",
                    self.site
                );
                self.out = None;
            }
        }
        row
    }
}

impl IntervalStats {
    /// Closes the interval from a site loop's own counters: its ticks and
    /// holding ticks so far, its rate loop (whose interval figures it takes)
    /// and its receiver's counts when they could be read (None: the mailbox was
    /// busy, the counts last read stand). Returns None when no tick ran since
    /// the last interval (the run ended on an interval's boundary).
    pub fn emit_run(
        &mut self,
        now: f64,
        ticks: u64,
        holding_ticks: u64,
        rate: &mut crate::rate_loop::RateLoop,
        counts: Option<teleop_link::wire::RejectCounts>,
    ) -> Option<IntervalRow> {
        if let Some(c) = counts {
            self.counts = c;
        }
        if ticks == self.previous.ticks {
            return None;
        }
        let (worst, streak) = rate.take_interval();
        let (accepted, reordered, refused) = Totals::messages(&self.counts);
        let totals = Totals {
            ticks,
            late_ticks: rate.late_ticks,
            accepted,
            reordered,
            refused,
            holding_ticks,
        };
        Some(self.emit(now, totals, worst, streak))
    }
}

/// Reads a file of interval lines.
pub fn read_rows(path: &Path) -> std::io::Result<Vec<IntervalRow>> {
    let text = std::fs::read_to_string(path)?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l)
                .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_carry_differences_and_reset_the_tracking_error() {
        let path = std::env::temp_dir().join(format!("interval-{}.jsonl", std::process::id()));
        let mut s = IntervalStats::new("t", 1.0, &path).unwrap();
        s.track(0.003);
        s.track(0.004);
        assert!(!s.due(0.5) && s.due(1.0));
        let totals = Totals {
            ticks: 1000,
            late_ticks: 3,
            accepted: 990,
            reordered: 2,
            refused: 1,
            holding_ticks: 10,
        };
        let a = s.emit(1.0, totals, 0.002, 2);
        assert!((a.tracking_rms_mm - (12.5f64).sqrt()).abs() < 1e-9);
        assert_eq!(a.tracking_max_mm, 4.0);
        let b = s.emit(
            2.0,
            Totals {
                ticks: 2000,
                ..totals
            },
            0.0,
            0,
        );
        assert_eq!((b.ticks, b.late_ticks, b.accepted), (1000, 0, 0));
        assert_eq!(b.tracking_rms_mm, 0.0);
        let rows = read_rows(&path).unwrap();
        assert_eq!(rows, vec![a, b]);
        if cfg!(target_os = "linux") {
            assert!(rows[0].rss_kib > 0);
        }
        let _ = std::fs::remove_file(path);
    }
}
