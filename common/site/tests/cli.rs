//! The `teleop-model` command line: inspect, eval (against the library) and bench.

#[path = "../../core/tests/support/mod.rs"]
mod support;

use std::io::Write;
use std::process::{Command, Stdio};

use support::*;
use teleop_core::{crba::crba, Data};

fn teleop_model(args: &[&str], stdin: &str) -> (bool, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_teleop-model"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn inspect_lists_the_chain() {
    let urdf = robots_dir().join("slave7.urdf");
    let (ok, out, _) = teleop_model(&["inspect", urdf.to_str().unwrap()], "");
    assert!(ok);
    assert!(out.contains("slave_joint4") && out.contains("slave_elbow"));
    assert!(out.contains("7 joints"));
    assert!(out.contains("tip pose at q = 0"));
}

#[test]
fn eval_matches_the_library_and_survives_bad_lines() {
    let urdf = robots_dir().join("slave7.urdf");
    let input = "{\"q\":[0.1,0.2,0.3,-1.5,0.4,1.5,0.6],\"qd\":[1,0,0,0,0,0,0]}\n{\"q\":[1]}\n{\"q\":[0,0,0,0,0,0,0],\"bogus\":1}\n{\"q\":[0.1,0.2,0.3,-1.5,0.4,1.5,0.6]}\n";
    let (ok, out, _) = teleop_model(&["eval", urdf.to_str().unwrap()], input);
    assert!(ok);
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    assert_eq!(lines[1]["line"], 2);
    assert!(lines[1]["error"].as_str().unwrap().contains("7 joints"));
    assert!(lines[2]["error"].as_str().unwrap().contains("bogus"));
    let model = slave();
    let mut data = Data::new(&model);
    let q = nalgebra::DVector::from_vec(vec![0.1, 0.2, 0.3, -1.5, 0.4, 1.5, 0.6]);
    let m = crba(&model, &mut data, &q).clone();
    for r in 0..7 {
        for c in 0..7 {
            let v = lines[3]["mass_matrix"][r][c].as_f64().unwrap();
            assert!((v - m[(r, c)]).abs() < 1e-12);
        }
    }
    assert_eq!(lines[0]["jacobian"].as_array().unwrap().len(), 6);
    assert_eq!(lines[0]["tip_pose"][3][3], 1.0);
    assert!(lines[0]["coriolis"][1].as_f64().unwrap().abs() > 0.0);
}

#[test]
fn bench_prints_every_field() {
    let urdf = robots_dir().join("master6.urdf");
    let (ok, out, _) = teleop_model(&["bench", urdf.to_str().unwrap(), "--seconds", "0.6"], "");
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["nv"], 6);
    for k in [
        "rnea_ns",
        "crba_ns",
        "aba_ns",
        "fk_ns",
        "jacobian_ns",
        "opspace_ns",
    ] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k}");
    }
}

#[test]
fn bad_urdf_is_a_clear_error() {
    let (ok, _, err) = teleop_model(&["inspect", "/nonexistent.urdf"], "");
    assert!(!ok);
    assert!(err.contains("/nonexistent.urdf"), "{err}");
}
