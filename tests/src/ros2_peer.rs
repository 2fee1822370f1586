//! A ROS 2 peer for the process tests, written against rmw_zenoh's format
//! with the project's own writer (`teleop_site::ros2::TopicWriter`): a
//! Cartesian device's driver (pose, twist, the dead-man) and a Twist stream.
//! It is what a driver sends, not an independent implementation of it (the
//! Python peer and the hiroz peer are those).

use teleop_link::ros2 as wire;
use teleop_site::ros2::TopicWriter;
use zenoh::Wait;

/// A Zenoh peer connected to `endpoints` (no listener, no scouting), with
/// `tls` (`transport/link/tls/…` JSON5 values) when the link is secured.
pub fn session(endpoints: &[&str], tls: &[(&str, String)]) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""peer""#).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("listen/endpoints", "[]").unwrap();
    c.insert_json5(
        "connect/endpoints",
        &serde_json::to_string(endpoints).unwrap(),
    )
    .unwrap();
    for (k, v) in tls {
        c.insert_json5(&format!("transport/link/tls/{k}"), v)
            .unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

/// Mutual-TLS client settings for [`session`]: the CA and `who`'s certificate.
pub fn tls(
    ca: &std::path::Path,
    cert: &std::path::Path,
    key: &std::path::Path,
) -> Vec<(&'static str, String)> {
    let q = |p: &std::path::Path| format!("{:?}", p.display().to_string());
    vec![
        ("root_ca_certificate", q(ca)),
        ("enable_mtls", "true".into()),
        ("connect_certificate", q(cert)),
        ("connect_private_key", q(key)),
    ]
}

/// System time (s since the epoch), as ROS stamps are.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// A haptic device's driver on `device/*` in domain 0 (gid `[gid; 16]`).
#[derive(Debug)]
pub struct DeviceDriver {
    pose: TopicWriter,
    twist: TopicWriter,
    enable: TopicWriter,
}

impl DeviceDriver {
    pub fn new(session: &zenoh::Session, gid: u8) -> Self {
        let writer = |topic: &str, ty: &wire::MessageType| {
            let key = wire::topic_key(0, &format!("/device/{topic}"), ty);
            TopicWriter::new(session.declare_publisher(key).wait().unwrap(), [gid; 16])
        };
        Self {
            pose: writer("pose", &wire::POSE_STAMPED),
            twist: writer("twist", &wire::TWIST_STAMPED),
            enable: writer("enable", &wire::BOOL),
        }
    }

    /// The handle at `p` (m, device frame) stamped `stamp` in `frame`, at rest.
    pub fn handle(&mut self, p: [f64; 3], stamp: f64, frame: &str) {
        let header = wire::Header {
            stamp: wire::Time::from_secs(stamp),
            frame_id: frame.into(),
        };
        let mut m = wire::PoseStamped {
            header: header.clone(),
            ..Default::default()
        };
        (m.pose.position.x, m.pose.position.y, m.pose.position.z) = (p[0], p[1], p[2]);
        m.pose.orientation.w = 1.0;
        self.pose.write(&m);
        self.twist.write(&wire::TwistStamped {
            header,
            ..Default::default()
        });
    }

    pub fn enable(&mut self, on: bool) {
        self.enable.write(&wire::Bool { data: on });
    }
}

/// A `geometry_msgs/msg/Twist` stream on `/cmd_vel` in domain 0.
#[derive(Debug)]
pub struct TwistStream(TopicWriter);

impl TwistStream {
    pub fn new(session: &zenoh::Session) -> Self {
        let key = wire::topic_key(0, "/cmd_vel", &wire::TWIST);
        Self(TopicWriter::new(
            session.declare_publisher(key).wait().unwrap(),
            [3; 16],
        ))
    }

    pub fn send(&mut self, linear: [f64; 3]) {
        let mut t = wire::Twist::default();
        (t.linear.x, t.linear.y, t.linear.z) = (linear[0], linear[1], linear[2]);
        self.0.write(&t);
    }
}
