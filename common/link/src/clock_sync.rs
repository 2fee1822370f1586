//! The remote site's clock seen from the operator site: the offset and
//! both one-way delays from the four timestamps of each echoed command.
//!
//! Each slave state echoes the last command's send time t₁ and its arrival
//! t₂ at the remote; with the state's own send time t₃ and its arrival t₄
//! here, the exchange of NTP [Mills, RFC 5905 §8] gives
//! ```text
//! θ = ((t₂ − t₁) + (t₃ − t₄)) / 2     remote clock − operator clock
//! δ = (t₄ − t₁) − (t₃ − t₂)           round trip without the remote's wait
//! ```
//! taken at the smallest δ of each second. The stream filter's offset
//! estimate ([`crate::stream_filter`]) needs no echo and bounds staleness;
//! this one measures both directions apart, for the summaries.

/// The clock offset to the remote and the one-way delays, from the
/// four timestamps of each echoed command (module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClockSync {
    /// θ: remote clock − operator clock (ms), at the fastest exchange of the last whole second.
    pub remote_offset_ms: Option<f64>,
    /// δ of that exchange (ms).
    pub round_trip_min_ms: Option<f64>,
    /// One-way delays with that θ, mean over the last whole second (ms).
    pub up_delay_ms: Option<f64>,
    pub down_delay_ms: Option<f64>,
    /// Exchanges seen.
    pub exchanges: u64,
    #[serde(skip)]
    second: SyncSecond,
}

/// The exchanges of the second under way.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct SyncSecond {
    /// t₄ of its first exchange (s).
    start: f64,
    /// The fastest exchange's δ and θ (s).
    best_delta: f64,
    best_theta: f64,
    /// Sums of t₂ − t₁ and t₄ − t₃ (s), and how many.
    up: f64,
    down: f64,
    n: u32,
}

impl ClockSync {
    /// One exchange: the command's send time t₁ (operator clock), its
    /// arrival t₂ (remote clock), the state's send time t₃ (remote clock) and
    /// its arrival t₄ (operator clock), all in seconds.
    pub fn exchange(&mut self, t1: f64, t2: f64, t3: f64, t4: f64) {
        let theta = 0.5 * ((t2 - t1) + (t3 - t4)); // offset θ [RFC 5905 §8]
        let delta = (t4 - t1) - (t3 - t2); // round-trip delay δ [RFC 5905 §8]
        self.exchanges += 1;
        let b = &mut self.second;
        if b.n == 0 {
            *b = SyncSecond {
                start: t4,
                best_delta: f64::INFINITY,
                ..Default::default()
            };
        }
        if delta < b.best_delta {
            b.best_delta = delta;
            b.best_theta = theta;
        }
        b.up += t2 - t1;
        b.down += t4 - t3;
        b.n += 1;
        if t4 - b.start >= 1.0 {
            let (th, n) = (b.best_theta, b.n as f64);
            self.remote_offset_ms = Some(1e3 * th);
            self.round_trip_min_ms = Some(1e3 * b.best_delta);
            self.up_delay_ms = Some(1e3 * (b.up / n - th));
            self.down_delay_ms = Some(1e3 * (b.down / n + th));
            self.second = SyncSecond::default();
        }
    }
}
