//! Shared helpers of the rigid-body tests.
#![allow(dead_code)]

use nalgebra::{DVector, Matrix6xX};
use rand::{rngs::StdRng, Rng, SeedableRng};
use teleop_core::{kinematics::forward_kinematics, pose::rotation_log, ChainSpec, Data, Model};

pub fn robots_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots")
}

pub fn slave() -> Model {
    Model::from_urdf_file(robots_dir().join("slave7.urdf"), &ChainSpec::default()).unwrap()
}

pub fn master() -> Model {
    Model::from_urdf_file(robots_dir().join("master6.urdf"), &ChainSpec::default()).unwrap()
}

/// Two-link planar arm in the x–y plane, joints about z (closed forms in `planar.rs`).
pub const PLANAR_URDF: &str = r#"<robot name="planar2">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.4 0 0"/><mass value="2.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.08"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.3 0 0"/><mass value="1.5"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.05"/></inertial>
  </link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="1.0 0 0"/><axis xyz="0 0 1"/></joint>
</robot>"#;

pub fn planar() -> Model {
    let mut m = Model::from_urdf_str(PLANAR_URDF, &ChainSpec::default(), None).unwrap();
    m.gravity = nalgebra::Vector3::new(0.0, -9.81, 0.0);
    m
}

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

pub fn random_vector(rng: &mut StdRng, n: usize, scale: f64) -> DVector<f64> {
    DVector::from_iterator(n, (0..n).map(|_| rng.random_range(-scale..=scale)))
}

/// Jacobian of the tip by central differences of forward kinematics.
pub fn tip_jacobian_fd(model: &Model, q: &DVector<f64>, h: f64) -> Matrix6xX<f64> {
    let mut data = Data::new(model);
    let n = model.nv();
    let mut out = Matrix6xX::zeros(n);
    for k in 0..n {
        let mut qp = q.clone();
        qp[k] += h;
        forward_kinematics(model, &mut data, &qp);
        let plus = data.base_from_tip;
        let mut qm = q.clone();
        qm[k] -= h;
        forward_kinematics(model, &mut data, &qm);
        let minus = data.base_from_tip;
        let dp = (plus.translation.vector - minus.translation.vector) / (2.0 * h);
        let dr = rotation_log(&(plus.rotation.matrix() * minus.rotation.matrix().transpose()))
            / (2.0 * h);
        for r in 0..3 {
            out[(r, k)] = dp[r];
            out[(r + 3, k)] = dr[r];
        }
    }
    out
}

pub fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs())),
        "{what}: {a} vs {b} (tol {tol})"
    );
}
