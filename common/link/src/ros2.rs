//! ROS 2's wire format over Zenoh, as `rmw_zenoh` (Jazzy and later) speaks it,
//! so that `ros2 topic echo`, rviz2, Foxglove and `ros2 bag` can read the
//! sites and a ROS 2 device driver can drive the operator site, with no ROS
//! installation and no bridge (docs/ROS2.md).
//!
//! ```text
//! data key     <domain>/<namespace…>/<topic>/<dds type name>/<type hash>
//!              0/slave/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e…
//! payload      CDR little-endian: 00 01 00 00, then the message (cdr-encoding + serde)
//! attachment   sequence number i64, source time i64 (ns since the epoch),
//!              publisher gid [u8; 16] (zenoh-ext's serialisation)
//! liveliness   @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/
//!              <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]   ('/' in a name → '%')
//! ```
//! The gid is the XXH3-128 hash of the entity's liveliness key, as
//! `rmw_zenoh`'s graph cache derives it.

use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its ROS name, DDS name and RIHS01 type hash
/// (the Jazzy definitions; checked against `rosbags` in the tests).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageType {
    /// `sensor_msgs/msg/JointState`.
    pub name: &'static str,
    /// `sensor_msgs::msg::dds_::JointState_`.
    pub dds: &'static str,
    pub hash: &'static str,
}

macro_rules! message_type {
    ($const:ident, $pkg:literal, $msg:literal, $hash:literal) => {
        pub const $const: MessageType = MessageType {
            name: concat!($pkg, "/msg/", $msg),
            dds: concat!($pkg, "::msg::dds_::", $msg, "_"),
            hash: concat!("RIHS01_", $hash),
        };
    };
}

message_type!(
    JOINT_STATE,
    "sensor_msgs",
    "JointState",
    "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
);
message_type!(
    POSE_STAMPED,
    "geometry_msgs",
    "PoseStamped",
    "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
);
message_type!(
    WRENCH_STAMPED,
    "geometry_msgs",
    "WrenchStamped",
    "8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77"
);
message_type!(
    TWIST_STAMPED,
    "geometry_msgs",
    "TwistStamped",
    "5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
);
message_type!(
    TWIST,
    "geometry_msgs",
    "Twist",
    "9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
);
message_type!(
    TF_MESSAGE,
    "tf2_msgs",
    "TFMessage",
    "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
);
message_type!(
    BOOL,
    "std_msgs",
    "Bool",
    "feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9"
);

message_type!(
    STRING,
    "std_msgs",
    "String",
    "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
);

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From seconds since the epoch.
    pub fn from_secs(t: f64) -> Self {
        let sec = t.floor();
        Self {
            sec: sec as i32,
            nanosec: (((t - sec) * 1e9) as u32).min(999_999_999),
        }
    }
    /// From nanoseconds since the epoch (exact).
    pub fn from_nanos(ns: i64) -> Self {
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
    pub fn as_secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/Vector3` (and `Point`, which has the same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Pose` (`Point` position).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    pub force: Vector3,
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    pub header: Header,
    pub wrench: Wrench,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `std_msgs/msg/String` (`robot_description`: the URDF).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// `std_msgs/msg/Bool`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Bool {
    pub data: bool,
}

impl From<&nalgebra::IsometryMatrix3<f64>> for Pose {
    fn from(p: &nalgebra::IsometryMatrix3<f64>) -> Self {
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&p.rotation);
        let t = p.translation.vector;
        Pose {
            position: Vector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        }
    }
}

impl From<&Pose> for nalgebra::IsometryMatrix3<f64> {
    fn from(p: &Pose) -> Self {
        let o = &p.orientation;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            o.w, o.x, o.y, o.z,
        ));
        nalgebra::IsometryMatrix3::from_parts(
            nalgebra::Translation3::new(p.position.x, p.position.y, p.position.z),
            q.to_rotation_matrix(),
        )
    }
}

/// CDR's encapsulation header for little-endian plain CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload was refused.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("payload of {0} bytes: shorter than the CDR header")]
    Short(usize),
    #[error("CDR encapsulation {0:02x?}: only little- or big-endian plain CDR is read")]
    Encapsulation([u8; 4]),
    #[error("CDR: {0}")]
    Cdr(#[from] cdr_encoding::Error),
    #[error("{what} `{name}`: {why}")]
    Name {
        what: &'static str,
        name: String,
        why: &'static str,
    },
}

/// The payload of a message: the encapsulation header, then the CDR body,
/// written into `out` (cleared first; its capacity is kept).
pub fn encode<T: Serialize>(msg: &T, out: &mut Vec<u8>) -> Result<(), Ros2Error> {
    out.clear();
    out.extend_from_slice(&CDR_LE);
    // Alignment counts from the body's start, so the body is written on its own.
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)?;
    out.extend_from_slice(&body);
    Ok(())
}

/// A message from a payload (either byte order).
pub fn decode<T: for<'de> Deserialize<'de>>(payload: &[u8]) -> Result<T, Ros2Error> {
    if payload.len() < 4 {
        return Err(Ros2Error::Short(payload.len()));
    }
    let header = [payload[0], payload[1], payload[2], payload[3]];
    let body = &payload[4..];
    Ok(match header[1] {
        0x01 if header[0] == 0 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)?.0,
        0x00 if header[0] == 0 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body)?.0,
        _ => return Err(Ros2Error::Encapsulation(header)),
    })
}

/// A ROS 2 name with '/' replaced by '%', as liveliness keys carry them ('%' for empty).
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// Checks a namespace or topic name the way ROS 2 wants it: `[A-Za-z0-9_/]`,
/// no `//`, not starting with a digit after a `/`.
pub fn validate_name(what: &'static str, name: &str) -> Result<(), Ros2Error> {
    let bad = |why| {
        Err(Ros2Error::Name {
            what,
            name: name.into(),
            why,
        })
    };
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
    {
        return bad("only letters, digits, '_' and '/' are allowed");
    }
    if name.contains("//") {
        return bad("no empty parts ('//')");
    }
    if name
        .split('/')
        .any(|p| p.starts_with(|c: char| c.is_ascii_digit()))
    {
        return bad("a part may not start with a digit");
    }
    Ok(())
}

/// The fully qualified topic name `/<namespace>/<topic>`.
pub fn qualified(namespace: &str, topic: &str) -> String {
    let ns = namespace.trim_matches('/');
    let topic = topic.trim_matches('/');
    if ns.is_empty() {
        format!("/{topic}")
    } else {
        format!("/{ns}/{topic}")
    }
}

/// The data key of a topic: `<domain>/<topic without its leading '/'>/<dds type>/<hash>`.
pub fn topic_key(domain: u32, qualified_topic: &str, ty: &MessageType) -> String {
    format!(
        "{domain}/{}/{}/{}",
        qualified_topic.trim_matches('/'),
        ty.dds,
        ty.hash
    )
}

/// Whether an entity publishes or subscribes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Publisher,
    Subscriber,
}

/// rmw_zenoh's own default depth (`RMW_ZENOH_DEFAULT_HISTORY_DEPTH`,
/// `src/detail/qos.cpp` in Jazzy 0.2.10, Kilted and Rolling): what an empty
/// depth field in a token means.
pub const RMW_ZENOH_DEFAULT_DEPTH: usize = 42;

/// A topic's durability: volatile (a stream), or transient local (latched:
/// the publisher keeps its last `depth` samples for subscribers that join
/// later, in Zenoh's advanced publisher cache, as rmw_zenoh does).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    TransientLocal,
}

/// An endpoint's QoS as its token declares it: reliable, keep last `depth`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub durability: Durability,
    pub depth: usize,
}

impl Qos {
    /// ROS 2's usual stream QoS: volatile, depth 10.
    pub const STREAM: Qos = Qos {
        durability: Durability::Volatile,
        depth: 10,
    };
    /// A latched topic (`/tf_static`, `robot_description`, a latched
    /// dead-man): transient local, depth 1.
    pub const LATCHED: Qos = Qos {
        durability: Durability::TransientLocal,
        depth: 1,
    };
}

/// The QoS in the liveliness key's form (`qos_to_keyexpr`,
/// `src/detail/liveliness_utils.cpp`): reliable, `durability`, keep last
/// with `depth`, default deadline, lifespan and liveliness. Each field equal
/// to rmw_zenoh's default (reliable, volatile, keep last 42) is left empty,
/// as rmw_zenoh writes it; transient local is rmw's enum value 1. Its
/// default depth is 42, so ROS 2's usual depth 10 is written
/// (`::,10:,:,:,,`). An empty depth would claim 42, and a strict reader
/// (hiroz) refuses a token whose depth it cannot read.
pub fn qos_key(qos: Qos) -> String {
    let depth = if qos.depth == RMW_ZENOH_DEFAULT_DEPTH {
        String::new()
    } else {
        qos.depth.to_string()
    };
    // RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL = 1 (rmw/types.h).
    let durability = match qos.durability {
        Durability::Volatile => "",
        Durability::TransientLocal => "1",
    };
    format!(":{durability}:,{depth}:,:,:,,")
}

/// A node and its endpoints' liveliness keys (`@ros2_lv/…`).
#[derive(Clone, Debug)]
pub struct Node {
    pub domain: u32,
    /// The Zenoh session's id.
    pub zid: String,
    /// `/` or `/cell1`.
    pub namespace: String,
    pub name: String,
}

impl Node {
    fn prefix(&self, entity: u32, kind: &str) -> String {
        let ns = if self.namespace.trim_matches('/').is_empty() {
            "%".to_string()
        } else {
            mangle(&format!("/{}", self.namespace.trim_matches('/')))
        };
        format!(
            "@ros2_lv/{}/{}/0/{entity}/{kind}/%/{ns}/{}",
            self.domain,
            self.zid,
            mangle(&self.name)
        )
    }

    /// The node's own token (entity id 0).
    pub fn node_token(&self) -> String {
        self.prefix(0, "NN")
    }

    /// A publisher's or subscriber's token with ROS 2's stream QoS;
    /// `entity` ≥ 1, unique in the node.
    pub fn endpoint_token(&self, entity: u32, role: Role, topic: &str, ty: &MessageType) -> String {
        self.endpoint_token_with(entity, role, topic, ty, Qos::STREAM)
    }

    /// An endpoint's token with `qos`.
    pub fn endpoint_token_with(
        &self,
        entity: u32,
        role: Role,
        topic: &str,
        ty: &MessageType,
        qos: Qos,
    ) -> String {
        let kind = match role {
            Role::Publisher => "MP",
            Role::Subscriber => "MS",
        };
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity, kind),
            mangle(topic),
            ty.dds,
            ty.hash,
            qos_key(qos)
        )
    }
}

/// The gid `rmw_zenoh` gives an entity: XXH3-128 of its liveliness key, low then high half.
pub fn gid(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut out = [0u8; 16];
    out[..8].copy_from_slice(&(h as u64).to_le_bytes());
    out[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    out
}

/// What `rmw_zenoh` attaches to each sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence: i64,
    /// Nanoseconds since the epoch at publication.
    pub source_time_ns: i64,
    pub gid: [u8; 16],
}

#[cfg(feature = "zenoh")]
impl Attachment {
    /// Serialised as `rmw_zenoh` does (zenoh-ext: i64, i64, then the 16 bytes).
    pub fn to_bytes(&self) -> zenoh::bytes::ZBytes {
        let mut s = zenoh_ext::ZSerializer::new();
        s.serialize(self.sequence);
        s.serialize(self.source_time_ns);
        s.serialize(self.gid);
        s.finish()
    }

    pub fn from_bytes(b: &zenoh::bytes::ZBytes) -> Option<Self> {
        let mut d = zenoh_ext::ZDeserializer::new(b);
        let sequence = d.deserialize::<i64>().ok()?;
        let source_time_ns = d.deserialize::<i64>().ok()?;
        let gid = d.deserialize::<[u8; 16]>().ok()?;
        d.done().then_some(Self {
            sequence,
            source_time_ns,
            gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_tokens_have_rmw_zenohs_shape() {
        let topic = qualified("", "slave/joint_states");
        assert_eq!(topic, "/slave/joint_states");
        assert_eq!(
            topic_key(0, &topic, &JOINT_STATE),
            "0/slave/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
        );
        assert_eq!(
            topic_key(3, &qualified("/cell1/", "tf"), &TF_MESSAGE)
                .split('/')
                .take(3)
                .collect::<Vec<_>>(),
            ["3", "cell1", "tf"]
        );
        let node = Node {
            domain: 0,
            zid: "abc".into(),
            namespace: "".into(),
            name: "teleop_remote".into(),
        };
        assert_eq!(node.node_token(), "@ros2_lv/0/abc/0/0/NN/%/%/teleop_remote");
        assert_eq!(
            node.endpoint_token(3, Role::Publisher, &topic, &BOOL),
            "@ros2_lv/0/abc/0/3/MP/%/%/teleop_remote/%slave%joint_states/std_msgs::msg::dds_::Bool_/RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9/::,10:,:,:,,"
        );
        // As rmw_zenoh's qos_to_keyexpr writes them: only rmw_zenoh's own
        // defaults (depth 42) empty.
        let q = |durability, depth| qos_key(Qos { durability, depth });
        assert_eq!(q(Durability::Volatile, 10), "::,10:,:,:,,");
        assert_eq!(q(Durability::Volatile, 1), "::,1:,:,:,,");
        assert_eq!(
            q(Durability::Volatile, RMW_ZENOH_DEFAULT_DEPTH),
            "::,:,:,:,,"
        );
        // Transient local, depth 1: durability 1, the depth written.
        assert_eq!(q(Durability::TransientLocal, 1), ":1:,1:,:,:,,");
        assert_eq!(qos_key(Qos::LATCHED), ":1:,1:,:,:,,");
        let ns = Node {
            namespace: "/cell1".into(),
            ..node
        };
        assert!(ns.node_token().ends_with("/NN/%/%cell1/teleop_remote"));
    }

    /// Tokens a running rmw_zenoh declared (captured on domain 87: a
    /// static_transform_publisher's transient-local /tf_static publisher,
    /// and a talker's node), made byte for byte from their parts.
    #[test]
    fn tokens_are_the_ones_rmw_zenoh_declares() {
        let tf = Node {
            domain: 87,
            zid: "35014fbe89d585c32f08f47d73e62323".into(),
            namespace: "".into(),
            name: "static_transform_publisher_QjRTOJWJVsBx8onc".into(),
        };
        assert_eq!(
            tf.endpoint_token_with(11, Role::Publisher, "/tf_static", &TF_MESSAGE, Qos::LATCHED),
            "@ros2_lv/87/35014fbe89d585c32f08f47d73e62323/0/11/MP/%/%/static_transform_publisher_QjRTOJWJVsBx8onc/%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/:1:,1:,:,:,,"
        );
        let talker = Node {
            domain: 87,
            zid: "78cf7f7f723020cd89f943acf3eb2710".into(),
            namespace: "/".into(),
            name: "talker".into(),
        };
        assert_eq!(
            talker.node_token(),
            "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/0/NN/%/%/talker"
        );
    }

    #[test]
    fn a_message_survives_the_round_trip_and_has_the_cdr_header() {
        let msg = JointState {
            header: Header {
                stamp: Time { sec: 5, nanosec: 7 },
                frame_id: "base".into(),
            },
            name: vec!["j1".into(), "j2".into()],
            position: vec![0.5, -1.0],
            velocity: vec![0.1, 0.2],
            effort: vec![],
        };
        let mut out = Vec::new();
        encode(&msg, &mut out).unwrap();
        assert_eq!(out[..4], CDR_LE);
        // stamp (8), frame_id: length 5 ("base\0"), then padding to 4.
        assert_eq!(out[4..12], [5, 0, 0, 0, 7, 0, 0, 0]);
        assert_eq!(out[12..16], [5, 0, 0, 0]);
        assert_eq!(&out[16..21], b"base\0");
        assert_eq!(decode::<JointState>(&out).unwrap(), msg);
        assert!(matches!(
            decode::<JointState>(&out[..2]),
            Err(Ros2Error::Short(2))
        ));
        assert!(decode::<JointState>(&out[..30]).is_err());
    }

    #[test]
    fn names_are_checked() {
        assert!(validate_name("namespace", "/cell_1/a").is_ok());
        assert!(validate_name("namespace", "cell-1").is_err());
        assert!(validate_name("namespace", "a//b").is_err());
        assert!(validate_name("namespace", "/1cell").is_err());
    }

    #[test]
    fn the_gid_is_the_tokens_xxh3_128() {
        let g = gid("@ros2_lv/0/abc/0/0/NN/%/%/n");
        assert_ne!(g, [0; 16]);
        assert_eq!(g, gid("@ros2_lv/0/abc/0/0/NN/%/%/n"));
        assert_ne!(g, gid("@ros2_lv/0/abc/0/0/NN/%/%/m"));
    }
}
