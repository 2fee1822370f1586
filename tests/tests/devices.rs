//! A person's devices at the operator site, against real processes: a ROS 2
//! Twist stream published by an independent implementation of the format
//! (`tests/ros2/ros2_side.py twist`: rosbags over eclipse-zenoh, as
//! teleop_twist_keyboard would), and the keyboard in a real terminal under
//! tmux (`send-keys`, `capture-pane`).

use std::process::Command;
use std::time::Duration;

use teleop_tests::{args, bin, python_has, repo, skip, SiteProcess};

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn endpoint() -> String {
    format!(
        "tcp/127.0.0.1:{}",
        teleop_link::transport::free_port().unwrap()
    )
}

fn position(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("a position: {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

#[test]
fn a_ros2_twist_stream_moves_the_hand_and_the_slave_that_way() {
    let _serial = serial();
    if !python_has("rosbags, zenoh") {
        return skip(
            "python3 with rosbags and eclipse-zenoh is needed (pip install rosbags eclipse-zenoh)",
        );
    }
    let (remote_ep, operator_ep) = (endpoint(), endpoint());
    let prefix = format!("teleop/twist-{}", std::process::id());
    let remote = SiteProcess::start(
        "remote-site",
        &args(&[
            "run",
            "--listen",
            &remote_ep,
            "--duration",
            "14",
            "--prefix",
            &prefix,
            "--ros2",
        ]),
        "twist",
    );
    std::thread::sleep(Duration::from_millis(800));
    let operator = SiteProcess::start(
        "operator-site",
        &args(&[
            "run",
            "--connect",
            &remote_ep,
            "--listen",
            &operator_ep,
            "--prefix",
            &prefix,
            "--device",
            "ros2-twist",
            "--ros2",
            "--duration",
            "11",
        ]),
        "twist",
    );
    std::thread::sleep(Duration::from_millis(800));
    // 0.1 m/s along +y for 2.5 s, × the default --twist-scale 0.2: the intent moves 50 mm.
    let out = Command::new("python3")
        .current_dir(repo())
        .args([
            "tests/ros2/ros2_side.py",
            "twist",
            "--connect",
            &operator_ep,
            "--connect",
            &remote_ep,
        ])
        .args([
            "--linear",
            "0",
            "0.1",
            "0",
            "--seconds",
            "2.5",
            "--settle",
            "2",
        ])
        .output()
        .unwrap();
    let op = operator.finish();
    let _ = remote.finish();
    assert!(
        out.status.success(),
        "ros2_side.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tokens = py["tokens"].as_array().unwrap();
    assert!(
        tokens.iter().any(|t| t
            .as_str()
            .unwrap()
            .contains("/MS/%/%/teleop_operator/%cmd_vel/geometry_msgs::msg::dds_::Twist_/")),
        "the operator's cmd_vel subscription token: {tokens:#?}"
    );
    let d = |arm: &str| {
        let (a, b) = (position(&py["before"][arm]), position(&py["after"][arm]));
        [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
    };
    let (m, s) = (d("master"), d("slave"));
    let published = py["published"].as_f64().unwrap();
    // The last Twist is zero: the intent moved for the publishing time.
    let expected = 0.2 * 0.1 * published * 0.05;
    assert!(
        (m[1] - expected).abs() < 0.1 * expected,
        "the handle moved {m:?} m for an intent of {expected} m along +y"
    );
    assert!(
        m[0].abs() < 5e-3 && m[2].abs() < 5e-3,
        "the handle moved off +y: {m:?}"
    );
    let scale = op["position_scale"].as_f64().unwrap();
    assert!(
        (s[1] - scale * m[1]).abs() < 0.1 * scale * m[1],
        "the slave moved {s:?} m, the handle {m:?} m, the scale is {scale}"
    );
    assert!(
        s[0].abs() < 0.01 && s[2].abs() < 0.01,
        "the slave moved off +y: {s:?}"
    );
}

fn tmux(a: &[&str]) -> std::process::Output {
    Command::new("tmux").args(a).output().expect("tmux")
}

/// Waits until the pane shows `what`, for at most `seconds`; returns the pane.
fn wait_for(session: &str, what: &str, seconds: f64) -> String {
    let start = std::time::Instant::now();
    loop {
        let pane = String::from_utf8_lossy(&tmux(&["capture-pane", "-p", "-t", session]).stdout)
            .to_string();
        if pane.contains(what) || start.elapsed().as_secs_f64() > seconds {
            return pane;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn the_keyboard_drives_the_hand_in_a_real_terminal() {
    let _serial = serial();
    if Command::new("tmux").arg("-V").output().is_err() {
        return skip("tmux is needed for the keyboard test (apt-get install tmux)");
    }
    let remote_ep = endpoint();
    let prefix = format!("teleop/keys-{}", std::process::id());
    let remote = SiteProcess::start(
        "remote-site",
        &args(&[
            "run",
            "--listen",
            &remote_ep,
            "--duration",
            "30",
            "--prefix",
            &prefix,
        ]),
        "keys",
    );
    std::thread::sleep(Duration::from_millis(800));
    let session = format!("teleop-keys-{}", std::process::id());
    let summary = std::env::temp_dir().join(format!("{session}.json"));
    let _ = std::fs::remove_file(&summary);
    let cmd = format!(
        "cd {} && {} run --device keyboard --connect {remote_ep} --prefix {prefix} --summary {} 2>/dev/null",
        repo().display(),
        bin("operator-site").display(),
        summary.display()
    );
    let started = tmux(&[
        "new-session",
        "-d",
        "-s",
        &session,
        "-x",
        "160",
        "-y",
        "12",
        &cmd,
    ]);
    assert!(
        started.status.success(),
        "tmux: {}",
        String::from_utf8_lossy(&started.stderr)
    );
    struct Kill(String);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = Command::new("tmux")
                .args(["kill-session", "-t", &self.0])
                .output();
        }
    }
    let _kill = Kill(session.clone());
    let pane = wait_for(&session, "| linked |", 15.0);
    assert!(
        pane.contains("| linked |") && pane.contains("felt"),
        "the status line:\n{pane}"
    );
    for _ in 0..5 {
        tmux(&["send-keys", "-t", &session, "Up"]);
        std::thread::sleep(Duration::from_millis(150));
    }
    let pane = wait_for(&session, "intent +0.000 +0.050 +0.000", 5.0);
    assert!(
        pane.contains("intent +0.000 +0.050 +0.000"),
        "five presses of Up:\n{pane}"
    );
    std::thread::sleep(Duration::from_secs(2));
    tmux(&["send-keys", "-t", &session, "Space"]);
    let pane = wait_for(&session, "clutch open", 5.0);
    assert!(
        pane.contains("clutch open"),
        "space opens the clutch:\n{pane}"
    );
    tmux(&["send-keys", "-t", &session, "Space"]);
    let pane = wait_for(&session, "clutch closed", 5.0);
    assert!(
        pane.contains("clutch closed"),
        "space closes it again:\n{pane}"
    );
    tmux(&["send-keys", "-t", &session, "q"]);
    let start = std::time::Instant::now();
    while !summary.exists() && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(300));
    let text =
        std::fs::read_to_string(&summary).unwrap_or_else(|e| panic!("q wrote no summary ({e})"));
    let op: serde_json::Value = serde_json::from_str(&text).unwrap();
    let _ = std::fs::remove_file(&summary);
    assert!(op["linked_ticks"].as_u64().unwrap() > 1000, "{op}");
    assert_eq!(
        op["reindexes"].as_u64().unwrap(),
        2,
        "the clutch re-indexed the map once more"
    );
    drop(remote);
}
