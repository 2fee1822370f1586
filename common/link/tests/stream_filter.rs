//! The stream filter between hosts whose clocks differ: drift, latency
//! steps, forged times and sequence jumps, restarts.

use teleop_link::wire::{Reject, StreamFilter};

/// A sender at 1 kHz on a clock `sender(t)`, a receiver on `t`, a
/// delivery time `latency(k)`: the filter's verdict on every message.
fn stream(
    f: &mut StreamFilter,
    n: u64,
    sender: impl Fn(f64) -> f64,
    latency: impl Fn(u64) -> f64,
    mut each: impl FnMut(u64, Result<f64, Reject>),
) {
    for k in 1..=n {
        let t = k as f64 * 1e-3;
        let r = f.check(7, k, sender(t), t + latency(k));
        each(k, r);
    }
}

#[test]
fn an_hour_at_fifty_ppm_drift_is_never_stale() {
    // The review's case: the only-falling estimate went stale for good after
    // 0.05 / 50e-6 = 1000 s.
    let mut f = StreamFilter::new(0.05);
    stream(
        &mut f,
        3_600_000,
        |t| t * (1.0 - 50e-6),
        |_| 0.002,
        |_, _| {},
    );
    assert_eq!(f.counts.stale, 0, "{:?}", f.counts);
    assert_eq!(f.counts.accepted, 3_600_000);
    let c = f.clock();
    assert!(
        (c.drift_ppm.unwrap() - 50.0).abs() < 1.0,
        "drift estimate {c:?}"
    );
}

#[test]
fn five_thousand_ppm_either_way_for_thirty_seconds_loses_nothing() {
    for ppm in [5000.0, -5000.0, 500.0, -500.0] {
        let mut f = StreamFilter::new(0.05);
        stream(
            &mut f,
            30_000,
            |t| t * (1.0 + ppm * 1e-6) + 12.0,
            |k| 0.001 + 0.0005 * ((k % 7) as f64 / 7.0),
            |_, _| {},
        );
        assert_eq!(f.counts.accepted, 30_000, "{ppm} ppm: {:?}", f.counts);
        // The receiver's clock runs at 1 / (1 + Y) of the sender's: θ̂ falls by Y.
        let d = f.clock().drift_ppm.unwrap();
        assert!((d + ppm).abs() < 0.02 * ppm.abs() + 5.0, "{ppm}: {d}");
    }
}

/// 20 s at 1 kHz whose latency steps from `before` to `after` (s) at 10 s;
/// returns the filter and how many of the last 1 000 messages it accepted.
fn latency_step(before: f64, after: f64) -> (StreamFilter, usize) {
    let mut f = StreamFilter::new(0.05);
    let mut late_accepted = 0;
    stream(
        &mut f,
        20_000,
        |t| t,
        |k| if k < 10_000 { before } else { after },
        |k, r| {
            if k > 19_000 && r.is_ok() {
                late_accepted += 1;
            }
        },
    );
    (f, late_accepted)
}

#[test]
fn a_lasting_latency_step_up_is_followed_within_the_window() {
    let (f, late_accepted) = latency_step(0.002, 0.062);
    assert!(late_accepted > 900, "{late_accepted} of the last 1000");
    // Stale for about one window after the step (the estimate is the second
    // smallest sub-window minimum, so a sub-window or two less), then
    // accepted again.
    assert!(
        f.counts.stale > 1200 && f.counts.stale < 2100,
        "{:?}",
        f.counts
    );
}

#[test]
fn a_lasting_latency_step_down_resynchronises_after_half_a_second() {
    let (f, late_accepted) = latency_step(0.062, 0.002);
    assert_eq!(late_accepted, 1000);
    assert_eq!(f.resyncs, 1);
    // Future until half a second has passed both since the first future
    // message and since the last accepted one (the slow path's last message
    // arrived 60 ms after the fast path's first): 0.56 s of messages.
    assert!((555..=565).contains(&f.counts.future), "{:?}", f.counts);
}

/// A stream past its first window: `N` legitimate messages at 1 kHz (the
/// last at `T`), 2 ms latency, the sender's clock 500 s ahead.
const N: u64 = 3_000;
const T: f64 = N as f64 * 1e-3;

fn live() -> StreamFilter {
    let mut f = StreamFilter::new(0.05);
    for k in 1..=N {
        let t = k as f64 * 1e-3;
        f.check(7, k, t + 500.0, t + 0.002).unwrap();
    }
    f
}

/// Message `k` after the live ones (`N + k`): sent `k` ms after `T`.
fn next(k: u64) -> (u64, f64, f64) {
    let t = T + k as f64 * 1e-3;
    (N + k, t + 500.0, t + 0.002)
}

/// The next 100 legitimate messages are all accepted.
fn goes_on(f: &mut StreamFilter) {
    for k in 1..=100u64 {
        let (seq, sent, at) = next(k);
        assert!(
            f.check(7, seq, sent, at).is_ok(),
            "message {seq} after the forgery: {:?}",
            f.counts
        );
    }
}

#[test]
fn a_forged_far_future_message_with_the_live_session_is_refused() {
    // The review's H3: seq = last + 1, time 1e9, the live session id.
    let mut f = live();
    assert_eq!(f.check(7, N + 1, 1e9, T + 0.0002), Err(Reject::Future));
    goes_on(&mut f);
    assert_eq!(f.counts.future, 1);
    // A sequence jump with a far-future time: refused for the jump.
    let mut f = live();
    assert_eq!(f.check(7, N + 150, 1e9, T + 0.0002), Err(Reject::SeqJump));
    goes_on(&mut f);
    assert_eq!(f.counts.seq_jump, 1);
}

#[test]
fn a_forged_far_past_message_and_huge_sequence_numbers_are_refused() {
    let mut f = live();
    assert_eq!(f.check(7, N + 1, -1e9, T + 0.0002), Err(Reject::Stale));
    goes_on(&mut f);
    let mut f = live();
    assert_eq!(
        f.check(7, u64::MAX, 500.0 + T, T + 0.0002),
        Err(Reject::SeqJump)
    );
    assert_eq!(
        f.check(7, 1_000_000, 500.0 + T, T + 0.0002),
        Err(Reject::SeqJump)
    );
    goes_on(&mut f);
    assert_eq!(f.counts.seq_jump, 2);
    // Slightly in the future (within max_future) is allowed once, and it
    // cannot make the real stream stale: max_future < max_age.
    let mut f = live();
    assert!(f
        .check(7, N + 1, 500.0 + T + 0.0002 + 0.015, T + 0.0002)
        .is_ok());
    for k in 2..=200u64 {
        let (seq, sent, at) = next(k);
        assert!(f.check(7, seq, sent, at).is_ok(), "{seq}");
    }
}

#[test]
fn a_silent_stream_keeps_its_estimate_for_the_future_check() {
    let mut f = live();
    // Three seconds of silence (the window empties), then a far-future message.
    assert_eq!(f.check(7, N + 1, 1e6, T + 3.0), Err(Reject::Future));
    // The real sender goes on after its silence, sequence numbers far ahead.
    let (seq, sent, at) = next(3_000);
    assert!(f.check(7, seq, sent, at).is_ok());
}

#[test]
fn sequence_jumps_after_silence_are_allowed_at_the_sender_rate() {
    let mut f = live();
    // 2 s of one-way loss at 1 kHz: the sender is 2000 ahead.
    let (seq, sent, at) = next(2_000);
    assert!(f.check(7, seq, sent, at).is_ok());
}

#[test]
fn another_session_is_refused_while_the_followed_one_lives_then_taken_over() {
    let mut f = live();
    assert_eq!(f.check(9, 1, 0.0, T + 0.001), Err(Reject::OtherSender));
    // After 0.5 s of the followed session's silence, a new session (a
    // restarted site, its own clock) is taken over.
    assert!(f.check(9, 1, 77.0, T + 0.6).is_ok());
    assert_eq!(f.restarts, 1);
    assert_eq!(f.session(), Some(9));
    assert!(f.check(9, 2, 77.001, T + 0.601).is_ok());
    let (seq, sent, at) = next(602);
    assert_eq!(f.check(7, seq, sent, at), Err(Reject::OtherSender));
}

#[test]
fn a_replay_after_silence_within_one_session_is_refused() {
    // Captured messages of the live session replayed after it went quiet
    // (the review's N5: 1.2 s later, 1 957 commands, the slave followed 28
    // cm): an older sequence number is refused however long the silence, so
    // a replay cannot restart the stream.
    let mut f = live();
    for (k, at) in [
        (1u64, T + 0.1),
        (1, T + 0.7),
        (2_000, T + 1.2),
        (N, T + 60.0),
    ] {
        assert_eq!(
            f.check(7, k, 500.0 + k as f64 * 1e-3, at),
            if k == N {
                Err(Reject::Duplicate)
            } else {
                Err(Reject::OutOfOrder)
            },
            "seq {k} at {at} s"
        );
    }
    // A higher sequence number with an old send time is stale.
    assert_eq!(
        f.check(7, N + 50, 500.0 + T - 1.0, T + 61.0),
        Err(Reject::Stale)
    );
    assert_eq!(f.restarts, 0);
    // The live sender after the silence: accepted.
    let (seq, sent, at) = next(60_001);
    assert!(f.check(7, seq, sent, at).is_ok(), "{:?}", f.counts);
}

#[test]
fn a_session_that_ended_is_not_taken_back() {
    // Session 7 went quiet and session 9 took over; 7's old messages
    // replayed after 9 went quiet in turn are refused.
    let mut f = live();
    assert!(f.check(9, 1, 77.0, T + 0.6).is_ok());
    let (seq, sent, _) = next(50);
    assert_eq!(f.check(7, seq, sent, T + 2.0), Err(Reject::OtherSender));
    assert_eq!(f.session(), Some(9));
    // A third, new session (a restart) is still taken over.
    assert!(f.check(11, 1, 3.0, T + 2.0).is_ok());
    assert_eq!(f.restarts, 2);
}

#[test]
fn five_forged_messages_each_further_ahead_do_not_make_the_real_stream_stale() {
    // The review's N6: five copies 1 ms apart, each 15 ms further ahead,
    // walked the minimum down 75 ms, and the real stream was stale for 1.9 s.
    let mut f = live();
    for i in 1..=5u64 {
        let (seq, sent, at) = next(i);
        let _ = f.check(7, seq, sent + 0.015 * i as f64, at);
    }
    // The first is within max_future and taken; the rest run ahead of it.
    assert_eq!(f.counts.future, 4, "{:?}", f.counts);
    for k in 6..=2_500u64 {
        let (seq, sent, at) = next(k);
        assert!(
            f.check(7, seq, sent, at).is_ok(),
            "real message {seq} refused: {:?}",
            f.counts
        );
    }
}

#[test]
fn send_times_may_not_advance_faster_than_the_receivers_clock() {
    // The review's A3: commands 1 ms apart stamped 19 ms further ahead each.
    let mut f = live();
    let mut refused = 0;
    for i in 1..=6u64 {
        let (seq, sent, at) = next(i);
        if f.check(7, seq, sent + 0.019 * i as f64, at).is_err() {
            refused += 1;
        }
    }
    // Only the first (19 ms ahead, inside max_future) passes.
    assert_eq!(refused, 5, "{:?}", f.counts);
    assert_eq!(f.counts.future, 5);
}

#[test]
fn a_message_held_up_at_its_sender_does_not_black_out_the_prompt_ones_after_it() {
    // A device's driver (a Python process) holds one message 30 ms before
    // sending it: it arrives late but within max_age and is accepted. The
    // prompt ones after it advance the send time by 30 ms more than the
    // arrival time: not early, and all accepted (the step bound used to
    // refuse them as future for restart_after, 0.5 s).
    let mut f = live();
    let (seq, sent, at) = next(1);
    assert!(f.check(7, seq, sent, at + 0.03).is_ok(), "{:?}", f.counts);
    for k in 2..=600u64 {
        let (seq, sent, at) = next(k);
        assert!(f.check(7, seq, sent, at).is_ok(), "{k}: {:?}", f.counts);
    }
    assert_eq!(f.counts.future, 0);
}

#[test]
fn a_young_stream_follows_a_first_slow_delivery_at_once() {
    // A link just set up: the first messages take 30 ms, then 2 ms.
    let mut f = StreamFilter::new(0.05);
    for k in 1..=5u64 {
        let t = k as f64 * 1e-3;
        f.check(7, k, t + 500.0, t + 0.03).unwrap();
    }
    for k in 6..=3_000u64 {
        let t = k as f64 * 1e-3;
        assert!(
            f.check(7, k, t + 500.0, t + 0.002).is_ok(),
            "{k}: {:?}",
            f.counts
        );
    }
    // But not by more than max_age (a forger at the start cannot lock the
    // real stream out with it either): the old resynchronisation after 0.5 s.
    let mut f = StreamFilter::new(0.05);
    f.check(7, 1, 500.001, 0.001 + 0.08).unwrap();
    assert_eq!(f.check(7, 2, 500.002, 0.002 + 0.002), Err(Reject::Future));
}

#[test]
fn a_backlog_after_a_receiver_stall_is_stale_not_fresh() {
    // The receiver stalls 3 s (longer than the window) while the sender goes
    // on; the backlog is then handed over in one go: those messages are up to
    // 3 s old and must not be accepted as age 0.
    let mut f = live();
    let mut accepted_old = 0;
    let handed_over = T + 3.0;
    for k in 1..=3_000u64 {
        let (seq, sent, _) = next(k);
        // Its age beyond the stream's fastest delivery (2 ms).
        let age = handed_over - (sent - 500.0) - 0.002;
        if f.check(7, seq, sent, handed_over).is_ok() && age > 0.05 + 1e-9 {
            accepted_old += 1;
        }
    }
    assert_eq!(accepted_old, 0, "{:?}", f.counts);
    // The stream then goes on fresh.
    for k in 3_001..=3_100u64 {
        let (seq, sent, at) = next(k);
        assert!(f.check(7, seq, sent, at).is_ok(), "{seq}");
    }
}

#[test]
fn accepted_messages_report_their_age_beyond_the_fastest_delivery() {
    let mut f = live();
    let (seq, sent, at) = next(1);
    let a = f.check(7, seq, sent, at + 0.010).unwrap();
    assert!((a - 0.010).abs() < 1e-9, "{a}");
    let c = f.clock();
    assert!((c.offset_ms.unwrap() - (0.002 - 500.0) * 1e3).abs() < 1e-6);
    assert!((c.age_max_ms - 10.0).abs() < 1e-6);
}

#[test]
fn the_filter_does_not_allocate() {
    let mut f = StreamFilter::new(0.05);
    let info = allocation_counter::measure(|| {
        stream(&mut f, 20_000, |t| t * 1.001, |_| 0.001, |_, _| {});
    });
    assert_eq!(info.count_total, 0);
}
