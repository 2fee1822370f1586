//! The soak command, short: both sites as processes for 20 s with jitter and
//! loss, statistics every 5 s; the full hour's figures are in the README.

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
        let rows = v[format!("{site}_rows")].as_array().unwrap();
        assert!(rows.len() >= 4, "{site}: {} intervals", rows.len());
        // An interval closes on the wall clock; a stall near its end leaves
        // the catch-up ticks to the next one, so each holds 5 000 ticks give
        // or take the longest stall (ms) of the run.
        let stall = rows
            .iter()
            .map(|r| r["worst_lateness_ms"].as_f64().unwrap())
            .fold(0.0, f64::max);
        let slack = 2.0 + stall.ceil();
        let total: u64 = rows[..4].iter().map(|r| r["ticks"].as_u64().unwrap()).sum();
        assert!(
            (total as f64 - 20_000.0).abs() <= slack,
            "{site}: {total} ticks in 20 s"
        );
        for r in &rows[..4] {
            let ticks = r["ticks"].as_u64().unwrap() as f64;
            assert!(
                (ticks - 5000.0).abs() <= slack,
                "{site}: {ticks} ticks in 5 s (stalls up to {stall} ms)"
            );
            assert_eq!(r["refused"], 0, "{site}: nothing bad on the link");
            assert!(r["rss_kib"].as_u64().unwrap() > 1000, "{site}: memory read");
        }
        // Memory after the first interval (start-up) moves by less than 4 MiB.
        let rss: Vec<u64> = rows
            .iter()
            .map(|r| r["rss_kib"].as_u64().unwrap())
            .collect();
        let (lo, hi) = (
            *rss[1..].iter().min().unwrap(),
            *rss[1..].iter().max().unwrap(),
        );
        assert!(hi - lo < 4096, "{site}: memory {rss:?} KiB");
        // Tracking stays in the range of a clean run with inserted jitter and loss.
        for r in &rows[1..] {
            let rms = r["tracking_rms_mm"].as_f64().unwrap();
            assert!(rms < 10.0, "{site}: tracking rms {rms} mm at {}", r["t_s"]);
        }
    }
    assert!(
        stdout.contains("intervals; memory"),
        "the trends are printed"
    );
}
