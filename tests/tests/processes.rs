//! The two sites as separate OS processes over real Zenoh sessions on loopback TCP.

use std::path::PathBuf;
use std::process::Command;

fn bin(name: &str) -> PathBuf {
    // target/<profile>/deps/<this test> → target/<profile>/<name>
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let p = dir.join(name);
    assert!(p.is_file(), "{p:?} is built by `cargo test --workspace`");
    p
}

#[test]
fn demo_runs_both_sites_as_separate_processes() {
    let repo = teleop_tests::repo();
    let summary = std::env::temp_dir().join(format!("demo-{}.json", std::process::id()));
    let out = Command::new(bin("operator-site"))
        .current_dir(&repo)
        .args([
            "demo",
            "--scenario",
            "config/scenarios/wall.toml",
            "--summary",
        ])
        .arg(&summary)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let op = &v["operator"];
    let remote = &v["remote"];
    println!("{}", serde_json::to_string_pretty(&v).unwrap());
    assert_eq!(v["remote_exit"], 0);
    assert!(
        op["linked_ticks"].as_u64().unwrap() > 3000,
        "the sites exchanged state"
    );
    assert!(
        op["contact_peak_n"].as_f64().unwrap() > 1.0,
        "the slave reached the wall"
    );
    assert!(op["tracking_max_m"].as_f64().unwrap() < 0.02);
    assert!(op["round_trip_p50_ms"].as_f64().unwrap() > 0.0);
    assert!(remote["rejected"]["accepted"].as_u64().unwrap() > 3000);
    assert_eq!(remote["rejected"]["malformed"], 0);
    let _ = std::fs::remove_file(summary);
}
