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

/// A five-joint chain with every kind of joint the model handles: a general
/// origin rotation, axes −y, x and a general one, and a prismatic joint
/// along a general axis (the fast paths for coordinate axes and signed
/// permutation origins, and the general ones).
pub const MIXED_URDF: &str = r#"<robot name="mixed5">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.02 0.01 0.15" rpy="0.1 0.2 0.3"/><mass value="3.0"/>
    <inertia ixx="0.04" ixy="0.002" ixz="-0.001" iyy="0.05" iyz="0.003" izz="0.02"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0.0 0.03"/><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.0 0.05 0.1"/><mass value="1.5"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>
  <link name="l4"><inertial><origin xyz="0.03 0.0 0.05"/><mass value="1.0"/>
    <inertia ixx="0.005" ixy="0" ixz="0.0005" iyy="0.006" iyz="0" izz="0.004"/></inertial></link>
  <link name="l5"><inertial><origin xyz="0.0 0.0 0.04"/><mass value="0.5"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0.3 -0.2 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="50" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.02 0.3" rpy="1.5707963267948966 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="2"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.1" upper="0.2" effort="100" velocity="0.5"/></joint>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.1 0.2" rpy="0 1.5707963267948966 3.141592653589793"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="20" velocity="2"/></joint>
  <joint name="j5" type="continuous"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.1 0 0.05" rpy="0.4 0 0"/><axis xyz="0.48 0.6 0.64"/></joint>
</robot>"#;

pub fn mixed() -> Model {
    Model::from_urdf_str(MIXED_URDF, &ChainSpec::default(), None).unwrap()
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
