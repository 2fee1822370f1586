//! The soak command, short: both sites as processes for 20 s with jitter and
//! loss, statistics every 5 s; the full hour's figures are in docs/OPERATIONS.md.

use std::process::Command;

use teleop_tests::bin;

#[test]
fn a_short_soak_reports_every_interval_and_stays_flat() {
    let json = std::env::temp_dir().join(format!("soak-{}.json", std::process::id()));
    let out = Command::new(bin("soak"))
        .args(["--duration", "20", "--every", "5", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_file(&json);
    for site in ["operator", "remote"] {
        let rows: Vec<teleop_site::interval_stats::IntervalRow> =
            serde_json::from_value(v[format!("{site}_rows")].clone()).expect("interval rows");
        assert!(rows.len() >= 4, "{site}: {} intervals", rows.len());
        // An interval closes on the wall clock; a stall near its end leaves
        // the catch-up ticks to the next one, so each holds 5 000 ticks give
        // or take the longest stall (ms) of the run.
        let stall = rows.iter().map(|r| r.worst_lateness_ms).fold(0.0, f64::max);
        let slack = 2.0 + stall.ceil();
        let total: u64 = rows[..4].iter().map(|r| r.ticks).sum();
        assert!(
            (total as f64 - 20_000.0).abs() <= slack,
            "{site}: {total} ticks in 20 s"
        );
        for r in &rows[..4] {
            let ticks = r.ticks as f64;
            assert!(
                (ticks - 5000.0).abs() <= slack,
                "{site}: {ticks} ticks in 5 s (stalls up to {stall} ms)"
            );
            assert_eq!(r.refused, 0, "{site}: nothing bad on the link");
            assert!(r.rss_kib > 1000, "{site}: memory read");
        }
        // Memory from the end of the second interval to the end of the
        // fourth grows by less than 512 KiB (a leak of 100 B a message, 2 kHz,
        // would add 2 MiB).
        let rss: Vec<u64> = rows.iter().map(|r| r.rss_kib).collect();
        assert!(
            rss[3].saturating_sub(rss[1]) < 512,
            "{site}: memory {rss:?} KiB"
        );
        // The link is alive in every interval after the first: with ±2 ms of
        // jitter and 2 % loss about 60 % of the messages are the newest when
        // due; a dead link accepts none, holds every tick and tracks none.
        for r in &rows[1..4] {
            let ticks = r.ticks as f64;
            let at = &r.t_s;
            let accepted = r.accepted as f64;
            assert!(
                accepted >= 0.4 * ticks,
                "{site} at {at}: accepted {accepted} of {ticks}"
            );
            let holding = r.holding_ticks as f64;
            assert!(
                holding <= 0.1 * ticks,
                "{site} at {at}: holding {holding} of {ticks}"
            );
            let tracked = r.tracked_ticks as f64;
            assert!(
                tracked >= 0.8 * ticks,
                "{site} at {at}: tracked {tracked} of {ticks}"
            );
            let rms = r.tracking_rms_mm;
            assert!(rms < 10.0, "{site}: tracking rms {rms} mm at {at}");
        }
    }
    assert!(
        stdout.contains("intervals; memory"),
        "the trends are printed"
    );
}
