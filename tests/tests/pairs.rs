//! Any arm pair: arms from `example-robot-data` with only their URDF and
//! tip, on the lock-step harness (the short form of the pair matrix of
//! docs/PAIRS.md) and as the two programs over Zenoh.

use std::process::Command;

use teleop_tests::pairs::{self, Arm, PairRow, TRACKING_RMS_TARGET};
use teleop_tests::{bin, OSCILLATION_LIMIT};

fn robots() -> Option<std::path::PathBuf> {
    match pairs::robots_dir() {
        Ok(d) => Some(d),
        Err(e) => {
            teleop_tests::skip(&e);
            None
        }
    }
}

fn arm(dir: &std::path::Path, label: &str) -> Arm {
    pairs::third_party_arms(dir)
        .into_iter()
        .find(|a| a.label == label)
        .unwrap()
}

fn check(row: &PairRow) {
    println!("{}", pairs::table(std::slice::from_ref(row)));
    assert!(
        row.failure.is_none(),
        "{}",
        row.failure.as_deref().unwrap_or("")
    );
    assert!(
        row.circle_rms <= TRACKING_RMS_TARGET,
        "{} → {}: circle rms {:.2} mm",
        row.master,
        row.slave,
        row.circle_rms * 1e3
    );
    assert!(
        row.wall_peak > 1.0,
        "the slave reached the wall: {} N",
        row.wall_peak
    );
    assert!(
        row.wall_oscillation < OSCILLATION_LIMIT,
        "the wall held still: {} N peak to peak",
        row.wall_oscillation
    );
    assert!(row.meets_targets());
}

#[test]
fn third_party_slaves_follow_the_shipped_master() {
    let Some(dir) = robots() else { return };
    for slave in ["panda", "ur5"] {
        check(&pairs::run_pair(&Arm::master6(), &arm(&dir, slave)));
    }
}

#[test]
fn third_party_masters_drive_the_shipped_slave() {
    let Some(dir) = robots() else { return };
    for master in ["so101", "ur3"] {
        check(&pairs::run_pair(&arm(&dir, master), &Arm::slave7()));
    }
}

#[test]
fn a_third_party_pair_meets_the_targets() {
    let Some(dir) = robots() else { return };
    check(&pairs::run_pair(&arm(&dir, "so101"), &arm(&dir, "panda")));
}

/// `<program> check-config <file> --urdf <arm> --tip <tip>`: its output, which must succeed.
fn check_config(program: &str, file: &str, arm: &Arm, tip: &str) -> String {
    let out = Command::new(bin(program))
        .current_dir(teleop_tests::repo())
        .args(["check-config", file, "--urdf"])
        .arg(&arm.urdf)
        .args(["--tip", tip])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn check_config_prints_what_either_site_would_use_for_any_arm() {
    let Some(dir) = robots() else { return };
    let panda = arm(&dir, "panda");
    let text = check_config("remote-site", "config/remote.toml", &panda, "panda_hand");
    for want in [
        "slave `panda`",
        "elbow      panda_link",
        "sensor     panda_hand (chosen: the tip)",
        "elbow_frame = \"panda_link",
        "start = [",
    ] {
        assert!(text.contains(want), "{want} in\n{text}");
    }
    // What it printed loads back as a configuration and names the panda's links.
    let pinned = std::env::temp_dir().join(format!("pinned-{}.toml", std::process::id()));
    std::fs::write(&pinned, text.as_bytes()).unwrap();
    let cfg = remote_site::RemoteConfig::from_file(&pinned).unwrap();
    let _ = std::fs::remove_file(&pinned);
    assert_eq!(cfg.arm.start.len(), 7);
    assert_eq!(cfg.arm.sensor_frame.as_deref(), Some("panda_hand"));
    let so101 = arm(&dir, "so101");
    let text = check_config(
        "operator-site",
        "config/operator.toml",
        &so101,
        "gripper_frame_link",
    );
    for want in [
        "master `so101",
        "manipulability",
        "reach",
        "set at session start",
    ] {
        assert!(text.contains(want), "{want} in\n{text}");
    }
    // A five-joint arm as the slave: refused at start, saying why.
    let out = Command::new(bin("remote-site"))
        .current_dir(teleop_tests::repo())
        .args(["run", "--duration", "1", "--urdf"])
        .arg(&so101.urdf)
        .args(["--tip", "gripper_frame_link"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("at least 6 joints"), "{err}");
}

#[test]
fn both_programs_run_a_third_party_pair_with_only_urdf_and_tip() {
    let Some(dir) = robots() else { return };
    let (ur5, panda) = (arm(&dir, "ur5"), arm(&dir, "panda"));
    let id = std::process::id();
    let port = teleop_link::transport::free_port().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let prefix = format!("teleop/pairs-{id}");
    let rs = std::env::temp_dir().join(format!("pairs-remote-{id}.json"));
    let os = std::env::temp_dir().join(format!("pairs-operator-{id}.json"));
    let remote = Command::new(bin("remote-site"))
        .current_dir(teleop_tests::repo())
        .args([
            "run",
            "--listen",
            &endpoint,
            "--prefix",
            &prefix,
            "--duration",
            "9",
        ])
        .args(["--scenario", "config/scenarios/wall.toml", "--summary"])
        .arg(&rs)
        .arg("--urdf")
        .arg(&panda.urdf)
        .args(["--tip", "panda_hand"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let operator = Command::new(bin("operator-site"))
        .current_dir(teleop_tests::repo())
        .args(["run", "--connect", &endpoint, "--prefix", &prefix])
        .args(["--scenario", "config/scenarios/wall.toml", "--summary"])
        .arg(&os)
        .arg("--urdf")
        .arg(&ur5.urdf)
        .args(["--tip", "tool0"])
        .output()
        .unwrap();
    let remote_out = remote.wait_with_output().unwrap();
    let remote_err = String::from_utf8_lossy(&remote_out.stderr);
    assert!(
        operator.status.success(),
        "{}",
        String::from_utf8_lossy(&operator.stderr)
    );
    assert!(remote_out.status.success(), "{remote_err}");
    // Each site said what it chose.
    assert!(
        remote_err.contains("slave `panda`") && remote_err.contains("elbow"),
        "{remote_err}"
    );
    let operator_err = String::from_utf8_lossy(&operator.stderr);
    assert!(operator_err.contains("s = "), "{operator_err}");
    let (o, r): (teleop_tests::OperatorSummary, teleop_tests::RemoteSummary) = (
        teleop_tests::read_summary(&os),
        teleop_tests::read_summary(&rs),
    );
    let _ = std::fs::remove_file(&os);
    let _ = std::fs::remove_file(&rs);
    assert!(o.linked_ticks > 3000, "{o:?}");
    assert!(o.contact_peak_n > 1.0, "the panda reached the wall: {o:?}");
    assert!(r.arm.stopped_at.is_none(), "{r:?}");
    assert!(r.tool_speed_max < 1.0, "no blow-up: {r:?}");
}
