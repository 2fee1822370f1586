//! Every shipped scenario through the programs (`operator-site demo`, the
//! remote site as its own process, real Zenoh sessions), at the scale and
//! boundary the programs choose from the two arms, on the simulator and on
//! MuJoCo: each ends clean (no fault of any kind, no arm stopped, the
//! channel passive), and the verdict line says so.

use std::path::{Path, PathBuf};

use teleop_tests::{repo, run_demo, DemoRun};

/// The files of `config/scenarios/`, sorted.
fn scenarios() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo().join("config/scenarios"))
        .expect("config/scenarios")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

/// The demo of `scenario` on `driver`; the soak scenario (an hour) for 5 s.
fn demo(scenario: &Path, driver: &str) -> DemoRun {
    let name = scenario.file_stem().unwrap().to_string_lossy().into_owned();
    let mut args = vec![
        "--scenario".to_string(),
        scenario.display().to_string(),
        "--slave".into(),
        driver.into(),
        "--rerun".into(),
        "off".into(),
    ];
    if name == "soak" {
        args.extend(["--duration".into(), "5".into()]);
    }
    run_demo(&args)
}

/// Runs every scenario on `driver`; returns what was wrong with each that was not clean.
fn every_scenario(driver: &'static str) -> Vec<String> {
    let mut wrong = Vec::new();
    for file in scenarios() {
        let name = file.file_stem().unwrap().to_string_lossy().into_owned();
        let run = demo(&file, driver);
        let v = &run.summary;
        let (faults, stop) = (v.remote.faults.total(), v.remote.arm.stop_reason);
        println!(
            "{driver} {name}: {}; faults {faults}, holding {} of {} ticks, tool up to {:.3} m/s, created {:+.4} J",
            v.verdict.line(),
            v.remote.holding_ticks,
            v.remote.run.ticks,
            v.remote.tool_speed_max,
            v.channel_created_j
        );
        let line = run
            .stdout
            .lines()
            .find(|l| l.trim_start().starts_with("verdict"))
            .unwrap_or("")
            .to_string();
        if !v.verdict.is_clean() || faults > 0 || stop.is_some() || v.remote_exit != Some(0) {
            wrong.push(format!(
                "{driver} {name}: {} ({:?})",
                v.verdict.line(),
                v.remote.faults
            ));
        }
        if !line.contains("clean: no fault") {
            wrong.push(format!("{driver} {name}: the printed verdict is `{line}`"));
        }
    }
    wrong
}

#[test]
fn every_shipped_scenario_runs_clean_through_the_programs_on_both_plants() {
    let _serial = teleop_tests::serial();
    assert!(scenarios().len() >= 10, "{:?}", scenarios());
    // The two plants side by side (each demo is two 1 kHz processes): the
    // verdicts count faults and holds, which a busy machine does not make.
    let mujoco = cfg!(feature = "mujoco").then(|| std::thread::spawn(|| every_scenario("mujoco")));
    let mut wrong = every_scenario("sim");
    match mujoco {
        Some(m) => wrong.extend(m.join().expect("the MuJoCo runs")),
        None => teleop_tests::skip("MuJoCo: build with --features teleop-tests/mujoco"),
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
