//! The sites' control clock: a fixed-rate loop on the wall clock.

/// A fixed-rate loop on the wall clock: sleeps to each tick's deadline and
/// counts late ticks (started more than one period after their deadline).
#[derive(Debug)]
pub struct RateLoop {
    epoch: std::time::Instant,
    period: f64,
    tick: u64,
    /// Added to every deadline from now on (s): the phase lock's shifts.
    offset: f64,
    /// Clocked from outside (a robot's states): no sleep; a tick is late
    /// when it starts more than a period after the last one's deadline.
    outside: Option<std::time::Instant>,
    consecutive: u64,
    pub late_ticks: u64,
    pub max_consecutive_late: u64,
    /// The largest lateness seen (s) and the tick time (s) it happened at.
    pub worst_lateness: f64,
    pub worst_lateness_at: f64,
    /// The same two since [`RateLoop::take_interval`] was last called.
    interval_worst_lateness: f64,
    interval_max_consecutive_late: u64,
}

impl RateLoop {
    pub fn new(epoch: std::time::Instant, period: f64) -> Self {
        Self {
            epoch,
            period,
            tick: 0,
            offset: 0.0,
            outside: None,
            consecutive: 0,
            late_ticks: 0,
            max_consecutive_late: 0,
            worst_lateness: 0.0,
            worst_lateness_at: 0.0,
            interval_worst_lateness: 0.0,
            interval_max_consecutive_late: 0,
        }
    }

    /// The worst lateness (s) and the longest run of late ticks since the last call; resets both.
    pub fn take_interval(&mut self) -> (f64, u64) {
        let r = (
            self.interval_worst_lateness,
            self.interval_max_consecutive_late,
        );
        self.interval_worst_lateness = 0.0;
        self.interval_max_consecutive_late = self.consecutive;
        r
    }

    /// Moves every later deadline by `dt` (s): the next interval is
    /// `period + dt` (the remote's phase lock, [`crate::phase_lock`]).
    pub fn shift(&mut self, dt: f64) {
        if dt.is_finite() {
            self.offset += dt;
        }
    }

    /// From now on something else clocks the loop (a robot whose states
    /// pace it, waited for before each tick): [`RateLoop::wait_next`]
    /// returns at once, and a tick is late when it comes more than a period
    /// after the one before was due (one period after it).
    pub fn clocked_outside(&mut self) {
        self.outside = Some(std::time::Instant::now());
    }

    /// Waits for the next tick; returns its time since the epoch (s).
    pub fn wait_next(&mut self) -> f64 {
        let now = std::time::Instant::now();
        let (at, deadline) = match &mut self.outside {
            Some(last) => {
                let deadline = *last + std::time::Duration::from_secs_f64(self.period);
                *last = now;
                ((deadline - self.epoch).as_secs_f64(), deadline.min(now))
            }
            None => {
                let at = (self.tick as f64 * self.period + self.offset).max(0.0);
                (at, self.epoch + std::time::Duration::from_secs_f64(at))
            }
        };
        if now < deadline {
            std::thread::sleep(deadline - now);
            self.consecutive = 0;
        } else if now - deadline > std::time::Duration::from_secs_f64(self.period) {
            let late = (now - deadline).as_secs_f64();
            if late > self.worst_lateness {
                self.worst_lateness = late;
                self.worst_lateness_at = at;
            }
            self.interval_worst_lateness = self.interval_worst_lateness.max(late);
            self.late_ticks += 1;
            self.consecutive += 1;
            self.max_consecutive_late = self.max_consecutive_late.max(self.consecutive);
            self.interval_max_consecutive_late =
                self.interval_max_consecutive_late.max(self.consecutive);
        } else {
            self.consecutive = 0;
        }
        self.tick += 1;
        self.epoch.elapsed().as_secs_f64()
    }
}
