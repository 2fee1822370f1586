//! The remote site's tick locked to the phase of the operator's commands.
//!
//! Free-running, the remote's 1 kHz tick sits at a random phase to the
//! operator's: a command waits up to a period for the remote's tick, and the
//! state it answers may miss the operator's next tick, so the force loop's
//! round trip is one or two operator periods by chance. Locked, each tick
//! runs `margin` after the commands' arrival, and the answer reaches the
//! operator within the same period.
//!
//! ```text
//! wait_k  = now_k − arrival_k                       the command's wait at tick k
//! e_k     = wrap(wait_k − margin)  ∈ [−P/2, P/2)    phase error
//! shift_k = clamp(−gain · clamp(e_k, ±P/4), ±max_slew · P)
//! deadline_{k+1} = deadline_k + P + shift_k
//! ```
//! A first-order loop on the phase: its time constant is 1/gain ticks, its
//! steady error under a clock-rate difference ρ is ρ P / gain (100 ppm at
//! gain 0.05: 2 µs). One error counts at most P/4, so a command held up by a
//! stall moves the phase little. The tick never waits for a command: its
//! deadline is set before the command comes, each interval stays within
//! P (1 ± max_slew), and when no command has come for `free_after` the
//! loop keeps its last phase and runs free at its own period.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use teleop_core::Invalid;

/// The `[phase_lock]` section of the remote's configuration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhaseLockSettings {
    /// Lock the tick to the commands' arrival [true].
    pub enabled: bool,
    /// How long after a command's expected arrival the tick runs (s), 0 .. period/2 [0.0003].
    pub margin: f64,
    /// Fraction of the phase error corrected per tick, (0, 1] [0.05].
    pub gain: f64,
    /// Largest change of one interval, as a fraction of the period, (0, 0.5] [0.05].
    pub max_slew: f64,
    /// Run free after this long without a command (s), > 0 [0.02].
    pub free_after: f64,
}

impl Default for PhaseLockSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            margin: 3e-4,
            gain: 0.05,
            max_slew: 0.05,
            free_after: 0.02,
        }
    }
}

impl PhaseLockSettings {
    /// Checks the ranges against the loop's `period`; the error names the
    /// field (under `section`), its value and the allowed range.
    pub fn validate(&self, section: &str, period: f64) -> Result<(), Invalid> {
        let bad = |field: &str, v: f64, allowed: String| {
            Err(Invalid::new(format!("{section}.{field}"), v, allowed))
        };
        if !(self.margin.is_finite() && self.margin >= 0.0 && self.margin <= period / 2.0) {
            return bad(
                "margin",
                self.margin,
                format!("must be in [0, {}] s (half the period)", period / 2.0),
            );
        }
        if !(self.gain.is_finite() && self.gain > 0.0 && self.gain <= 1.0) {
            return bad("gain", self.gain, "must be in (0, 1]".into());
        }
        if !(self.max_slew.is_finite() && self.max_slew > 0.0 && self.max_slew <= 0.5) {
            return bad("max_slew", self.max_slew, "must be in (0, 0.5]".into());
        }
        if !(self.free_after.is_finite() && self.free_after > 0.0) {
            return bad(
                "free_after",
                self.free_after,
                "must be finite and > 0 s".into(),
            );
        }
        Ok(())
    }
}

/// A distribution of durations, recorded without allocating (microsecond
/// resolution, 3 significant digits, up to 60 s; longer ones count as 60 s).
#[derive(Clone, Debug)]
pub struct Durations(Histogram<u64>);

impl Default for Durations {
    fn default() -> Self {
        Self(Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds"))
    }
}

impl Durations {
    /// Records `seconds` (negative ones as zero).
    pub fn record(&mut self, seconds: f64) {
        let us = (seconds.max(0.0) * 1e6).round() as u64;
        self.0.saturating_record(us.max(1));
    }

    pub fn len(&self) -> u64 {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The `q` quantile (0..1) in milliseconds; 0 when empty.
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.0.is_empty() {
            0.0
        } else {
            self.0.value_at_quantile(q) as f64 * 1e-3
        }
    }

    /// Samples, p50, p99 and max, for summaries.
    pub fn report(&self) -> Distribution {
        Distribution {
            samples: self.len(),
            p50_ms: self.quantile_ms(0.5),
            p99_ms: self.quantile_ms(0.99),
            max_ms: if self.0.is_empty() {
                0.0
            } else {
                self.0.max() as f64 * 1e-3
            },
        }
    }
}

/// A duration's distribution in a summary (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    pub samples: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// Whether the loop follows the commands' phase now.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LockState {
    /// No command yet, or none for `free_after`: the loop's own clock.
    Free,
    /// Commands arrive; each tick's deadline follows their phase.
    Locked,
}

/// The phase lock's state and statistics.
#[derive(Clone, Debug)]
pub struct PhaseLock {
    pub settings: PhaseLockSettings,
    period: f64,
    last_command: Option<f64>,
    pub state: LockState,
    /// The commands' waits (arrival → tick) and the phase errors |e|.
    pub waits: Durations,
    pub errors: Durations,
    pub locked_ticks: u64,
    pub free_ticks: u64,
    /// Ticks while locked that took no new command.
    pub missed_ticks: u64,
}

impl PhaseLock {
    pub fn new(settings: PhaseLockSettings, period: f64) -> Self {
        Self {
            settings,
            period,
            last_command: None,
            state: LockState::Free,
            waits: Durations::default(),
            errors: Durations::default(),
            locked_ticks: 0,
            free_ticks: 0,
            missed_ticks: 0,
        }
    }

    /// `x` wrapped into [−P/2, P/2).
    fn wrap(&self, x: f64) -> f64 {
        let p = self.period;
        x - p * ((x + p / 2.0) / p).floor()
    }

    /// One tick at `now` that took a command which arrived at `arrived`
    /// (None: no new command), both on this site's clock. Returns the shift
    /// (s) to add to the next deadline; 0 when off or running free.
    pub fn observe(&mut self, now: f64, arrived: Option<f64>) -> f64 {
        let s = self.settings;
        // The phase error of the command taken, if one was.
        let error = arrived.map(|a| self.wrap(now - a - s.margin));
        if let (Some(a), Some(e)) = (arrived, error) {
            self.last_command = Some(now);
            self.waits.record(now - a);
            self.errors.record(e.abs());
            if s.enabled {
                self.state = LockState::Locked;
            }
        } else if self.last_command.is_none_or(|t| now - t > s.free_after) {
            self.state = LockState::Free;
        }
        match self.state {
            LockState::Free => {
                self.free_ticks += 1;
                0.0
            }
            LockState::Locked => {
                self.locked_ticks += 1;
                let Some(e) = error else {
                    self.missed_ticks += 1;
                    return 0.0;
                };
                let p = self.period;
                let e = e.clamp(-p / 4.0, p / 4.0);
                (-s.gain * e).clamp(-s.max_slew * p, s.max_slew * p)
            }
        }
    }

    /// The run's figures for the summary.
    pub fn report(&self) -> PhaseLockReport {
        PhaseLockReport {
            enabled: self.settings.enabled,
            margin_ms: self.settings.margin * 1e3,
            locked_ticks: self.locked_ticks,
            free_ticks: self.free_ticks,
            missed_ticks: self.missed_ticks,
            command_wait: self.waits.report(),
            phase_error: self.errors.report(),
            clocked_by_arm: false,
        }
    }
}

/// What the summary says of the phase lock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseLockReport {
    pub enabled: bool,
    /// The arm clocked the tick (a robot's states): the lock only measured.
    #[serde(default)]
    pub clocked_by_arm: bool,
    pub margin_ms: f64,
    pub locked_ticks: u64,
    pub free_ticks: u64,
    /// Ticks while locked that found no new command.
    pub missed_ticks: u64,
    /// How long each command used waited for the tick (arrival → tick).
    pub command_wait: Distribution,
    /// |wait − margin| wrapped to half a period: how far off the phase was.
    pub phase_error: Distribution,
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: f64 = 1e-3;

    /// The lock after the run, each tick's (time, the wait of the command it took), the intervals.
    type Run = (PhaseLock, Vec<(f64, Option<f64>)>, Vec<f64>);

    /// The remote's ticks against commands arriving every `op_period` from
    /// `first` on with `jitter(k)` added; returns the lock and each tick's (time, wait).
    fn run(
        settings: PhaseLockSettings,
        first: f64,
        op_period: f64,
        ticks: usize,
        jitter: impl Fn(usize) -> f64,
        stop_after: Option<f64>,
    ) -> Run {
        let mut lock = PhaseLock::new(settings, P);
        let mut deadline = 0.0;
        let mut next = 0usize;
        let mut out = Vec::new();
        let mut intervals = Vec::new();
        let mut last = None;
        for _ in 0..ticks {
            let now = deadline;
            // The newest command arrived by now (latest wins).
            let mut arrived = None;
            loop {
                let a = first + next as f64 * op_period + jitter(next);
                if a > now || stop_after.is_some_and(|s| a > s) {
                    break;
                }
                arrived = Some(a);
                next += 1;
            }
            let shift = lock.observe(now, arrived);
            out.push((now, arrived.map(|a| now - a)));
            if let Some(l) = last {
                intervals.push(now - l);
            }
            last = Some(now);
            deadline += P + shift;
        }
        (lock, out, intervals)
    }

    #[test]
    fn locks_to_the_arrival_phase_from_any_start() {
        let s = PhaseLockSettings::default();
        for k in 0..20 {
            let first = k as f64 * P / 20.0 + 1e-6;
            let (lock, out, intervals) = run(s, first, P, 400, |_| 0.0, None);
            // After 200 ticks (10 time constants) every command waits the margin.
            for (t, wait) in &out[200..] {
                let w = wait.expect("a command every tick once locked");
                assert!(
                    (w - s.margin).abs() < 2e-6,
                    "start phase {first}: wait {w} at {t}"
                );
            }
            assert_eq!(lock.state, LockState::Locked);
            for i in &intervals {
                assert!((i - P).abs() <= s.max_slew * P + 1e-12, "interval {i}");
            }
        }
    }

    #[test]
    fn follows_a_clock_of_another_rate() {
        // The operator's clock 200 ppm slow, then fast: arrivals drift through the period.
        let s = PhaseLockSettings::default();
        for rho in [2e-4, -2e-4] {
            let (_, out, _) = run(s, 3e-4, P * (1.0 + rho), 20_000, |_| 0.0, None);
            for (_, wait) in &out[500..] {
                let w = wait.expect("no tick without its command");
                // Steady error ρ P / gain = 4 µs.
                assert!((w - s.margin).abs() < 6e-6, "ρ {rho}: wait {w}");
            }
        }
        // Unlocked, the same drift makes a tick find no command (or two) now and then.
        let off = PhaseLockSettings {
            enabled: false,
            ..s
        };
        let (_, out, _) = run(off, 3e-4, P * (1.0 + 2e-4), 20_000, |_| 0.0, None);
        assert!(out[500..].iter().any(|(_, w)| w.is_none()));
    }

    #[test]
    fn a_late_command_moves_the_phase_little() {
        let s = PhaseLockSettings::default();
        // Every 100th command 30 ms late (a stall on the way).
        let (lock, out, _) = run(
            s,
            4e-4,
            P,
            3000,
            |k| if k % 100 == 50 { 0.03 } else { 0.0 },
            None,
        );
        let waits: Vec<f64> = out[500..].iter().filter_map(|(_, w)| *w).collect();
        let near = waits
            .iter()
            .filter(|w| (**w - s.margin).abs() < 0.1 * P)
            .count();
        assert!(
            near as f64 > 0.95 * waits.len() as f64,
            "{near} of {}",
            waits.len()
        );
        assert_eq!(lock.state, LockState::Locked);
    }

    #[test]
    fn runs_free_when_commands_stop_and_relocks() {
        let s = PhaseLockSettings::default();
        let (lock, out, intervals) = run(s, 4e-4, P, 1000, |_| 0.0, Some(0.5));
        assert_eq!(lock.state, LockState::Free);
        // After the last command plus free_after, the period is the loop's own.
        let free_from = out
            .iter()
            .position(|(t, _)| *t > 0.5 + s.free_after + P)
            .expect("ticks after the stop");
        for i in &intervals[free_from..] {
            assert!((i - P).abs() < 1e-12, "free interval {i}");
        }
        assert!(lock.free_ticks > 400);
    }

    #[test]
    fn off_never_shifts() {
        let s = PhaseLockSettings {
            enabled: false,
            ..Default::default()
        };
        let (lock, _, intervals) = run(s, 7e-4, P, 500, |_| 0.0, None);
        assert!(intervals.iter().all(|i| (i - P).abs() < 1e-12));
        assert_eq!(lock.locked_ticks, 0);
        // It still measures: every command waited 0.3 ms.
        let r = lock.report();
        assert!((r.command_wait.p50_ms - 0.3).abs() < 0.002, "{r:?}");
    }

    #[test]
    fn bad_settings_name_the_field() {
        let bad = PhaseLockSettings {
            margin: 0.002,
            ..Default::default()
        };
        let Invalid { field, allowed, .. } = bad.validate("phase_lock", P).unwrap_err();
        assert_eq!(field, "phase_lock.margin");
        assert!(allowed.contains("0.0005"), "{allowed}");
        for (f, s) in [
            (
                "gain",
                PhaseLockSettings {
                    gain: 0.0,
                    ..Default::default()
                },
            ),
            (
                "max_slew",
                PhaseLockSettings {
                    max_slew: 0.7,
                    ..Default::default()
                },
            ),
            (
                "free_after",
                PhaseLockSettings {
                    free_after: f64::NAN,
                    ..Default::default()
                },
            ),
        ] {
            assert_eq!(
                s.validate("phase_lock", P).unwrap_err().field,
                format!("phase_lock.{f}")
            );
        }
        PhaseLockSettings::default()
            .validate("phase_lock", P)
            .unwrap();
    }

    #[test]
    fn durations_quantiles() {
        let mut d = Durations::default();
        for k in 1..=1000 {
            d.record(k as f64 * 1e-6);
        }
        let r = d.report();
        assert_eq!(r.samples, 1000);
        assert!((r.p50_ms - 0.5).abs() < 0.002, "{r:?}");
        assert!((r.p99_ms - 0.99).abs() < 0.002, "{r:?}");
        assert!((r.max_ms - 1.0).abs() < 0.002, "{r:?}");
        d.record(1e9);
        assert!((d.report().max_ms - 60_000.0).abs() < 60.0);
    }
}
