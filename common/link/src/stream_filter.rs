//! The receive-side sequence and time checks of one stream between two hosts
//! whose clocks are not synchronised.
//!
//! ```text
//! lag      ℓ_k = t_recv,k − t_sent,k          receiver clock minus sender clock
//! window   m_b = min { ℓ_j : t_recv,j in sub-window b },  8 sub-windows over W = 2 s
//! offset   θ̂  = max( second smallest m_b,  θ̂_prev − r_fall · Δt )
//!                                              (the smallest m_b while only one is filled)
//! future   ℓ_k < θ̂ − max_future  or  ℓ_k < ℓ_last − max_future     refused
//!          (for the stream's first W: ℓ_k < ℓ_first − max_age)
//! stale    ℓ_k − θ̂ > max_age                  refused: older than the fastest delivery by max_age
//! jump     seq_k − seq_last > max_jump + max_rate · (now − t_last accepted)
//! order    seq_k ≤ seq_last                    refused (within a session, however long the silence)
//! age      a_k = max(ℓ_k − θ̂, 0)              an accepted message's age beyond the fastest delivery
//! drift    (θ̂(t) − θ̂(t_ref)) / (t − t_ref)    over a baseline of at least W
//! ```
//!
//! Why a window: the true offset moves. Two hosts' oscillators differ by
//! 10–50 ppm, NTP slews CLOCK_MONOTONIC by up to 500 ppm, and routes change.
//! An estimate that can only fall (the smallest lag ever seen) turns a rise
//! of more than `max_age` into a stream that is stale for good. The windowed
//! estimate follows a fall within two sub-windows and a rise within W; over W
//! at 500 ppm the offset moves 1 ms, far inside `max_age`.
//!
//! What a forger with the live session id cannot do (without access control
//! it can still send plausible messages of its own; docs/TWO_MACHINES.md):
//!
//! - **Walk the estimate down.** A message may lie at most `max_future`
//!   below θ̂ and below the previous accepted message's lag (a sender's send
//!   times advance no faster than the receiver's clock plus `max_future`).
//!   θ̂ is the *second* smallest sub-window minimum, so low lags must come in
//!   two sub-windows (a quarter second apart) before it moves at all, and
//!   then it falls by at most `max_fall_rate` (10 ms/s, twice the fastest
//!   drift it follows). A few forged messages leave the real stream's age
//!   where it was.
//! - **Restart the stream within its session.** A sequence number not above
//!   the session's last accepted one is refused however long the stream was
//!   silent (and a higher one with an old send time is stale): a restarted site draws a new
//!   session id, so only a replay repeats an old one. Sessions that ended
//!   (another was taken over) are remembered ([`ENDED`] of them) and refused.
//! - **Age-0 a backlog.** When the window empties (silence, or a receiver
//!   stall, longer than W) the last estimate is carried into the new window
//!   as one of its entries: a backlog that arrives after a stall is stale,
//!   not fresh, and the estimate rises only after W of new messages.
//!
//! - A young stream (its first W) takes lags down to `max_age` below its
//!   first one and follows them at once: its first deliveries are often slow
//!   (a link just set up), and a fall that size cannot make it stale.
//! - A lasting latency step up is followed after W (meanwhile the stream is
//!   stale, so the receiving site treats it as silence).
//! - A lasting step down of more than `max_future` makes every message look
//!   future: once `restart_after` has passed with every message future and
//!   none accepted, the filter re-synchronises on them (counted in
//!   `resyncs`). While the real stream is accepted this cannot happen, so a
//!   forger cannot trigger it. A smaller step down is followed at
//!   `max_fall_rate`, the messages meanwhile accepted with age 0.
//! - When the window empties the last estimate is kept for the future check
//!   too, so a far-future message after a silence is still refused.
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
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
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

/// Sessions that ended a filter remembers, to refuse their replays.
pub const ENDED: usize = 8;

/// Sequence, session and age checks of one stream (see the module doc).
#[derive(Clone, Debug)]
pub struct StreamFilter {
    /// Largest accepted age beyond the fastest delivery in the window (s) [0.05].
    pub max_age: f64,
    /// The followed session silent this long (s) may be taken over by
    /// another (a restarted sender draws a new session) [0.5].
    pub restart_after: f64,
    /// How far below the offset estimate, and below the previous accepted
    /// message's lag, a lag may fall (s) [0.02]; keep it below `max_age`.
    pub max_future: f64,
    /// Fastest fall of the offset estimate (s per s) [0.01]: above the
    /// fastest clock drift followed (5 000 ppm), far below what a forger
    /// needs to make the real stream stale.
    pub max_fall_rate: f64,
    /// Length W of the offset window (s) [2].
    pub window: f64,
    /// Sequence numbers may run ahead by `max_jump` plus `max_rate` per
    /// second since the last accepted message [100, 5000/s].
    pub max_jump: u64,
    pub max_rate: f64,
    last_seq: Option<u64>,
    last_lag: f64,
    /// The first lag of the stream (or since a resync): a young stream's bound.
    anchor: f64,
    session: Option<u32>,
    ended: [Option<u32>; ENDED],
    ended_next: usize,
    last_accept: f64,
    minima: [f64; BUCKETS],
    bucket: usize,
    bucket_start: f64,
    offset: f64,
    offset_at: f64,
    first_seen: f64,
    reference: Option<(f64, f64)>,
    drift: Option<f64>,
    future_since: Option<f64>,
    age_sum: f64,
    age_max: f64,
    pub counts: RejectCounts,
    /// Times the followed sender was seen to restart (another session taken over).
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
            max_fall_rate: 0.01,
            window: 2.0,
            max_jump: 100,
            max_rate: 5000.0,
            last_seq: None,
            last_lag: f64::NEG_INFINITY,
            anchor: f64::INFINITY,
            session: None,
            ended: [None; ENDED],
            ended_next: 0,
            last_accept: f64::NEG_INFINITY,
            minima: [f64::INFINITY; BUCKETS],
            bucket: 0,
            bucket_start: f64::NAN,
            offset: f64::INFINITY,
            offset_at: f64::NAN,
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

    /// The sender session followed now (None before the first message).
    pub fn followed(&self) -> Option<u32> {
        self.session
    }

    /// Accepts or rejects a decoded message of sender `session` with `seq`,
    /// sent at `sent` (sender clock), received at `now` (our clock); counts
    /// either way. Accepted: the message's age beyond the fastest delivery (s).
    ///
    /// One sender session is followed at a time: another is refused while
    /// the followed one is alive, and taken over after `restart_after` of its
    /// silence (a restarted site); a session that ended is refused for good.
    pub fn check(
        &mut self,
        session: u32,
        seq: u64,
        sent: f64,
        now: f64,
    ) -> Result<f64, crate::wire::Reject> {
        use crate::wire::Reject;
        let r = match self.session {
            Some(s) if s == session => self.check_inner(seq, sent, now),
            _ if self.ended.contains(&Some(session)) => Err(Reject::OtherSender),
            Some(_) if now - self.last_accept <= self.restart_after => Err(Reject::OtherSender),
            Some(s) => {
                self.ended[self.ended_next] = Some(s);
                self.ended_next = (self.ended_next + 1) % ENDED;
                self.reset();
                self.restarts += 1;
                self.session = Some(session);
                self.check_inner(seq, sent, now)
            }
            None => {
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
            if seq == last {
                return Err(Reject::Duplicate);
            }
            // Within a session, however long the silence: a replay (a
            // higher number with an old send time is stale, below).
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
        // A young stream's estimate rests on its first few deliveries, often
        // slow (a link just set up): for its first window a lag may lie up to
        // max_age below the first one (never enough to make the stream stale).
        let future = if self.warming_up(now) {
            self.anchor.is_finite() && lag < self.anchor - self.max_age
        } else {
            // Below the estimate, or send times advancing faster than our
            // clock (plus max_future) since the last accepted message. That
            // message's lag counts at most max_future above the estimate:
            // one held up at its sender (accepted, within max_age) would
            // otherwise make every prompt one after it look early, and the
            // stream would be refused until restart_after.
            let reference = if self.offset.is_finite() {
                self.last_lag.min(self.offset + self.max_future)
            } else {
                self.last_lag
            };
            (self.offset.is_finite() && lag < self.offset - self.max_future)
                || lag < reference - self.max_future
        };
        if future {
            let since = *self.future_since.get_or_insert(now);
            let silent = now - self.last_accept;
            if now - since < self.restart_after || silent < self.restart_after {
                return Err(Reject::Future);
            }
            // Every message has been future for a while and none accepted: a
            // lasting fall of the latency (or a clock step); start over on it.
            self.minima = [f64::INFINITY; BUCKETS];
            self.offset = f64::INFINITY;
            self.last_lag = f64::NEG_INFINITY;
            self.anchor = f64::INFINITY;
            self.reference = None;
            self.first_seen = now;
            self.resyncs += 1;
        }
        if !self.anchor.is_finite() {
            self.anchor = lag;
        }
        self.feed(lag, now);
        if lag - self.offset > self.max_age {
            return Err(Reject::Stale);
        }
        self.future_since = None;
        self.last_seq = Some(seq);
        self.last_lag = lag;
        self.last_accept = now;
        Ok((lag - self.offset).max(0.0))
    }

    /// Rotates the window to `now`: sub-windows older than W are emptied;
    /// a window emptied whole keeps the last estimate as its one entry.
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
        if self.minima.iter().all(|m| m.is_infinite()) && self.offset.is_finite() {
            // Silence (or our own stall) longer than W: what arrives now is
            // judged against the estimate the stream had, for one window.
            self.minima[self.bucket] = self.offset;
        }
        self.estimate(now);
    }

    fn feed(&mut self, lag: f64, now: f64) {
        let b = &mut self.minima[self.bucket];
        *b = b.min(lag);
        self.estimate(now);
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

    /// θ̂ from the sub-window minima: the second smallest (the smallest while
    /// only one is filled), falling no faster than `max_fall_rate`.
    fn estimate(&mut self, now: f64) {
        let (mut first, mut second) = (f64::INFINITY, f64::INFINITY);
        for &m in &self.minima {
            if m < first {
                second = first;
                first = m;
            } else if m < second {
                second = m;
            }
        }
        let windowed = if second.is_finite() { second } else { first };
        if !windowed.is_finite() {
            return; // an empty window keeps the last estimate
        }
        let young = self.warming_up(now);
        self.offset = if self.offset.is_finite() && windowed < self.offset && !young {
            let floor = self.offset - self.max_fall_rate * (now - self.offset_at).max(0.0);
            windowed.max(floor)
        } else {
            windowed
        };
        self.offset_at = now;
    }

    /// The stream's first window (since its first message, or a resync).
    fn warming_up(&self, now: f64) -> bool {
        self.first_seen.is_nan() || now - self.first_seen < self.window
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

    /// A new sender session: sequence numbers and the clock estimate start
    /// over (the counts and the ended sessions are kept).
    pub fn reset(&mut self) {
        let keep = (self.counts, self.restarts, self.resyncs);
        let (ended, ended_next) = (self.ended, self.ended_next);
        let mut fresh = Self::new(self.max_age);
        fresh.restart_after = self.restart_after;
        fresh.max_future = self.max_future;
        fresh.max_fall_rate = self.max_fall_rate;
        fresh.window = self.window;
        fresh.max_jump = self.max_jump;
        fresh.max_rate = self.max_rate;
        fresh.age_sum = self.age_sum;
        fresh.age_max = self.age_max;
        (fresh.counts, fresh.restarts, fresh.resyncs) = keep;
        (fresh.ended, fresh.ended_next) = (ended, ended_next);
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
