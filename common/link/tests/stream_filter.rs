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
    // Stale for about one window after the step, then accepted again.
    assert!(
        f.counts.stale > 1500 && f.counts.stale < 2100,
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

/// 100 legitimate messages at 1 kHz, 2 ms latency, sender clock 500 s ahead.
fn live() -> StreamFilter {
    let mut f = StreamFilter::new(0.05);
    for k in 1..=100u64 {
        let t = k as f64 * 1e-3;
        f.check(7, k, t + 500.0, t + 0.002).unwrap();
    }
    f
}

/// The next 100 legitimate messages are all accepted.
fn goes_on(f: &mut StreamFilter) {
    for k in 101..=200u64 {
        let t = k as f64 * 1e-3;
        assert!(
            f.check(7, k, t + 500.0, t + 0.002).is_ok(),
            "message {k} after the forgery: {:?}",
            f.counts
        );
    }
}

#[test]
fn a_forged_far_future_message_with_the_live_session_is_refused() {
    // The review's H3: seq = last + 1, time 1e9, the live session id.
    let mut f = live();
    assert_eq!(f.check(7, 101, 1e9, 0.1012), Err(Reject::Future));
    goes_on(&mut f);
    assert_eq!(f.counts.future, 1);
    // A sequence jump with a far-future time: refused for the jump.
    let mut f = live();
    assert_eq!(f.check(7, 250, 1e9, 0.1012), Err(Reject::SeqJump));
    goes_on(&mut f);
    assert_eq!(f.counts.seq_jump, 1);
}

#[test]
fn a_forged_far_past_message_and_huge_sequence_numbers_are_refused() {
    let mut f = live();
    assert_eq!(f.check(7, 101, -1e9, 0.1012), Err(Reject::Stale));
    goes_on(&mut f);
    let mut f = live();
    assert_eq!(f.check(7, u64::MAX, 500.1, 0.1012), Err(Reject::SeqJump));
    assert_eq!(f.check(7, 1_000_000, 500.1, 0.1012), Err(Reject::SeqJump));
    goes_on(&mut f);
    assert_eq!(f.counts.seq_jump, 2);
    // Slightly in the future (within max_future) is allowed once, and it
    // cannot make the real stream stale: max_future < max_age.
    let mut f = live();
    assert!(f.check(7, 101, 500.1012 + 0.015, 0.1012).is_ok());
    for k in 102..=300u64 {
        let t = k as f64 * 1e-3;
        assert!(f.check(7, k, t + 500.0, t + 0.002).is_ok(), "{k}");
    }
}

#[test]
fn a_silent_stream_keeps_its_estimate_for_the_future_check() {
    let mut f = live();
    // Three seconds of silence (the window empties), then a far-future message.
    assert_eq!(f.check(7, 101, 1e6, 3.1), Err(Reject::Future));
    // The real sender goes on after its silence, sequence numbers far ahead.
    assert!(f.check(7, 3100, 503.1, 3.102).is_ok());
}

#[test]
fn sequence_jumps_after_silence_are_allowed_at_the_sender_rate() {
    let mut f = live();
    // 2 s of one-way loss at 1 kHz: the sender is 2000 ahead.
    assert!(f.check(7, 2100, 502.1, 2.102).is_ok());
}

#[test]
fn another_session_is_refused_while_the_followed_one_lives_then_taken_over() {
    let mut f = live();
    assert_eq!(f.check(9, 1, 0.0, 0.101), Err(Reject::OtherSender));
    // After 0.5 s of the followed session's silence, a new session (a
    // restarted site, its own clock) is taken over.
    assert!(f.check(9, 1, 77.0, 0.7).is_ok());
    assert_eq!(f.restarts, 1);
    assert_eq!(f.session(), Some(9));
    assert!(f.check(9, 2, 77.001, 0.701).is_ok());
    assert_eq!(f.check(7, 101, 500.101, 0.702), Err(Reject::OtherSender));
}

#[test]
fn a_restart_after_silence_within_one_session_starts_over() {
    let mut f = live();
    assert_eq!(
        f.check(7, 1, 900.0, 0.2),
        Err(Reject::OutOfOrder),
        "not yet silent long enough"
    );
    assert!(f.check(7, 1, 900.0, 0.8).is_ok());
    assert_eq!(f.restarts, 1);
}

#[test]
fn accepted_messages_report_their_age_beyond_the_fastest_delivery() {
    let mut f = live();
    let a = f.check(7, 101, 500.101, 0.101 + 0.012).unwrap();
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
