//! The site's latched ROS 2 topics (`/tf_static`, `<arm>/robot_description`):
//! transient local, depth 1, as rmw_zenoh publishes them.

use serde::Serialize;
use teleop_link::ros2::{self as wire, MessageType, Node, Role};
use zenoh::Wait;

use super::publisher::{body_link, declare_token, now_ns, Ros2Topics};
use super::Ros2Settings;

/// A latched topic: its one sample kept in the publisher's cache for
/// subscribers that join later.
pub(super) struct Latched {
    pub(super) topic: String,
    _publisher: zenoh_ext::AdvancedPublisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// How long a latched publisher's sample-miss heartbeat waits
/// (rmw_zenoh's `SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD`, 500 ms, for a
/// reliable transient-local publisher: `src/detail/rmw_publisher_data.cpp`).
const LATCHED_HEARTBEAT: std::time::Duration = std::time::Duration::from_millis(500);

/// Declares a latched (transient local, depth 1) publisher as rmw_zenoh
/// does, Zenoh's advanced publisher with a one-sample cache, publisher
/// detection and sporadic sample-miss heartbeats, and its token, and
/// puts `msg` once: a subscriber with history (`ros2 topic echo
/// --qos-durability transient_local`, a late tf listener) gets it
/// whenever it joins.
pub(super) fn publish_latched<T: Serialize>(
    session: &zenoh::Session,
    s: &Ros2Settings,
    node: &Node,
    entity: u32,
    topic: &str,
    ty: &MessageType,
    msg: &T,
) -> anyhow::Result<Latched> {
    use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};
    let topic = wire::qualified(&s.namespace, topic);
    let key = wire::topic_key(s.domain, &topic, ty);
    let publisher = session
        .declare_publisher(key.clone())
        .advanced()
        .cache(CacheConfig::default().max_samples(wire::Qos::LATCHED.depth))
        .publisher_detection()
        .sample_miss_detection(MissDetectionConfig::default().sporadic_heartbeat(LATCHED_HEARTBEAT))
        .wait()
        .map_err(|e| anyhow::anyhow!("ROS 2 latched publisher `{key}`: {e}"))?;
    let lv = node.endpoint_token_with(entity, Role::Publisher, &topic, ty, wire::Qos::LATCHED);
    let attachment = wire::Attachment {
        sequence: 1,
        source_time_ns: now_ns(),
        gid: wire::gid(&lv),
    };
    let mut buf = Vec::new();
    wire::encode(msg, &mut buf).map_err(|e| anyhow::anyhow!("encoding `{topic}`: {e}"))?;
    publisher
        .put(buf)
        .attachment(attachment.to_bytes())
        .wait()
        .map_err(|e| anyhow::anyhow!("publishing `{key}`: {e}"))?;
    Ok(Latched {
        topic,
        _publisher: publisher,
        _token: declare_token(session, lv)?,
    })
}

/// `/tf_static`: every link that is not a body's own, from the link of
/// the body carrying it (the base's for links fixed to it), as
/// robot_state_publisher sends fixed joints.
pub(super) fn static_transforms(t: &Ros2Topics) -> Vec<wire::TransformStamped> {
    let m = &t.model;
    let stamp = wire::Time::from_nanos(now_ns());
    m.frames
        .iter()
        .filter(|f| f.name != m.base_link && !m.joints.iter().any(|j| j.child_link == f.name))
        .map(|f| {
            let p: wire::Pose = (&f.body_from_frame).into();
            wire::TransformStamped {
                header: wire::Header {
                    stamp,
                    frame_id: format!("{}/{}", t.arm, body_link(m, f.body)),
                },
                child_frame_id: format!("{}/{}", t.arm, f.name),
                transform: wire::Transform {
                    translation: p.position,
                    rotation: p.orientation,
                },
            }
        })
        .collect()
}
