//! Both sites over Zenoh with the slave in MuJoCo (feature `mujoco`; `.ci/run`
//! runs it with `--features teleop-tests/mujoco,…`): `operator-site demo
//! --plant mujoco` pushes the box of `config/scenarios/box_push.toml` along
//! its table, and the remote's Rerun recording, read back with Rerun's own
//! decoder, draws the box where MuJoCo moved it.
#![cfg(feature = "mujoco")]

use std::path::Path;
use std::process::Command;

mod recording;
use teleop_tests::bin;

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn the_demo_on_mujoco_pushes_the_box_and_the_recording_shows_it_moving() {
    let repo = teleop_tests::repo();
    let dir = std::env::temp_dir().join(format!("teleop-mujoco-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let summary = dir.join("summary.json");
    // The position scale of the runs that hold on MuJoCo (1.5; the 2.24
    // chosen from these arms' reach does not yet: docs/MEASUREMENTS.md,
    // "The slave in MuJoCo").
    let config = dir.join("operator.toml");
    let text = std::fs::read_to_string(repo.join("config/operator.toml")).unwrap();
    let scaled = text.replace("# position_scale = 1.5", "position_scale = 1.5");
    assert_ne!(
        scaled, text,
        "config/operator.toml has its position_scale line"
    );
    std::fs::write(&config, scaled).unwrap();
    let out = Command::new(bin("operator-site"))
        .current_dir(&repo)
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args([
            "--plant",
            "mujoco",
            "--scenario",
            "config/scenarios/box_push.toml",
            "--rerun",
        ])
        .arg(format!("save={}", dir.join("run.rrd").display()))
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("the slave in MuJoCo 3.17.0"),
        "the remote ran MuJoCo:\n{stderr}"
    );
    let s = json(&summary);
    assert_eq!(s["remote_exit"], 0, "the remote site ended cleanly");
    let remote = &s["remote"];
    assert_eq!(remote["faults"]["joint_too_fast"], 0, "{remote}");
    let ticks = s["operator"]["ticks"].as_u64().unwrap();
    let holding = remote["holding_ticks"].as_u64().unwrap();
    // Linked and following for most of the 7 s (the link's start, the
    // engage and the last half second aside).
    assert!(
        ticks > 6000 && holding * 4 < ticks,
        "{holding} of {ticks} ticks holding"
    );
    let (entities, _) = recording::read(&[dir.join("run-remote.rrd")]);
    let path = "remote/environment/scene_1_box";
    let b = entities.get(path).unwrap_or_else(|| {
        panic!(
            "{path} missing; have {:?}",
            entities.keys().collect::<Vec<_>>()
        )
    });
    assert!(b.boxes > 0, "the box is drawn");
    assert!(
        b.transforms.len() > 200,
        "the box placed {} times",
        b.transforms.len()
    );
    let x0 = b.transforms[0].1[0];
    let far = b
        .transforms
        .iter()
        .map(|t| t.1[0] - x0)
        .fold(0.0f32, f32::max);
    let sideways = b
        .transforms
        .iter()
        .map(|t| (t.1[1] - b.transforms[0].1[1]).abs())
        .fold(0.0f32, f32::max);
    println!("the box: pushed {far:.4} m along x, {sideways:.4} m sideways");
    assert!(far > 0.03, "the recorded box moved {far} m along x");
    assert!(
        sideways < 0.02,
        "the recorded box slid {sideways} m sideways"
    );
    // The table does not move: drawn once, never placed.
    let table = &entities["remote/environment/scene_0_block"];
    assert!(table.boxes > 0 && table.transforms.is_empty(), "{table:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
