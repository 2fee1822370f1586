//! Comparison against an independent rigid-body implementation: Pinocchio
//! (the `pin` package on PyPI), on the shipped arms and on third-party URDFs
//! from `example-robot-data`: a Panda with its hand and fingers (fingers as
//! payload), one arm of the two-arm Baxter, a UR5, and a double pendulum with
//! continuous joints. `.ci/run` installs both packages; without them this
//! test fails and says what to install.

mod support;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use nalgebra::{DVector, Matrix3, Vector3};
use serde_json::{json, Value};
use support::*;
use teleop_core::{
    crba::crba,
    jacobian::tip_jacobian,
    rnea::{gravity_torque, rnea},
    ChainSpec, Data, Model,
};

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pinocchio_reference.py")
}

fn python(args: &[&str], stdin: Option<&str>) -> String {
    let mut child = Command::new("python3")
        .arg(script())
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 is needed for the Pinocchio comparison");
    if let Some(text) = stdin {
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    drop(child.stdin.take());
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "the Pinocchio reference failed (pip install pin example-robot-data):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn vector(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn compare(urdf: &Path, base: Option<&str>, tip: Option<&str>) {
    let mut model = Model::from_urdf_file(urdf, &ChainSpec::new(base, tip)).unwrap();
    let n = model.nv();
    let mut r = rng(42);
    let states: Vec<(DVector<f64>, DVector<f64>, DVector<f64>)> = (0..25)
        .map(|_| {
            (
                model.random_configuration(&mut r),
                random_vector(&mut r, n, 2.0),
                random_vector(&mut r, n, 4.0),
            )
        })
        .collect();
    let request = json!({
        "urdf": urdf,
        "base": model.base_link,
        "tip": model.tip_link,
        "joints": model.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
        "states": states.iter().map(|(q, qd, qdd)| json!({
            "q": q.as_slice(), "qd": qd.as_slice(), "qdd": qdd.as_slice()
        })).collect::<Vec<_>>(),
    });
    let reply: Value = serde_json::from_str(&python(&[], Some(&request.to_string()))).unwrap();
    // Gravity is −9.81 z in Pinocchio's world; our base frame may be rotated in it.
    let rot = matrix(&reply["base_rotation"]);
    let world_from_base = Matrix3::from_fn(|i, j| rot[i][j]);
    model.gravity = world_from_base.transpose() * Vector3::new(0.0, 0.0, -9.81);
    let mut data = Data::new(&model);
    let name = urdf.file_name().unwrap().to_string_lossy();
    for ((q, qd, qdd), reference) in states.iter().zip(reply["results"].as_array().unwrap()) {
        let m_ref = matrix(&reference["mass_matrix"]);
        let m = crba(&model, &mut data, q).clone();
        for i in 0..n {
            for j in 0..n {
                assert_close(m[(i, j)], m_ref[i][j], 1e-9, &format!("{name} M[{i},{j}]"));
            }
        }
        let tau = rnea(&model, &mut data, q, qd, qdd).clone();
        for (i, t) in vector(&reference["rnea"]).iter().enumerate() {
            assert_close(tau[i], *t, 1e-9, &format!("{name} rnea[{i}]"));
        }
        let g = gravity_torque(&model, &mut data, q).clone();
        for (i, t) in vector(&reference["gravity"]).iter().enumerate() {
            assert_close(g[i], *t, 1e-9, &format!("{name} g[{i}]"));
        }
        tip_jacobian(&model, &mut data, q);
        let j_ref = matrix(&reference["jacobian"]);
        for r in 0..6 {
            for c in 0..n {
                assert_close(
                    data.jacobian[(r, c)],
                    j_ref[r][c],
                    1e-9,
                    &format!("{name} J[{r},{c}]"),
                );
            }
        }
        let pose = data.base_from_tip.to_homogeneous();
        let p_ref = matrix(&reference["tip_pose"]);
        for r in 0..4 {
            for c in 0..4 {
                assert_close(
                    pose[(r, c)],
                    p_ref[r][c],
                    1e-9,
                    &format!("{name} tip[{r},{c}]"),
                );
            }
        }
    }
}

fn third_party(rel: &str) -> PathBuf {
    let dir = python(&["--robots-dir"], None);
    Path::new(dir.trim()).join(rel)
}

#[test]
fn shipped_arms_match_pinocchio() {
    compare(&robots_dir().join("slave7.urdf"), None, None);
    compare(&robots_dir().join("master6.urdf"), None, None);
}

#[test]
fn panda_with_hand_and_fingers_matches_pinocchio() {
    compare(
        &third_party("panda_description/urdf/panda.urdf"),
        None,
        Some("panda_hand"),
    );
}

#[test]
fn one_arm_of_baxter_matches_pinocchio() {
    compare(
        &third_party("baxter_description/urdf/baxter.urdf"),
        Some("right_arm_mount"),
        Some("right_gripper"),
    );
}

#[test]
fn ur5_matches_pinocchio() {
    compare(
        &third_party("ur_description/urdf/ur5_robot.urdf"),
        None,
        Some("tool0"),
    );
}

#[test]
fn continuous_joints_match_pinocchio() {
    compare(
        &third_party("double_pendulum_description/urdf/double_pendulum_continuous.urdf"),
        None,
        None,
    );
}
