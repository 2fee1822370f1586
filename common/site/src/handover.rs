//! The control thread's end of a worker thread that publishes what the tick
//! computed (the Rerun logger, the ROS 2 publisher): a fixed schedule and a
//! bounded queue that never waits and never allocates.
//!
//! ```text
//! tick: if h.wants(t) { fill sample; h.offer(&sample) }  ──try_send──▶ worker
//! ```
//! The schedule restarts after a stall longer than one period, so a late
//! loop does not burst; a full queue drops the sample and counts it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;

/// See the module documentation.
#[derive(Debug)]
pub struct Handover<T> {
    tx: Option<SyncSender<T>>,
    dropped: Arc<AtomicU64>,
    /// When the next sample is wanted (site time, s).
    next: std::cell::Cell<f64>,
    period: f64,
}

impl<T: Copy + Send> Handover<T> {
    /// A handover that wants nothing.
    pub fn off() -> Self {
        Self {
            tx: None,
            dropped: Arc::new(AtomicU64::new(0)),
            next: std::cell::Cell::new(f64::INFINITY),
            period: f64::INFINITY,
        }
    }

    /// A queue of `capacity` samples wanted at `rate_hz`, and the worker's end.
    pub fn new(capacity: usize, rate_hz: f64) -> (Self, Receiver<T>) {
        let (tx, rx) = sync_channel(capacity.max(1));
        (
            Self {
                tx: Some(tx),
                dropped: Arc::new(AtomicU64::new(0)),
                next: std::cell::Cell::new(f64::NEG_INFINITY),
                period: 1.0 / rate_hz,
            },
            rx,
        )
    }

    /// Whether a sample is due at site time `t` (s). False when off.
    #[inline]
    pub fn wants(&self, t: f64) -> bool {
        let next = self.next.get();
        if t < next {
            return false;
        }
        let p = self.period;
        self.next.set(if t - next > p { t + p } else { next + p });
        true
    }

    /// Hands a sample over without waiting or allocating; false (and
    /// counted) when the queue is full or the worker has gone.
    pub fn offer(&self, sample: &T) -> bool {
        let Some(tx) = &self.tx else { return true };
        match tx.try_send(*sample) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    pub fn is_on(&self) -> bool {
        self.tx.is_some()
    }

    /// Samples refused so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Hangs up: the worker's `recv` ends once it has drained the queue.
    pub fn close(&mut self) {
        self.tx = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_keeps_its_rate_and_restarts_after_a_stall() {
        let (h, rx) = Handover::<u32>::new(4, 100.0);
        let due: Vec<u32> = (0..100).filter(|&k| h.wants(k as f64 * 1e-3)).collect();
        assert_eq!(due.len(), 10, "{due:?}");
        // A 55 ms stall: one sample, then the schedule from there, no burst.
        assert!(h.wants(0.155));
        assert!(!h.wants(0.156));
        assert!(h.wants(0.165));
        for k in 0..6 {
            h.offer(&k);
        }
        assert_eq!(h.dropped(), 2, "a queue of 4 refuses the 5th and 6th");
        assert_eq!(rx.try_iter().count(), 4);
        let off = Handover::<u32>::off();
        assert!(!off.wants(0.0) && off.offer(&1) && !off.is_on());
    }
}
