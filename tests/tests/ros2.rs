//! Both sites' ROS 2 topics read by an independent implementation of the
//! format: `tests/ros2/ros2_side.py` (rosbags' Jazzy messages and type
//! hashes over eclipse-zenoh, Pinocchio for the kinematics) decodes every
//! sample, and its numbers are checked here against the sites' summaries.
//! As a ROS 2 user runs it: the ROS side reaches the sites only through a
//! Zenoh router (eclipse-zenoh's, in rmw_zenohd's place), as a client of
//! it; the sites keep their own link and connect to the router too.

use teleop_tests::{args, bin, python_has, repo, skip, SiteProcess};

#[test]
fn a_ros2_side_decodes_every_topic_of_both_sites() {
    if !python_has("rosbags, zenoh, pinocchio") {
        return skip("python3 with rosbags, eclipse-zenoh and pin is needed (pip install rosbags eclipse-zenoh pin)");
    }
    assert!(bin("remote-site").exists(), "build the site programs first");
    let endpoint = teleop_tests::loopback_endpoint();
    let router_endpoint = teleop_tests::loopback_endpoint();
    let prefix = format!("teleop/ros2-{}", std::process::id());
    let _router = teleop_tests::zenoh_router(&router_endpoint);
    let remote = SiteProcess::remote(
        &endpoint,
        &prefix,
        &[
            "--duration",
            "14",
            "--ros2",
            "--connect",
            &router_endpoint,
            "--scenario",
            "config/scenarios/wall.toml",
        ],
        "ros2",
    );
    remote.wait_running();
    let listener = std::process::Command::new("python3")
        .current_dir(repo())
        .args([
            "tests/ros2/ros2_side.py",
            "listen",
            "--connect",
            &router_endpoint,
            "--mode",
            "client",
            "--seconds",
            "9",
        ])
        .args([
            "--urdf",
            "robots/slave7.urdf",
            "--urdf",
            "robots/master6.urdf",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3");
    std::thread::sleep(std::time::Duration::from_millis(800));
    let operator = SiteProcess::start(
        "operator-site",
        &args(&[
            "run",
            "--connect",
            &endpoint,
            "--connect",
            &router_endpoint,
            "--prefix",
            &prefix,
            "--scenario",
            "config/scenarios/wall.toml",
            "--ros2",
        ]),
        "ros2",
    );
    let out = listener.wait_with_output().unwrap();
    let op = operator.finish_operator();
    let rem = remote.finish_remote();
    assert!(
        out.status.success(),
        "ros2_side.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("JSON from ros2_side.py");

    // Liveliness: both nodes and each publisher, with rosbags' type hashes.
    let tokens: Vec<&str> = py["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    for node in ["teleop_remote", "teleop_operator"] {
        assert!(
            tokens
                .iter()
                .any(|t| t.ends_with(&format!("/NN/%/%/{node}"))),
            "no node token for {node}: {tokens:#?}"
        );
    }
    let topics = [
        (
            "teleop_remote",
            "/slave/joint_states",
            "sensor_msgs::msg::dds_::JointState_",
        ),
        (
            "teleop_remote",
            "/slave/tool_pose",
            "geometry_msgs::msg::dds_::PoseStamped_",
        ),
        (
            "teleop_remote",
            "/slave/wrench",
            "geometry_msgs::msg::dds_::WrenchStamped_",
        ),
        ("teleop_remote", "/tf", "tf2_msgs::msg::dds_::TFMessage_"),
        (
            "teleop_operator",
            "/master/joint_states",
            "sensor_msgs::msg::dds_::JointState_",
        ),
        (
            "teleop_operator",
            "/master/handle_pose",
            "geometry_msgs::msg::dds_::PoseStamped_",
        ),
        (
            "teleop_operator",
            "/operator/felt_wrench",
            "geometry_msgs::msg::dds_::WrenchStamped_",
        ),
        ("teleop_operator", "/tf", "tf2_msgs::msg::dds_::TFMessage_"),
    ];
    for (node, topic, dds) in topics {
        let want = format!("/MP/%/%/{node}/{}/{dds}/RIHS01_", topic.replace('/', "%"));
        assert!(
            tokens.iter().any(|t| t.contains(&want)),
            "no publisher token {want}: {tokens:#?}"
        );
    }
    // The operator ended inside the window: its tokens went with it, as `ros2 node list` would show.
    let gone: Vec<&str> = py["tokens_gone"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert!(
        gone.iter().any(|t| t.ends_with("/NN/%/%/teleop_operator")),
        "the operator's node token stayed: {gone:#?}"
    );
    assert!(
        !gone.iter().any(|t| t.contains("teleop_remote")),
        "the remote's tokens went while it ran: {gone:#?}"
    );
    assert_eq!(
        py["token_hash_errors"].as_array().unwrap().len(),
        0,
        "{}",
        py["token_hash_errors"]
    );

    // Every sample decoded with rosbags' definitions, under its type hash, with the attachment.
    for (_, topic, _) in topics {
        let t = &py["topics"][topic];
        assert!(t["count"].as_u64().unwrap_or(0) >= 300, "{topic}: {t}");
        for k in ["bad_hash", "undecodable", "bad_attachment"] {
            assert_eq!(t[k], 0, "{topic}: {k}: {t}");
        }
        if topic != "/tf" {
            assert_eq!(t["publishers"], 1, "{topic}");
            assert_eq!(
                t["sequence_increasing"], true,
                "{topic}: the attachment's sequence"
            );
        }
    }
    assert_eq!(
        py["topics"]["/tf"]["publishers"], 2,
        "one /tf publisher per site"
    );

    // Each sample's pose and /tf are the forward kinematics of its joint state (Pinocchio).
    // The joints on /tf, the links fixed to them on /tf_static (latched:
    // this listener joined after the remote published it), and the URDF
    // latched on <arm>/robot_description naming every link of the tree.
    for (arm, joints, frames, fixed) in [("slave", 7, 10, 3), ("master", 6, 7, 1)] {
        let c = &py["checks"][arm];
        assert!(c["samples"].as_u64().unwrap() >= 300, "{arm}: {c}");
        assert_eq!(c["names_match"], true, "{arm}: joint names as the URDF's");
        assert_eq!(
            py["topics"][format!("/{arm}/joint_states")]["names"]
                .as_array()
                .unwrap()
                .len(),
            joints
        );
        assert_eq!(
            c["tf_frames"], frames,
            "{arm}: every URDF link but the base"
        );
        assert_eq!(c["tf_static_frames"], fixed, "{arm}: the fixed links");
        assert_eq!(c["description_has_links"], true, "{arm}: robot_description");
        for k in ["pose_err_m", "pose_err_rad", "tf_err_m", "tf_err_rad"] {
            assert!(c[k].as_f64().unwrap() < 1e-9, "{arm}: {k} = {}", c[k]);
        }
    }

    // Values against the summaries: the forces published are the ones the sites measured.
    let contact_peak = rem.contact_peak_n;
    let contact_ros = py["contact_force_max_n"].as_f64().unwrap();
    assert!(
        contact_peak > 1.0,
        "the slave reached the wall: {contact_peak} N"
    );
    assert!(
        contact_ros <= contact_peak + 1e-9 && contact_ros >= 0.8 * contact_peak,
        "slave/wrench peaks at {contact_ros} N, the remote's summary at {contact_peak} N"
    );
    let felt_peak = op.felt_peak_n;
    let felt_ros = py["felt_force_max_n"].as_f64().unwrap();
    assert!(
        felt_ros <= felt_peak + 1e-9 && felt_ros >= 0.8 * felt_peak,
        "operator/felt_wrench peaks at {felt_ros} N, the operator's summary at {felt_peak} N"
    );
    let slave_final = rem.final_tool_position;
    let last = py["topics"]["/slave/tool_pose"]["last_position"]
        .as_array()
        .unwrap();
    let d: f64 = (0..3)
        .map(|i| (slave_final[i] - last[i].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        d < 2e-3,
        "the last tool pose published is {d} m from the summary's final one"
    );
    for r in [&rem.ros2, &op.ros2] {
        assert!(r.published >= 600, "{r:?}");
        assert_eq!(r.put_errors, 0, "{r:?}");
    }
}
