//! The receive-side sequence and time checks of one stream between two hosts
//! whose clocks are not synchronised.
//!
//! ```text
//! lag      ℓ_k = t_recv,k − t_sent,k          receiver clock minus sender clock
//! offset   θ̂  = min { ℓ_j : t_recv,j ∈ (now − W, now] }    windowed minimum, W = 2 s
//! future   ℓ_k < θ̂ − max_future               refused: sent later than any drift allows
//! stale    ℓ_k − θ̂ > max_age                  refused: older than the fastest delivery by max_age
//! jump     seq_k − seq_last > max_jump + max_rate · (now − t_last accepted)
//! age      a_k = ℓ_k − θ̂ ≥ 0                  an accepted message's age beyond the fastest delivery
//! drift    (θ̂(t) − θ̂(t_ref)) / (t − t_ref)    over a baseline of at least W
//! ```
//!
//! Why a window: the true offset moves. Two hosts' oscillators differ by
//! 10–50 ppm, NTP slews CLOCK_MONOTONIC by up to 500 ppm, and routes change.
//! An estimate that can only fall (the smallest lag ever seen) turns a rise
//! of more than `max_age` into a stream that is stale for good. The windowed
//! minimum follows a fall at once and a rise within W; over W at 500 ppm the
//! offset moves 1 ms, far inside `max_age`.
//!
//! - A lasting latency step up is followed after W (meanwhile the stream is
//!   stale, so the receiving site treats it as silence).
//! - A lasting step down makes every message look future: once
//!   `restart_after` has passed with every message future and none accepted,
//!   the filter re-synchronises on them (counted in `resyncs`). While the
//!   real stream is accepted this cannot happen, so a forger cannot trigger it.
//! - The window is fed by every message that passes the sequence checks and
//!   is not future, stale ones included (or a rise would never be followed).
//!   A forged message can lower the estimate by at most `max_future`, which
//!   is below `max_age`, so it cannot make the real stream stale; it cannot
//!   raise it while the real stream arrives.
//! - When the window empties (silence longer than W) the last estimate is
//!   kept for the future check, so a far-future message after a silence is
//!   still refused.
//!
//! No allocation: the window is [`BUCKETS`] sub-window minima.

/// Sub-windows of the offset window.
pub const BUCKETS: usize = 8;

/// Counts of what a receiver accepted and refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RejectCounts {
    pub accepted: u64,
    pub malformed: u64,
    pub version: u64,
    pub non_finite: u64,
    pub absurd: u64,
    pub duplicate: u64,
    pub out_of_order: u64,
    pub stale: u64,
    /// Sent further in the future than the clock offset allows.
    pub future: u64,
    /// Sequence numbers further ahead than the sender can have reached.
    pub seq_jump: u64,
    /// Messages of another sender session (a second operator or remote) refused.
    pub other_sender: u64,
}

impl RejectCounts {
    pub fn count(&mut self, r: crate::wire::Reject) {
        use crate::wire::Reject;
        match r {
            Reject::Length | Reject::Magic | Reject::Kind => self.malformed += 1,
            Reject::Version => self.version += 1,
            Reject::NonFinite => self.non_finite += 1,
            Reject::Absurd => self.absurd += 1,
            Reject::Duplicate => self.duplicate += 1,
            Reject::OutOfOrder => self.out_of_order += 1,
            Reject::Stale => self.stale += 1,
            Reject::Future => self.future += 1,
            Reject::SeqJump => self.seq_jump += 1,
            Reject::OtherSender => self.other_sender += 1,
        }
    }

    /// Every refusal but `other_sender`.
    pub fn rejected(&self) -> u64 {
        self.malformed
            + self.version
            + self.non_finite
            + self.absurd
            + self.duplicate
            + self.out_of_order
            + self.stale
            + self.future
            + self.seq_jump
    }

    /// Adds the decoder's refusals (counted before the filter) to these.
    pub fn add_decoder(&mut self, d: &RejectCounts) {
        self.malformed += d.malformed;
        self.version += d.version;
        self.non_finite += d.non_finite;
        self.absurd += d.absurd;
    }
}

/// What a receiver knows of the sender's clock (for summaries).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ClockEstimate {
    /// θ̂: receiver clock − sender clock + the fastest delivery in the window (ms);
    /// null before the first message.
    pub offset_ms: Option<f64>,
    /// How fast θ̂ moves (ppm): the clocks' rate difference, plus any lasting
    /// change of latency over the baseline; null until the baseline is W long.
    pub drift_ppm: Option<f64>,
    /// Accepted messages' age beyond the fastest delivery: mean and largest (ms).
    pub age_mean_ms: f64,
    pub age_max_ms: f64,
    /// Times the filter re-synchronised on a stream that was all future.
    pub resyncs: u64,
}

/// Sequence, session and age checks of one stream (see the module doc).
#[derive(Clone, Debug)]
pub struct StreamFilter {
    /// Largest accepted age beyond the fastest delivery in the window (s) [0.05].
    pub max_age: f64,
    /// A stream silent this long (s) may start over: a lower sequence number
    /// is then a restarted sender, another session a new sender [0.5].
    pub restart_after: f64,
    /// How far below the offset estimate a lag may fall (s) [0.02]; keep it
    /// below `max_age`.
    pub max_future: f64,
    /// Length W of the offset window (s) [2].
    pub window: f64,
    /// Sequence numbers may run ahead by `max_jump` plus `max_rate` per
    /// second since the last accepted message [100, 5000/s].
    pub max_jump: u64,
    pub max_rate: f64,
    last_seq: Option<u64>,
    session: Option<u32>,
    last_accept: f64,
    minima: [f64; BUCKETS],
    bucket: usize,
    bucket_start: f64,
    offset: f64,
    first_seen: f64,
    reference: Option<(f64, f64)>,
    drift: Option<f64>,
    future_since: Option<f64>,
    age_sum: f64,
    age_max: f64,
    pub counts: RejectCounts,
    /// Times the followed sender was seen to restart (a new session, or its
    /// sequence starting over after silence).
    pub restarts: u64,
    /// Times the filter re-synchronised on an all-future stream.
    pub resyncs: u64,
}

impl StreamFilter {
    pub fn new(max_age: f64) -> Self {
        Self {
            max_age,
            restart_after: 0.5,
            max_future: 0.02_f64.min(0.5 * max_age),
            window: 2.0,
            max_jump: 100,
            max_rate: 5000.0,
            last_seq: None,
            session: None,
            last_accept: f64::NEG_INFINITY,
            minima: [f64::INFINITY; BUCKETS],
            bucket: 0,
            bucket_start: f64::NAN,
            offset: f64::INFINITY,
            first_seen: f64::NAN,
            reference: None,
            drift: None,
            future_since: None,
            age_sum: 0.0,
            age_max: 0.0,
            counts: RejectCounts::default(),
            restarts: 0,
            resyncs: 0,
        }
    }

    /// Accepts or rejects a decoded message of sender `session` with `seq`,
    /// sent at `sent` (sender clock), received at `now` (our clock); counts
    /// either way. Accepted: the message's age beyond the fastest delivery (s).
    ///
    /// One sender session is followed at a time: another is refused while
    /// the followed one is alive, and taken over after `restart_after` of its
    /// silence (a restarted site).
    pub fn check(
        &mut self,
        session: u32,
        seq: u64,
        sent: f64,
        now: f64,
    ) -> Result<f64, crate::wire::Reject> {
        use crate::wire::Reject;
        let r = match self.session {
            Some(s) if s != session && now - self.last_accept <= self.restart_after => {
                Err(Reject::OtherSender)
            }
            Some(s) if s != session => {
                self.reset();
                self.restarts += 1;
                self.session = Some(session);
                self.check_inner(seq, sent, now)
            }
            _ => {
                self.session = Some(session);
                self.check_inner(seq, sent, now)
            }
        };
        match r {
            Ok(age) => {
                self.counts.accepted += 1;
                self.age_sum += age;
                self.age_max = self.age_max.max(age);
            }
            Err(e) => self.counts.count(e),
        }
        r
    }

    fn check_inner(&mut self, seq: u64, sent: f64, now: f64) -> Result<f64, crate::wire::Reject> {
        use crate::wire::Reject;
        if let Some(last) = self.last_seq {
            if seq < last && now - self.last_accept > self.restart_after {
                // A restarted sender: its clock and sequence start over.
                let session = self.session;
                self.reset();
                self.session = session;
                self.restarts += 1;
                return self.check_inner(seq, sent, now);
            }
            if seq == last {
                return Err(Reject::Duplicate);
            }
            if seq < last {
                return Err(Reject::OutOfOrder);
            }
            let allowed = self.max_jump as f64 + self.max_rate * (now - self.last_accept).max(0.0);
            if (seq - last) as f64 > allowed {
                return Err(Reject::SeqJump);
            }
        }
        let lag = now - sent;
        self.advance(now);
        if self.offset.is_finite() && lag < self.offset - self.max_future {
            let since = *self.future_since.get_or_insert(now);
            let silent = now - self.last_accept;
            if now - since < self.restart_after || silent < self.restart_after {
                return Err(Reject::Future);
            }
            // Every message has been future for a while and none accepted: a
            // lasting fall of the latency (or a clock step); start over on it.
            self.minima = [f64::INFINITY; BUCKETS];
            self.offset = f64::INFINITY;
            self.reference = None;
            self.first_seen = now;
            self.resyncs += 1;
        }
        self.feed(lag, now);
        if lag - self.offset > self.max_age {
            return Err(Reject::Stale);
        }
        self.future_since = None;
        self.last_seq = Some(seq);
        self.last_accept = now;
        Ok(lag - self.offset)
    }

    /// Rotates the window to `now`: sub-windows older than W are emptied.
    fn advance(&mut self, now: f64) {
        let width = self.window / BUCKETS as f64;
        if self.bucket_start.is_nan() {
            self.bucket_start = now;
            self.first_seen = now;
            return;
        }
        let mut emptied = 0;
        while now - self.bucket_start >= width && emptied < BUCKETS {
            self.bucket = (self.bucket + 1) % BUCKETS;
            self.minima[self.bucket] = f64::INFINITY;
            self.bucket_start += width;
            emptied += 1;
        }
        if now - self.bucket_start >= width {
            self.bucket_start = now;
        }
        let m = self.minima.iter().copied().fold(f64::INFINITY, f64::min);
        // An empty window keeps the last estimate (for the future check).
        if m.is_finite() {
            self.offset = m;
        }
    }

    fn feed(&mut self, lag: f64, now: f64) {
        let b = &mut self.minima[self.bucket];
        *b = b.min(lag);
        self.offset = self.minima.iter().copied().fold(f64::INFINITY, f64::min);
        match self.reference {
            None if now - self.first_seen >= self.window => {
                self.reference = Some((now, self.offset));
            }
            Some((t, o)) if now - t >= self.window => {
                self.drift = Some((self.offset - o) / (now - t));
            }
            _ => {}
        }
    }

    /// The offset estimate θ̂ (s): receiver clock − sender clock + the fastest
    /// delivery in the window; None before the first message.
    pub fn offset(&self) -> Option<f64> {
        self.offset.is_finite().then_some(self.offset)
    }

    /// What the filter knows of the sender's clock.
    pub fn clock(&self) -> ClockEstimate {
        let n = self.counts.accepted.max(1) as f64;
        ClockEstimate {
            offset_ms: self.offset().map(|o| o * 1e3),
            drift_ppm: self.drift.map(|d| d * 1e6),
            age_mean_ms: 1e3 * self.age_sum / n,
            age_max_ms: 1e3 * self.age_max,
            resyncs: self.resyncs,
        }
    }

    /// The session followed, if any.
    pub fn session(&self) -> Option<u32> {
        self.session
    }

    /// A new sender session (e.g. the operator restarted): sequence numbers
    /// and the clock estimate start over.
    pub fn reset(&mut self) {
        let keep = (self.counts, self.restarts, self.resyncs);
        let mut fresh = Self::new(self.max_age);
        fresh.restart_after = self.restart_after;
        fresh.max_future = self.max_future;
        fresh.window = self.window;
        fresh.max_jump = self.max_jump;
        fresh.max_rate = self.max_rate;
        fresh.age_sum = self.age_sum;
        fresh.age_max = self.age_max;
        (fresh.counts, fresh.restarts, fresh.resyncs) = keep;
        *self = fresh;
    }
}

/// A message the filter accepted.
#[derive(Clone, Copy, Debug)]
pub struct Arrival<T> {
    pub msg: T,
    /// When it was handed on (site clock, s).
    pub at: f64,
    /// Its age beyond the fastest delivery (s): `at − age` is its send time
    /// on this site's clock, plus the fastest delivery.
    pub age: f64,
}

impl<T> Arrival<T> {
    /// The send time on this site's clock (plus the fastest delivery).
    pub fn sent_here(&self) -> f64 {
        self.at - self.age
    }
}
