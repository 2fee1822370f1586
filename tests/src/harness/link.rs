//! One direction of the in-memory link of the lock-step harness.

use teleop_link::delay::{DelayLine, DelaySettings};
use teleop_link::stream_filter::Arrival;
use teleop_link::wire::StreamFilter;

/// One direction of the in-memory link: the encoded bytes the network would
/// carry, through the inserted delay/jitter/loss, decoded and checked on
/// arrival (malformed, duplicate, out-of-order and stale messages rejected
/// and counted); the receiver keeps the newest accepted message.
#[derive(Debug)]
pub struct Link<const N: usize> {
    pub line: DelayLine<[u8; N]>,
    pub filter: StreamFilter,
    /// From this time on (s, the harness clock) the receiver drops everything (`--cut-after`).
    pub cut_after: Option<f64>,
    /// Messages dropped by the cut.
    pub cut: u64,
}

impl<const N: usize> Link<N> {
    pub fn new(settings: DelaySettings) -> Self {
        Self {
            line: DelayLine::new(settings, 8192),
            filter: StreamFilter::new(0.05 + 1e-3 * (settings.jitter_ms * 2.0)),
            cut_after: None,
            cut: 0,
        }
    }

    /// The messages due at harness time `t`, decoded with `decode` (which
    /// also gives the sender session, sequence number and send time) and
    /// checked by the filter at the receiver's time `now`; the newest one
    /// accepted, as the program's one-slot mailbox keeps it.
    pub(crate) fn deliver<T: Copy>(
        &mut self,
        t: f64,
        now: f64,
        decode: impl Fn(&[u8]) -> Result<(T, u32, u64, f64), teleop_link::wire::Reject>,
    ) -> Option<Arrival<T>> {
        let (filter, cut, cut_after) = (&mut self.filter, &mut self.cut, self.cut_after);
        let mut newest = None;
        self.line.drain_due(t, |_, bytes| {
            if cut_after.is_some_and(|c| t >= c) {
                *cut += 1;
                return;
            }
            match decode(&bytes) {
                Ok((msg, session, seq, sent)) => {
                    if let Ok(age) = filter.check(session, seq, sent, now) {
                        newest = Some(Arrival { msg, at: now, age });
                    }
                }
                Err(_) => filter.counts.malformed += 1,
            }
        });
        newest
    }
}
