//! Rerun recordings read back with Rerun's own decoder: both arms' link
//! entities with transforms at the logging rate, the wrench arrows, the
//! plots, and the recorded slave tip pose equal to the simulated one.

use std::collections::BTreeMap;
use std::process::Command;

use nalgebra::{IsometryMatrix3, Quaternion, Translation3, UnitQuaternion};
mod recording;
use recording::{read, Entity};

use teleop_tests::bin;

fn iso(t: &[f32; 3], q: &[f32; 4]) -> IsometryMatrix3<f64> {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(
        q[3] as f64,
        q[0] as f64,
        q[1] as f64,
        q[2] as f64,
    ));
    IsometryMatrix3::from_parts(
        Translation3::new(t[0] as f64, t[1] as f64, t[2] as f64),
        q.to_rotation_matrix(),
    )
}

/// Checks one recording of both sites; `duration` the run's length (s),
/// `final_tool` the simulated tool position at the end (remote summary).
fn check(entities: &BTreeMap<String, Entity>, duration: f64, final_tool: [f64; 3]) {
    let slave = teleop_tests::load("robots/slave7.urdf");
    let master = teleop_tests::load("robots/master6.urdf");
    for (model, root) in [(&slave, "remote/slave"), (&master, "operator/master")] {
        let (base, bodies) = teleop_site::viz::body_paths(model, root);
        for p in std::iter::once(&base).chain(&bodies) {
            let e = entities.get(p).unwrap_or_else(|| {
                panic!(
                    "{p} missing; have {:?}",
                    entities.keys().collect::<Vec<_>>()
                )
            });
            // 60 Hz poses: at least 70 % of 60 per second of the run (startup,
            // the link, and a loaded machine take some).
            let want = (0.7 * 60.0 * duration) as usize;
            assert!(
                e.transforms.len() >= want,
                "{p}: {} transforms, want ≥ {want}",
                e.transforms.len()
            );
            let span = (e.transforms.last().unwrap().0 - e.transforms[0].0) as f64 * 1e-9;
            let rate = (e.transforms.len() - 1) as f64 / span;
            assert!((40.0..=66.0).contains(&rate), "{p}: {rate:.1} Hz");
        }
        let visuals = entities
            .iter()
            .filter(|(k, v)| {
                k.starts_with(root) && k.contains("/visual_") && v.static_transform.is_some()
            })
            .count();
        assert_eq!(visuals, model.visuals.len(), "{root}: every visual placed");
    }
    // The slave's tip from the recorded chain at the last frame = the simulated tool.
    let (base, bodies) = teleop_site::viz::body_paths(&slave, "remote/slave");
    let last = |p: &str| {
        let (_, t, q) = entities[p].transforms.last().unwrap();
        iso(t, q)
    };
    let mut world_from_tip = last(&base);
    for b in &bodies {
        world_from_tip *= last(b);
    }
    world_from_tip *= slave.body_from_tip;
    let err = (world_from_tip.translation.vector - nalgebra::Vector3::from(final_tool)).norm();
    assert!(
        err < 2e-3,
        "recorded tip {} vs simulated {final_tool:?}: {err} m",
        world_from_tip.translation.vector
    );
    let elbow = entities.get("remote/elbow").map_or(0, |e| e.points);
    assert!(elbow as f64 > 50.0 * duration, "the elbow: {elbow} frames");
    for p in [
        "remote/plots/forces/contact_force_n",
        "remote/plots/redundancy/joint_limit_potential",
        "remote/plots/passivity/passivity_observed_j",
        "operator/plots/forces/felt_force_n",
        "operator/plots/link/round_trip_ms",
        "operator/plots/liapunov/master_kinetic_j",
        "operator/plots/liapunov/total_j",
    ] {
        let n = entities.get(p).map_or(0, |e| e.scalars.len());
        assert!(n as f64 > 100.0 * duration, "{p}: {n} points");
    }
    // The Liapunov function of eq. 3.12: its total is the sum of its three
    // terms at every plotted time (the master's kinetic energy is the
    // logger's, the rest the operator loop's), and the master moved.
    let terms: Vec<BTreeMap<i64, f64>> = [
        "master_kinetic_j",
        "slave_kinetic_j",
        "coupling_potential_j",
        "total_j",
    ]
    .iter()
    .map(|n| {
        entities[&format!("operator/plots/liapunov/{n}")]
            .scalars
            .iter()
            .copied()
            .collect()
    })
    .collect();
    let mut summed = 0;
    for (t, total) in &terms[3] {
        let parts: Vec<f64> = terms[..3]
            .iter()
            .filter_map(|m| m.get(t).copied())
            .collect();
        assert_eq!(parts.len(), 3, "every term plotted at {t}");
        let sum: f64 = parts.iter().sum();
        assert!(
            (total - sum).abs() <= 1e-9 * sum.abs().max(1e-6),
            "L {total} ≠ Σ {parts:?}"
        );
        assert!(parts.iter().all(|p| *p >= 0.0), "{parts:?}");
        summed += 1;
    }
    assert!(summed as f64 > 100.0 * duration);
    let ke_max = terms[0].values().fold(0.0f64, |a, b| a.max(*b));
    let l_max = terms[3].values().fold(0.0f64, |a, b| a.max(*b));
    println!("Liapunov function: {summed} points, L ≤ {l_max:.4} J, master's kinetic energy ≤ {ke_max:.4} J");
    assert!(
        ke_max > 1e-4,
        "the master's kinetic energy peaked at {ke_max} J"
    );
    let arrows = entities
        .get("remote/arrows/contact_force")
        .map_or(0, |e| e.arrows);
    assert!(arrows > 10, "contact arrows: {arrows}");
    let reflected = entities
        .get("operator/arrows/reflected_force")
        .map_or(0, |e| e.arrows);
    assert!(reflected > 10, "reflected-force arrows: {reflected}");
    assert!(
        entities
            .iter()
            .any(|(k, e)| k.starts_with("remote/environment/") && e.boxes > 0),
        "the wall"
    );
}

/// `final_tool_position` of a remote-site summary.
fn final_tool(remote: &teleop_tests::RemoteSummary) -> [f64; 3] {
    remote.final_tool_position
}

#[test]
fn the_demo_leaves_one_recording_of_both_arms_with_arrows_plots_and_the_true_tip_pose() {
    let _serial = teleop_tests::serial();
    let dir = std::env::temp_dir().join(format!("teleop-rrd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = teleop_tests::run_demo(&[
        "--scenario".to_string(),
        "config/scenarios/wall.toml".into(),
        "--rerun".into(),
        format!("save={}", dir.join("run.rrd").display()),
    ]);
    assert!(
        run.stdout.contains("rerun "),
        "the demo says how to open it:\n{}",
        run.stdout
    );
    let s = run.summary;
    let files = [dir.join("run-operator.rrd"), dir.join("run-remote.rrd")];
    let (entities, recordings) = read(&files);
    assert_eq!(recordings.len(), 1, "one recording id: {recordings:?}");
    check(&entities, 6.5, final_tool(&s.remote));
    // The queue may drop while the logger waits for CPU on a loaded machine, never much.
    let ticks = s.operator.run.ticks;
    let dropped = s.operator.viz_dropped;
    assert!(dropped * 20 < ticks, "{dropped} of {ticks} samples dropped");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn both_sites_as_processes_stream_into_one_headless_receiver() {
    let _serial = teleop_tests::serial();
    let Ok(probe) = Command::new("rerun").arg("--version").output() else {
        teleop_tests::skip("no `rerun` CLI on PATH (pip install rerun-sdk==0.36.3)");
        return;
    };
    assert!(probe.status.success());
    let repo = teleop_tests::repo();
    let dir = std::env::temp_dir().join(format!("teleop-rrd-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let port = teleop_link::transport::free_port().unwrap();
    let file = dir.join("live.rrd");
    // Its own process group, killed as one when the test ends or fails.
    let mut receiver = teleop_tests::ProcessGroup::spawn(
        Command::new("rerun")
            .args(["--port", &port.to_string(), "--bind", "127.0.0.1", "--save"])
            .arg(&file)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    )
    .unwrap();
    // The receiver is up when its port accepts.
    let t0 = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(t0.elapsed().as_secs() < 20, "rerun receiver did not start");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let url = format!("connect=rerun+http://127.0.0.1:{port}/proxy");
    let zport = teleop_link::transport::free_port().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{zport}");
    let prefix = format!("teleop/rrd-{}", std::process::id());
    let rs = dir.join("remote.json");
    let mut remote = Command::new(bin("remote-site"))
        .current_dir(&repo)
        .args([
            "run",
            "--listen",
            &endpoint,
            "--duration",
            "5",
            "--prefix",
            &prefix,
        ])
        .args(["--scenario", "config/scenarios/wall.toml", "--rerun", &url])
        .args(["--recording-id", "live-test", "--summary"])
        .arg(&rs)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let operator = Command::new(bin("operator-site"))
        .current_dir(&repo)
        .args([
            "run",
            "--connect",
            &endpoint,
            "--duration",
            "3.5",
            "--prefix",
            &prefix,
        ])
        .args(["--scenario", "config/scenarios/wall.toml", "--rerun", &url])
        .args(["--recording-id", "live-test"])
        .output()
        .unwrap();
    let remote_status = remote.wait().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(2));
    receiver.kill();
    assert!(
        operator.status.success(),
        "{}",
        String::from_utf8_lossy(&operator.stderr)
    );
    assert!(remote_status.success());
    let (entities, recordings) = read(&[file]);
    assert!(recordings.contains("live-test"), "{recordings:?}");
    // The operator ran 3.5 s of the remote's 5.
    check(&entities, 3.5, final_tool(&teleop_tests::read_summary(&rs)));
    let _ = std::fs::remove_dir_all(&dir);
}
