//! Delay, jitter and loss inserted in a site's receive path, deterministic
//! under a seed (the kernel here has no netem; tests and demonstrations
//! insert delay in user space). A latest-wins mailbox sits behind it: of the
//! messages due, only the newest is handed on.
//!
//! ```text
//! arrival t_a → dropped with probability `loss`
//!             → due at t_a + delay + U(−jitter, +jitter)   (never before t_a)
//! ```
//! With jitter, messages can become due out of order; the receiver's
//! sequence check then rejects the older ones.

use std::collections::VecDeque;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Settings of the inserted channel (configuration keys `delay_ms`, `jitter_ms`, `loss`, `seed`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DelaySettings {
    /// One-way delay (ms) [0].
    pub delay_ms: f64,
    /// Uniform jitter half-width (ms) [0].
    pub jitter_ms: f64,
    /// Probability of dropping a message, 0..1 [0].
    pub loss: f64,
    /// Seed of the jitter and loss draws [0].
    pub seed: u64,
}

impl Default for DelaySettings {
    fn default() -> Self {
        Self {
            delay_ms: 0.0,
            jitter_ms: 0.0,
            loss: 0.0,
            seed: 0,
        }
    }
}

impl DelaySettings {
    /// Checks the ranges; the error names the option.
    pub fn validate(&self) -> Result<(), crate::Invalid> {
        use crate::Invalid;
        if !(self.delay_ms.is_finite() && (0.0..=10_000.0).contains(&self.delay_ms)) {
            return Err(Invalid::new(
                "--delay-ms",
                self.delay_ms,
                "must be in [0, 10000]",
            ));
        }
        if !(self.jitter_ms.is_finite()
            && self.jitter_ms >= 0.0
            && self.jitter_ms <= self.delay_ms.max(0.0) + 1000.0)
        {
            return Err(Invalid::new(
                "--jitter-ms",
                self.jitter_ms,
                "must be ≥ 0 and at most the delay + 1000",
            ));
        }
        if !(self.loss.is_finite() && (0.0..1.0).contains(&self.loss)) {
            return Err(Invalid::new("--loss", self.loss, "must be in [0, 1)"));
        }
        Ok(())
    }
}

/// The delaying receive path for messages of type T (bounded: at most
/// `capacity` messages in flight; the oldest is dropped when full).
#[derive(Debug)]
pub struct DelayLine<T> {
    pub settings: DelaySettings,
    rng: StdRng,
    queue: VecDeque<(f64, T)>,
    capacity: usize,
    /// Messages dropped by the inserted loss or a full queue.
    pub dropped: u64,
}

impl<T> DelayLine<T> {
    /// `capacity` is allocated once here.
    pub fn new(settings: DelaySettings, capacity: usize) -> Self {
        Self {
            rng: StdRng::seed_from_u64(settings.seed),
            settings,
            queue: VecDeque::with_capacity(capacity),
            capacity,
            dropped: 0,
        }
    }

    /// A message arrived at `now` (s).
    pub fn push(&mut self, now: f64, msg: T) {
        let s = &self.settings;
        if s.loss > 0.0 && self.rng.random::<f64>() < s.loss {
            self.dropped += 1;
            return;
        }
        let jitter = if s.jitter_ms > 0.0 {
            self.rng.random_range(-s.jitter_ms..=s.jitter_ms)
        } else {
            0.0
        };
        let due = now + ((s.delay_ms + jitter).max(0.0)) * 1e-3;
        if self.queue.len() == self.capacity {
            self.queue.pop_front();
            self.dropped += 1;
        }
        // Keep the queue sorted by due time (insertion from the back: jitter reorders little).
        let mut i = self.queue.len();
        while i > 0 && self.queue[i - 1].0 > due {
            i -= 1;
        }
        self.queue.insert(i, (due, msg));
    }

    /// Every message due by `now`, oldest first, into `f` with its due
    /// time: when the inserted channel delivered it (its arrival as the
    /// receiver would have seen it over a link with that delay).
    pub fn drain_due(&mut self, now: f64, mut f: impl FnMut(f64, T)) {
        while self.queue.front().is_some_and(|(due, _)| *due <= now) {
            if let Some((due, m)) = self.queue.pop_front() {
                f(due, m);
            }
        }
    }

    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_by_the_configured_amount_and_is_deterministic() {
        let run = |seed| {
            let mut d = DelayLine::new(
                DelaySettings {
                    delay_ms: 20.0,
                    jitter_ms: 5.0,
                    loss: 0.1,
                    seed,
                },
                1024,
            );
            let mut out = Vec::new();
            for k in 0..1000 {
                let now = k as f64 * 0.001;
                d.push(now, k);
                d.drain_due(now, |due, m| {
                    assert!(due <= now);
                    out.push((m, now))
                });
            }
            out
        };
        let a = run(1);
        assert_eq!(a, run(1));
        assert_ne!(a, run(2));
        for (m, t) in &a {
            let lag = t - *m as f64 * 0.001;
            assert!((0.015 - 1e-9..=0.026).contains(&lag), "lag {lag}");
        }
        let delivered = a.len() as f64;
        assert!(
            (850.0..950.0).contains(&delivered),
            "{delivered} of ~980 due after 10 % loss"
        );
    }
}
