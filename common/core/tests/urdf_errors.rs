//! One test per class of bad URDF: a clear error, never a panic.

use teleop_core::{ChainSpec, Model, ModelError};

fn arm(joint2: &str, link2_inertial: &str) -> String {
    format!(
        r#"<robot name="t">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l2">{link2_inertial}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="10"/></joint>
  {joint2}
</robot>"#
    )
}

const GOOD_INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

fn joint2(kind: &str, axis: &str, extra: &str) -> String {
    format!(
        r#"<joint name="j2" type="{kind}"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5"/>
    <axis xyz="{axis}"/><limit lower="-1" upper="1" velocity="1" effort="10"/>{extra}</joint>"#
    )
}

fn build(text: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
    Model::from_urdf_str(text, spec, None)
}

#[test]
fn good_arm_builds() {
    let m = build(
        &arm(&joint2("revolute", "0 1 0", ""), GOOD_INERTIAL),
        &ChainSpec::default(),
    )
    .unwrap();
    assert_eq!(m.nv(), 2);
}

#[test]
fn unreadable_file_names_the_path() {
    let err = Model::from_urdf_file("/nonexistent/robot.urdf", &ChainSpec::default()).unwrap_err();
    assert!(matches!(err, ModelError::Io { .. }));
    assert!(err.to_string().contains("/nonexistent/robot.urdf"));
}

#[test]
fn invalid_xml_is_a_parse_error() {
    for text in [
        "",
        "<robot",
        "<robot name=\"x\"><link name=\"a\"></robot>",
        "not xml at all",
        "<robot name=\"x\"><joint/></robot>",
    ] {
        let err = build(text, &ChainSpec::default()).unwrap_err();
        assert!(
            matches!(err, ModelError::Parse { .. } | ModelError::NoLinks),
            "{text:?}: {err}"
        );
    }
}

#[test]
fn unknown_base_or_tip_lists_links() {
    let text = arm(&joint2("revolute", "0 1 0", ""), GOOD_INERTIAL);
    for spec in [
        ChainSpec::new(Some("nope"), None),
        ChainSpec::new(None, Some("nope")),
    ] {
        let err = build(&text, &spec).unwrap_err();
        match &err {
            ModelError::UnknownLink { available, .. } => {
                assert_eq!(available, &["base", "l1", "l2"]);
            }
            other => panic!("{other}"),
        }
        assert!(err.to_string().contains("`l2`"));
    }
}

#[test]
fn no_path_from_base_to_tip() {
    let text = arm(&joint2("revolute", "0 1 0", ""), GOOD_INERTIAL);
    let err = build(&text, &ChainSpec::new(Some("l2"), Some("l1"))).unwrap_err();
    assert!(matches!(err, ModelError::NoPath { .. }), "{err}");
}

#[test]
fn ambiguous_tip_lists_candidates() {
    let text = r#"<robot name="t"><link name="base"/>
      <link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
      <link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
      <joint name="ja" type="continuous"><parent link="base"/><child link="a"/></joint>
      <joint name="jb" type="continuous"><parent link="base"/><child link="b"/></joint></robot>"#;
    match build(text, &ChainSpec::default()).unwrap_err() {
        ModelError::AmbiguousTip { candidates, .. } => assert_eq!(candidates, ["a", "b"]),
        other => panic!("{other}"),
    }
    assert_eq!(
        build(text, &ChainSpec::new(None, Some("b"))).unwrap().nv(),
        1
    );
}

#[test]
fn floating_or_planar_joint_on_the_chain() {
    for kind in ["floating", "planar"] {
        let err = build(
            &arm(&joint2(kind, "0 1 0", ""), GOOD_INERTIAL),
            &ChainSpec::default(),
        )
        .unwrap_err();
        assert!(
            matches!(err, ModelError::UnsupportedJoint { .. }),
            "{kind}: {err}"
        );
        assert!(err.to_string().contains(kind));
    }
}

#[test]
fn non_finite_numbers_are_refused() {
    let cases = [
        arm(&joint2("revolute", "0 NaN 0", ""), GOOD_INERTIAL),
        arm(
            &joint2("revolute", "0 1 0", "").replace("0 0 0.5", "0 inf 0.5"),
            GOOD_INERTIAL,
        ),
        arm(
            &joint2("revolute", "0 1 0", ""),
            &GOOD_INERTIAL.replace("value=\"1\"", "value=\"nan\""),
        ),
        arm(
            &joint2("revolute", "0 1 0", ""),
            &GOOD_INERTIAL.replace("iyy=\"0.01\"", "iyy=\"inf\""),
        ),
    ];
    for text in cases {
        let err = build(&text, &ChainSpec::default()).unwrap_err();
        assert!(matches!(err, ModelError::NonFinite { .. }), "{err}");
    }
}

#[test]
fn zero_axis_is_refused() {
    let err = build(
        &arm(&joint2("revolute", "0 0 0", ""), GOOD_INERTIAL),
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::ZeroAxis { .. }), "{err}");
}

#[test]
fn massless_moving_body_is_refused() {
    let err = build(
        &arm(&joint2("revolute", "0 1 0", ""), ""),
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::BadMass { .. }), "{err}");
    assert!(err.to_string().contains("l2"));
}

#[test]
fn negative_mass_is_refused() {
    let bad = GOOD_INERTIAL.replace("value=\"1\"", "value=\"-2\"");
    let err = build(
        &arm(&joint2("revolute", "0 1 0", ""), &bad),
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::BadMass { .. }), "{err}");
}

#[test]
fn non_positive_definite_inertia_is_refused() {
    let bad = GOOD_INERTIAL.replace("izz=\"0.01\"", "izz=\"-0.01\"");
    let err = build(
        &arm(&joint2("revolute", "0 1 0", ""), &bad),
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::BadInertia { .. }), "{err}");
    // A point mass (zero inertia) as the only content of a moving body is not positive definite.
    let point = GOOD_INERTIAL.replace("0.01", "0");
    let err = build(
        &arm(&joint2("revolute", "0 1 0", ""), &point),
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::BadInertia { .. }), "{err}");
}

#[test]
fn triangle_inequality_is_enforced() {
    let bad = GOOD_INERTIAL.replace("izz=\"0.01\"", "izz=\"0.05\"");
    let err = build(
        &arm(&joint2("revolute", "0 1 0", ""), &bad),
        &ChainSpec::default(),
    )
    .unwrap_err();
    match err {
        ModelError::BadInertia { problem, .. } => assert!(problem.contains("triangle")),
        other => panic!("{other}"),
    }
}

#[test]
fn inconsistent_limits_are_refused() {
    let j = joint2("revolute", "0 1 0", "")
        .replace("lower=\"-1\" upper=\"1\"", "lower=\"1\" upper=\"-1\"");
    let err = build(&arm(&j, GOOD_INERTIAL), &ChainSpec::default()).unwrap_err();
    assert!(matches!(err, ModelError::BadLimits { .. }), "{err}");
}

#[test]
fn dangling_joint_and_duplicate_names() {
    let dangling = arm(
        &joint2("revolute", "0 1 0", "").replace("<child link=\"l2\"/>", "<child link=\"ghost\"/>"),
        GOOD_INERTIAL,
    );
    assert!(matches!(
        build(&dangling, &ChainSpec::default()).unwrap_err(),
        ModelError::DanglingJoint { .. }
    ));
    let dup =
        arm(&joint2("revolute", "0 1 0", ""), GOOD_INERTIAL).replace("name=\"l2\"", "name=\"l1\"");
    let err = build(&dup, &ChainSpec::default()).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::DuplicateName { .. } | ModelError::NotATree { .. }
        ),
        "{err}"
    );
}

#[test]
fn unresolved_package_mesh_is_a_warning_not_an_error() {
    let with_mesh = GOOD_INERTIAL.to_string()
        + r#"<visual><geometry><mesh filename="package://missing_pkg/meshes/l2.stl"/></geometry></visual>"#;
    let m = build(
        &arm(&joint2("revolute", "0 1 0", ""), &with_mesh),
        &ChainSpec::default(),
    )
    .unwrap();
    assert!(
        m.warnings
            .iter()
            .any(|w| w.contains("missing_pkg") && w.contains("ROS_PACKAGE_PATH")),
        "{:?}",
        m.warnings
    );
}

#[test]
fn off_chain_bodies_become_payload_and_base_attachments_are_ignored() {
    // l1 carries a finger on a prismatic joint (locked at 0); a sensor hangs off the base.
    let text = arm(&joint2("revolute", "0 1 0", ""), GOOD_INERTIAL).replace(
        "</robot>",
        r#"<link name="finger"><inertial><origin xyz="0.1 0 0"/><mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <joint name="jf" type="prismatic"><parent link="l1"/><child link="finger"/><origin xyz="0 0.2 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.04" velocity="1" effort="10"/></joint>
  <link name="camera"><inertial><mass value="3"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="jc" type="fixed"><parent link="base"/><child link="camera"/></joint>
</robot>"#,
    );
    let m = build(&text, &ChainSpec::new(None, Some("l2"))).unwrap();
    assert_eq!(m.nv(), 2);
    assert!((m.bodies[0].inertia.mass - 1.5).abs() < 1e-12);
    assert!(
        (m.moving_mass() - 2.5).abs() < 1e-12,
        "the camera on the base is not moving mass"
    );
    let com = m.bodies[0].inertia.com();
    assert!((com - nalgebra::Vector3::new(0.1 * 0.5 / 1.5, 0.2 * 0.5 / 1.5, 0.0)).norm() < 1e-12);
    assert_eq!(m.payloads[0].locked_joints, ["jf"]);
}
