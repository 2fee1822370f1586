//! A person's devices at the operator site, against real processes: a ROS 2
//! Twist stream published by an independent implementation of the format
//! (`tests/ros2/ros2_side.py twist`: rosbags over eclipse-zenoh, as
//! teleop_twist_keyboard would), a Cartesian haptic device's ROS 2 driver
//! played by the same (`ros2_side.py device`), and the keyboard in a real
//! terminal under tmux (`send-keys`, `capture-pane`).

use std::process::Command;
use std::time::Duration;

use teleop_tests::{args, bin, loopback_endpoint, python_has, repo, skip, SiteProcess};

fn position(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("a position: {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

#[test]
fn a_ros2_twist_stream_moves_the_hand_and_the_slave_that_way() {
    let _serial = teleop_tests::serial();
    if !python_has("rosbags, zenoh") {
        return skip(
            "python3 with rosbags and eclipse-zenoh is needed (pip install rosbags eclipse-zenoh)",
        );
    }
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    // As a ROS 2 user runs it: the Twist publisher reaches the operator
    // (and reads the slave's pose) only through the host's router.
    let router_ep = loopback_endpoint();
    let _router = teleop_tests::zenoh_router(&router_ep);
    let prefix = format!("teleop/twist-{}", std::process::id());
    let remote = SiteProcess::remote(
        &remote_ep,
        &prefix,
        &["--duration", "14", "--ros2", "--connect", &router_ep],
        "twist",
    );
    remote.wait_running();
    let operator = SiteProcess::operator(
        &remote_ep,
        &operator_ep,
        &prefix,
        &[
            "--hand",
            "ros2-twist",
            "--ros2",
            "--duration",
            "11",
            "--connect",
            &router_ep,
        ],
        "twist",
    );
    operator.wait_running();
    // 0.1 m/s along +y for 2.5 s, × the default --twist-scale 0.2: the intent moves 50 mm.
    let out = Command::new("python3")
        .current_dir(repo())
        .args([
            "tests/ros2/ros2_side.py",
            "twist",
            "--connect",
            &router_ep,
            "--mode",
            "client",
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
    let op = operator.finish_operator();
    let _ = remote.finish_remote();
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
    let scale = op.position_scale;
    assert!(
        (s[1] - scale * m[1]).abs() < 0.1 * scale * m[1],
        "the slave moved {s:?} m, the handle {m:?} m, the scale is {scale}"
    );
    assert!(
        s[0].abs() < 0.01 && s[2].abs() < 0.01,
        "the slave moved off +y: {s:?}"
    );
}

/// The samples of `list` (each `[t, …]`) with t in [a, b).
fn within(list: &serde_json::Value, a: f64, b: f64) -> Vec<Vec<f64>> {
    list.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .filter_map(|v| v.as_f64())
                .collect::<Vec<f64>>()
        })
        .filter(|r| r[0] >= a && r[0] < b)
        .collect()
}

/// The wrenches the operator's tick made (their stamps, on the sender's
/// clock, mapped to the driver's start) in [a, b): rows as [`within`]'s.
fn made_within(list: &serde_json::Value, a: f64, b: f64) -> Vec<Vec<f64>> {
    within(list, f64::NEG_INFINITY, f64::INFINITY)
        .into_iter()
        .filter(|r| r[7] >= a && r[7] < b)
        .collect()
}

/// A message as it arrived: when (s, wall clock) and its payload.
type Arrived = (f64, Vec<u8>);

fn mean(rows: &[Vec<f64>], i: usize) -> f64 {
    rows.iter().map(|r| r[i]).sum::<f64>() / rows.len().max(1) as f64
}

fn force(r: &[f64]) -> f64 {
    (r[1] * r[1] + r[2] * r[2] + r[3] * r[3]).sqrt()
}

#[test]
fn a_haptic_device_through_ros2_feels_the_wall_and_nothing_when_let_go() {
    let _serial = teleop_tests::serial();
    if !python_has("rosbags, zenoh") {
        return skip(
            "python3 with rosbags and eclipse-zenoh is needed (pip install rosbags eclipse-zenoh)",
        );
    }
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/haptic-{}", std::process::id());
    // σ small enough that the wall's reflected force fits the device's limit.
    let (sigma, limit) = (0.1, 8.0);
    let config = std::env::temp_dir().join(format!("haptic-{}.toml", std::process::id()));
    std::fs::write(
        &config,
        format!("[mapping]\nforce_scale = {sigma}\n[device]\nforce_limit = {limit}\n"),
    )
    .unwrap();
    let remote = SiteProcess::remote(
        &remote_ep,
        &prefix,
        &[
            "--duration",
            "17",
            "--scenario",
            "config/scenarios/wall.toml",
            "--ros2",
        ],
        "haptic",
    );
    remote.wait_running();
    let operator = SiteProcess::start(
        "operator-site",
        &args(&[
            "run",
            "--config",
            config.to_str().unwrap(),
            "--connect",
            &remote_ep,
            "--listen",
            &operator_ep,
            "--prefix",
            &prefix,
            "--driver",
            "haptic-ros2",
            "--duration",
            "14",
        ]),
        "haptic",
    );
    operator.wait_running();
    // The wrench commands are recorded here, by a session connected as the
    // driver's is: the Python driver's own session stops receiving them
    // after 1–5 s in most runs (with callbacks or queues), while this one
    // receives every one to the end (docs/TESTING.md). Kept raw, decoded
    // after the run; each with its arrival on the wall clock.
    let recorder = teleop_link::transport::open(&teleop_link::transport::SessionSettings {
        connect: vec![operator_ep.clone(), remote_ep.clone()],
        ..Default::default()
    })
    .unwrap();
    let received: std::sync::Arc<std::sync::Mutex<Vec<Arrived>>> = Default::default();
    let _recording = {
        use zenoh::Wait;
        let r = received.clone();
        recorder
            .declare_subscriber("0/device/wrench_command/**")
            .callback(move |s| {
                let now = teleop_tests::ros2_peer::now_s();
                r.lock()
                    .unwrap()
                    .push((now, s.payload().to_bytes().to_vec()));
            })
            .wait()
            .unwrap()
    };
    let out = Command::new("python3")
        .current_dir(repo())
        .args([
            "tests/ros2/ros2_side.py",
            "device",
            "--connect",
            &operator_ep,
            "--connect",
            &remote_ep,
        ])
        .output()
        .unwrap();
    let op = operator.finish_operator();
    let _ = remote.finish_remote();
    let _ = std::fs::remove_file(&config);
    assert!(
        out.status.success(),
        "ros2_side.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let _ = std::fs::write("/tmp/haptic-py.json", &out.stdout);
    let _ = std::fs::write("/tmp/haptic-py.err", &out.stderr);
    let mark = |name: &str| {
        let m = py["marks"][name].as_array().unwrap();
        (m[0].as_f64().unwrap(), m[1].as_f64().unwrap())
    };
    let dev = op.device.as_ref().expect("the device's report");
    println!("device: {dev:?}");
    // The operator's endpoints, with rosbags' type hashes.
    let tokens: Vec<&str> = py["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    for (role, topic, ty) in [
        ("MS", "pose", "geometry_msgs::msg::dds_::PoseStamped_"),
        ("MS", "twist", "geometry_msgs::msg::dds_::TwistStamped_"),
        ("MS", "enable", "std_msgs::msg::dds_::Bool_"),
        (
            "MP",
            "wrench_command",
            "geometry_msgs::msg::dds_::WrenchStamped_",
        ),
    ] {
        let want = format!(
            "/{role}/%/%/teleop_operator/%device%{topic}/{ty}/{}/",
            py["hashes"][topic].as_str().unwrap()
        );
        assert!(
            tokens.iter().any(|t| t.contains(&want)),
            "no token with {want}: {tokens:#?}"
        );
    }
    // Rows as the driver writes them: received and made (the stamp), in s
    // from the driver's start, the wrench and its frame.
    let t0 = py["t0_wall_ns"].as_f64().unwrap() * 1e-9;
    let rows: Vec<serde_json::Value> = received
        .lock()
        .unwrap()
        .iter()
        .map(|(at, bytes)| {
            let w: teleop_link::ros2::WrenchStamped =
                teleop_link::ros2::decode(bytes).expect("a WrenchStamped");
            let made = w.header.stamp.sec as f64 + w.header.stamp.nanosec as f64 * 1e-9 - t0;
            let (f, m) = (w.wrench.force, w.wrench.torque);
            serde_json::json!([
                at - t0,
                f.x,
                f.y,
                f.z,
                m.x,
                m.y,
                m.z,
                w.header.frame_id,
                made
            ])
        })
        .collect();
    println!(
        "wrenches: {} recorded here, {} by the Python driver",
        rows.len(),
        py["wrenches"].as_array().map_or(0, Vec::len)
    );
    let recorded = serde_json::Value::Array(rows);
    let wrenches = &recorded;
    let frames: Vec<&str> = wrenches
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w[7].as_str().unwrap())
        .collect();
    assert!(
        frames.iter().all(|f| *f == "device_base"),
        "the wrench is in the pose's frame"
    );
    let per_half_second = |col: usize| {
        let mut bins = [0u32; 20];
        for r in within(wrenches, f64::NEG_INFINITY, f64::INFINITY) {
            if (0.0..10.0).contains(&r[col]) {
                bins[(r[col] * 2.0) as usize] += 1;
            }
        }
        bins
    };
    // At rest, before the push: nothing to feel.
    let (rest0, rest1) = mark("rest");
    let rest = made_within(wrenches, rest0 + 0.5, rest1);
    assert!(
        rest.len() > 500,
        "{} wrenches at rest; per half second made {:?}, received {:?}",
        rest.len(),
        per_half_second(7),
        per_half_second(0)
    );
    let most = rest.iter().map(|r| force(r)).fold(0.0, f64::max);
    assert!(most < 0.05, "{most} N felt at rest");
    // Holding the handle pushed past the wall: the wall's reflected force.
    // At steady state the felt force is σ F_s plus the coupling spring
    // stretched by the slave's deflection, α s F_s (config.rs, `alpha`).
    let (h0, h1) = mark("hold");
    let held = made_within(wrenches, h0 + 0.5, h1);
    let slave = within(&py["slave_wrench"], h0 + 0.5, h1);
    assert!(
        held.len() > 500 && slave.len() > 50,
        "{} wrenches, {} slave wrenches; wrenches per half second made {:?}, received {:?}",
        held.len(),
        slave.len(),
        per_half_second(7),
        per_half_second(0)
    );
    let (felt, slave_fx) = (mean(&held, 1), mean(&slave, 1));
    assert!(
        felt < -1.0 && slave_fx < -5.0,
        "no push-back: felt {felt} N, the slave's {slave_fx} N"
    );
    let (alpha, s) = (op.alpha, op.position_scale);
    let (ratio, expected) = (felt / slave_fx, sigma + alpha * s);
    assert!(
        (ratio - expected).abs() < 0.05 * expected,
        "felt {felt} N for the slave's {slave_fx} N: ratio {ratio}, expected σ + α s = {expected} (σ alone: {sigma})"
    );
    assert!(
        held.iter().all(|r| force(r) <= limit + 1e-9),
        "the device's force limit"
    );
    // Letting go of the dead-man: the wrench falls to zero and stays there.
    let enable = py["enable"].as_array().unwrap();
    let (t_off, t_on) = (
        enable[1][0].as_f64().unwrap(),
        enable[2][0].as_f64().unwrap(),
    );
    assert!(!enable[1][1].as_bool().unwrap() && enable[2][1].as_bool().unwrap());
    let after = made_within(wrenches, t_off, t_on);
    let first_zero = after
        .iter()
        .position(|r| r[1..7].iter().all(|x| *x == 0.0))
        .expect("the wrench fell to zero after the dead-man was let go");
    assert!(
        after[first_zero][7] - t_off < 0.3,
        "the wrench fell to zero {} s after the dead-man was let go",
        after[first_zero][7] - t_off
    );
    assert!(
        after[first_zero..]
            .iter()
            .all(|r| r[1..7].iter().all(|x| *x == 0.0)),
        "a wrench after the first zero one, with the dead-man let go"
    );
    assert!(dev.ticks.released_ticks > 400, "{dev:?}");
    // Silence: no wrench rendered, the slave held, and when the device speaks
    // again from a handle moved along +y the map is re-indexed, not jumped.
    let (s0, s1) = mark("silent");
    // Judged by when the operator made each wrench (its stamp), not when the
    // driver's thread got it: a stall of the receiving side must not move a
    // wrench made before the silence into it.
    let silent = made_within(wrenches, s0 + 0.2, s1);
    assert!(
        !silent.is_empty(),
        "no wrench made while the device was silent ({s0:.2}–{s1:.2} s); per half second made {:?}, received {:?}",
        per_half_second(7),
        per_half_second(0)
    );
    let felt = silent.iter().find(|r| r[1..7].iter().any(|x| *x != 0.0));
    assert!(
        felt.is_none(),
        "a wrench made {:.3} s into a silence that began at {s0:.3} s: {felt:?}",
        felt.map_or(0.0, |r| r[7] - s0)
    );
    assert!(
        dev.ticks.silent_ticks >= 500,
        "the watchdog saw {} silent ticks of a 0.6 s silence",
        dev.ticks.silent_ticks
    );
    let (_, again1) = mark("again");
    let before = within(&py["slave_pose"], s0 - 0.3, s0);
    let later = within(&py["slave_pose"], again1 - 0.5, again1);
    let moved = mean(&later, 2) - mean(&before, 2);
    let shift = 0.01 * s; // what following the moved handle would have done
    assert!(
        moved.abs() < 0.05 * shift,
        "the slave moved {moved} m along y after the silence (following would be {shift} m)"
    );
    assert!(
        op.reindexes >= 3,
        "engaging, the dead-man taken again, the device back: {}",
        op.reindexes
    );
    assert_eq!(dev.counts.refused, 0, "{dev:?}");
    assert_eq!(dev.put_errors, 0, "{dev:?}");
    assert!(
        dev.counts.poses + 50 >= py["poses_published"].as_u64().unwrap(),
        "{dev:?}: poses lost of {}",
        py["poses_published"]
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
    let _serial = teleop_tests::serial();
    if Command::new("tmux").arg("-V").output().is_err() {
        return skip("tmux is needed for the keyboard test (apt-get install tmux)");
    }
    let remote_ep = loopback_endpoint();
    let prefix = format!("teleop/keys-{}", std::process::id());
    let remote = SiteProcess::remote(&remote_ep, &prefix, &["--duration", "30"], "keys");
    remote.wait_running();
    let session = format!("teleop-keys-{}", std::process::id());
    let summary = std::env::temp_dir().join(format!("{session}.json"));
    let _ = std::fs::remove_file(&summary);
    let cmd = format!(
        "cd {} && {} run --hand keyboard --connect {remote_ep} --prefix {prefix} --summary {} 2>/dev/null",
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
    let op: teleop_tests::OperatorSummary = teleop_tests::parse_summary(&text, "of q");
    let _ = std::fs::remove_file(&summary);
    assert!(op.linked_ticks > 1000, "{op:?}");
    assert_eq!(op.reindexes, 2, "the clutch re-indexed the map once more");
    drop(remote);
}
