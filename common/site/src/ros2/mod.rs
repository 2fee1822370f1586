//! ROS 2 topics from a site (`--ros2 [DOMAIN]`, the `[ros2]` section), in
//! `rmw_zenoh`'s format on the site's own Zenoh session (teleop_link::ros2).
//!
//! ```text
//! control thread ──Ros2::offer (try_send, fixed-size sample)──▶ bounded queue
//!     ──▶ ros2-<site> thread: CDR encode, put with rmw_zenoh's attachment
//!         <arm>/joint_states  <arm>/<pose topic>  <wrench topic>  /tf
//! ```
//! The tick hands over a copy of what it computed at `[ros2] rate_hz` and
//! never waits: a full queue drops the sample and counts it. The thread
//! declares the node's and each publisher's liveliness tokens, so `ros2 node
//! list` and `ros2 topic list` see the site.

use serde::{Deserialize, Serialize};

/// The `[ros2]` section of both sites' configuration files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Settings {
    /// Publish the site's topics [false; `--ros2` turns it on].
    pub enabled: bool,
    /// ROS 2 domain id, 0–232 [0; `--ros2 DOMAIN` sets it].
    pub domain: u32,
    /// Namespace of the node and its topics, e.g. `/cell1` [empty: the root].
    pub namespace: String,
    /// Publication rate (Hz), (0, 1000] [100].
    pub rate_hz: f64,
}

impl Default for Ros2Settings {
    fn default() -> Self {
        Self {
            enabled: false,
            domain: 0,
            namespace: String::new(),
            rate_hz: 100.0,
        }
    }
}

impl Ros2Settings {
    /// Checks the ranges; the error names the field (under `section`), its value and what is allowed.
    pub fn validate(&self, section: &str) -> Result<(), teleop_core::Invalid> {
        let field = |f: &str| format!("{section}.{f}");
        if self.domain > 232 {
            return Err(teleop_core::Invalid::new(
                field("domain"),
                self.domain,
                "must be in 0–232",
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(teleop_core::Invalid::new(
                field("rate_hz"),
                self.rate_hz,
                "must be in (0, 1000] Hz",
            ));
        }
        teleop_link::ros2::validate_name("namespace", &self.namespace).map_err(|e| {
            teleop_core::Invalid::new(
                field("namespace"),
                format!("{:?}", self.namespace),
                format!("a ROS 2 namespace: {e}"),
            )
        })?;
        Ok(())
    }
}

impl Ros2Settings {
    /// For the access-control policy (`--peer-identity`): anyone who got in
    /// may watch the site's ROS 2 topics and its nodes' liveliness tokens
    /// (with `[security] observers`), as they may the prefix.
    pub fn watch_grant(&self) -> teleop_link::security::Grant {
        teleop_link::security::Grant {
            name: "ros2".into(),
            identity: None,
            keys: vec![
                format!("{}/**", self.domain),
                // Transient-local topics' caches and detection
                // (`<topic key>/@adv/…`: a verbatim chunk, which `**` does
                // not match).
                format!("{}/**/@adv/**", self.domain),
                format!("@ros2_lv/{}/**", self.domain),
            ],
        }
    }

    /// For the access-control policy: `identity` (a device's driver) may
    /// publish and subscribe on `topics` under the namespace, and declare
    /// its liveliness tokens; nothing else outside the prefix.
    pub fn input_grant(&self, identity: &str, topics: &[&str]) -> teleop_link::security::Grant {
        let mut keys: Vec<String> = topics
            .iter()
            .flat_map(|t| {
                let q = teleop_link::ros2::qualified(&self.namespace, t);
                let key = format!("{}/{}", self.domain, q.trim_matches('/'));
                // The topic, and its advanced publisher's and subscriber's
                // keys (a latched topic's cache, `…/@adv/…`).
                [format!("{key}/**"), format!("{key}/**/@adv/**")]
            })
            .collect();
        keys.push(format!("@ros2_lv/{}/**", self.domain));
        teleop_link::security::Grant {
            name: "device".into(),
            identity: Some(identity.into()),
            keys,
        }
    }
}

/// `--ros2 [DOMAIN]`: publish the site's ROS 2 topics (domain from the
/// config's `[ros2] domain`, 0 by default).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct Ros2Args {
    /// Publish ROS 2 topics in rmw_zenoh's format (Jazzy and later) on this site's
    /// Zenoh session, in DOMAIN [the config's `ros2.domain`, 0]; docs/ROS2.md.
    #[arg(long, value_name = "DOMAIN", num_args = 0..=1, default_missing_value = "-1",
          allow_negative_numbers = true, help_heading = "ROS 2")]
    pub ros2: Option<i64>,
}

impl Ros2Args {
    /// The settings with the flag laid over them.
    pub fn over(&self, mut s: Ros2Settings) -> anyhow::Result<Ros2Settings> {
        match self.ros2 {
            None => {}
            Some(-1) => s.enabled = true,
            Some(d) if (0..=232).contains(&d) => {
                s.enabled = true;
                s.domain = d as u32;
            }
            Some(d) => anyhow::bail!("--ros2 {d}: the domain id must be in 0–232"),
        }
        Ok(s)
    }
}

#[cfg(feature = "zenoh")]
pub use publisher::*;

#[cfg(feature = "zenoh")]
mod latched;

#[cfg(feature = "zenoh")]
mod publisher {
    use std::sync::mpsc::Receiver;
    use std::sync::Arc;
    use std::time::{SystemTime, UNIX_EPOCH};

    use nalgebra::{DVector, IsometryMatrix3};
    use serde::Serialize;
    use teleop_core::kinematics::forward_kinematics;
    use teleop_core::{Data, Model};
    use teleop_link::ros2::{self as wire, MessageType, Node, Role};
    use zenoh::Wait;

    use super::latched::{publish_latched, static_transforms, Latched};
    use super::Ros2Settings;
    use crate::handover::Handover;

    /// The most joints a sample carries.
    pub const MAX_DOF: usize = 12;

    /// What one site publishes: its node, its arm and the topic names.
    #[derive(Clone, Debug)]
    pub struct Ros2Topics {
        /// `teleop_remote` or `teleop_operator`.
        pub node: String,
        /// `slave` or `master`: the joint-state topic's and the tf frames' prefix.
        pub arm: String,
        pub model: Arc<Model>,
        /// `slave/tool_pose`, `master/handle_pose`.
        pub pose_topic: String,
        /// `slave/wrench`, `operator/felt_wrench`.
        pub wrench_topic: String,
        /// Whether the arm has joints to publish (`joint_states`, `/tf`,
        /// `/tf_static`): a Cartesian haptic device has none.
        pub joints: bool,
        /// The URDF the model was read from, published latched on
        /// `<arm>/robot_description` (None: not published).
        pub description: Option<String>,
    }

    /// One sample of the site's state (fixed size: crosses the queue without allocating).
    #[derive(Clone, Copy, Debug)]
    pub struct Ros2Sample {
        /// Site time (s).
        pub t: f64,
        /// When the tick took it: wall-clock ns since the epoch, the
        /// messages' stamp (read in the tick, so a stall of the publishing
        /// thread does not move it).
        pub stamp_ns: i64,
        pub q: [f64; MAX_DOF],
        pub qd: [f64; MAX_DOF],
        /// Joint torques commanded (N·m or N).
        pub effort: [f64; MAX_DOF],
        /// The tool's (handle's) pose in the arm's base frame.
        pub pose: IsometryMatrix3<f64>,
        /// Force and torque (N, N·m) in the arm's base frame.
        pub force: [f64; 3],
        pub torque: [f64; 3],
    }

    impl Default for Ros2Sample {
        fn default() -> Self {
            Self {
                t: 0.0,
                stamp_ns: 0,
                q: [0.0; MAX_DOF],
                qd: [0.0; MAX_DOF],
                effort: [0.0; MAX_DOF],
                pose: IsometryMatrix3::identity(),
                force: [0.0; 3],
                torque: [0.0; 3],
            }
        }
    }

    impl Ros2Sample {
        /// One tick's values: joint positions, velocities and torques,
        /// the tool's (handle's) pose and the force and torque, base frame.
        pub fn set(
            &mut self,
            t: f64,
            q: &DVector<f64>,
            qd: &DVector<f64>,
            effort: &DVector<f64>,
            pose: &IsometryMatrix3<f64>,
            wrench: &teleop_core::Wrench,
        ) {
            self.t = t;
            self.stamp_ns = now_ns();
            for i in 0..q.len() {
                self.q[i] = q[i];
                self.qd[i] = qd[i];
                self.effort[i] = effort[i];
            }
            self.pose = *pose;
            self.force = wrench.force.into();
            self.torque = wrench.torque.into();
        }
    }

    /// Counts at the end of a run.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
    #[serde(default)]
    pub struct Ros2Report {
        /// Samples published (each on every topic).
        pub published: u64,
        /// Samples the queue refused.
        pub dropped: u64,
        /// Samples not published on every topic (an encoding or a put failed).
        pub put_errors: u64,
    }

    /// The control thread's end.
    #[derive(Debug)]
    pub struct Ros2 {
        queue: Handover<Ros2Sample>,
        thread: Option<std::thread::JoinHandle<Ros2Report>>,
    }

    impl Ros2 {
        /// A handle that publishes nothing.
        pub fn off() -> Self {
            Self {
                queue: Handover::off(),
                thread: None,
            }
        }

        /// Declares the node, its publishers and their liveliness tokens on
        /// `session` and starts the publishing thread (off: [`Ros2::off`]).
        pub fn start(
            session: &zenoh::Session,
            settings: &Ros2Settings,
            topics: Ros2Topics,
        ) -> anyhow::Result<Self> {
            if !settings.enabled {
                return Ok(Self::off());
            }
            anyhow::ensure!(
                topics.model.nv() <= MAX_DOF,
                "{} has {} joints; ROS 2 publishing carries at most {MAX_DOF}",
                topics.model.name,
                topics.model.nv()
            );
            let endpoints = Endpoints::declare(session, settings, &topics)?;
            tracing::info!(
                "ROS 2: node {} in domain {}, publishing {} at {} Hz",
                wire::qualified(&settings.namespace, &topics.node),
                settings.domain,
                endpoints.names().join(", "),
                settings.rate_hz
            );
            let (queue, rx) = Handover::new(8, settings.rate_hz);
            let thread = std::thread::Builder::new()
                .name(format!("ros2-{}", topics.arm))
                .spawn(move || publish(endpoints, topics, rx))?;
            Ok(Self {
                queue,
                thread: Some(thread),
            })
        }

        /// Whether a sample is due at site time `t` (s), on a fixed schedule
        /// that restarts after a stall. False when off.
        #[inline]
        pub fn wants(&self, t: f64) -> bool {
            self.queue.wants(t)
        }

        /// Hands a sample over without waiting or allocating; false (and counted) when the queue is full.
        pub fn offer(&self, sample: &Ros2Sample) -> bool {
            self.queue.offer(sample)
        }

        /// Stops the thread (its tokens are undeclared with it) and reports.
        pub fn finish(mut self) -> Ros2Report {
            self.queue.close();
            let mut r = self
                .thread
                .take()
                .and_then(|t| t.join().ok())
                .unwrap_or_default();
            r.dropped = self.queue.dropped();
            r
        }
    }

    /// A declared publisher as rmw_zenoh writes one: its gid, and a
    /// sequence number of its own in each sample's attachment (+1 per
    /// sample, from 1), so a ROS 2 subscriber that checks the sequence per
    /// publisher sees nothing lost.
    #[derive(Debug)]
    pub struct TopicWriter {
        publisher: zenoh::pubsub::Publisher<'static>,
        gid: [u8; 16],
        seq: i64,
        buf: Vec<u8>,
    }

    impl TopicWriter {
        pub fn new(publisher: zenoh::pubsub::Publisher<'static>, gid: [u8; 16]) -> Self {
            Self {
                publisher,
                gid,
                seq: 0,
                buf: Vec::with_capacity(1024),
            }
        }

        /// Encodes and puts `msg` with the attachment; false when either failed.
        pub fn write<T: Serialize>(&mut self, msg: &T) -> bool {
            self.seq += 1;
            put(&self.publisher, self.gid, self.seq, msg, &mut self.buf)
        }

        /// Samples written.
        pub fn written(&self) -> i64 {
            self.seq
        }
    }

    /// A declared publisher and its token.
    struct Endpoint {
        topic: String,
        writer: TopicWriter,
        _token: zenoh::liveliness::LivelinessToken,
    }

    struct Endpoints {
        _node: zenoh::liveliness::LivelinessToken,
        /// `/tf_static` and `<arm>/robot_description`.
        latched: Vec<Latched>,
        /// `joint_states` and `/tf`, when the arm has joints.
        joints: Option<(Endpoint, Endpoint)>,
        pose: Endpoint,
        wrench: Endpoint,
    }

    impl Endpoints {
        fn declare(
            session: &zenoh::Session,
            s: &Ros2Settings,
            t: &Ros2Topics,
        ) -> anyhow::Result<Self> {
            let node = node_of(session, s, &t.node);
            let token = |key: String| declare_token(session, key);
            let node_token = token(node.node_token())?;
            let mut entity = 0;
            let mut endpoint = |topic: &str, ty: &MessageType| -> anyhow::Result<Endpoint> {
                entity += 1;
                let topic = wire::qualified(&s.namespace, topic);
                let key = wire::topic_key(s.domain, &topic, ty);
                let publisher = session
                    .declare_publisher(key.clone())
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .wait()
                    .map_err(|e| anyhow::anyhow!("ROS 2 publisher `{key}`: {e}"))?;
                let lv = node.endpoint_token(entity, Role::Publisher, &topic, ty);
                Ok(Endpoint {
                    topic,
                    writer: TopicWriter::new(publisher, wire::gid(&lv)),
                    _token: token(lv)?,
                })
            };
            let joint_states = match t.joints {
                true => Some(endpoint(
                    &format!("{}/joint_states", t.arm),
                    &wire::JOINT_STATE,
                )?),
                false => None,
            };
            let pose = endpoint(&t.pose_topic, &wire::POSE_STAMPED)?;
            let wrench = endpoint(&t.wrench_topic, &wire::WRENCH_STAMPED)?;
            let joints = match joint_states {
                Some(j) => Some((j, endpoint("tf", &wire::TF_MESSAGE)?)),
                None => None,
            };
            let mut latched = Vec::new();
            if t.joints {
                let msg = wire::TfMessage {
                    transforms: static_transforms(t),
                };
                entity += 1;
                latched.push(publish_latched(
                    session,
                    s,
                    &node,
                    entity,
                    "tf_static",
                    &wire::TF_MESSAGE,
                    &msg,
                )?);
            }
            if let Some(urdf) = &t.description {
                entity += 1;
                latched.push(publish_latched(
                    session,
                    s,
                    &node,
                    entity,
                    &format!("{}/robot_description", t.arm),
                    &wire::STRING,
                    &wire::StringMsg { data: urdf.clone() },
                )?);
            }
            Ok(Self {
                joints,
                latched,
                pose,
                wrench,
                _node: node_token,
            })
        }

        fn names(&self) -> Vec<String> {
            let mut all = vec![&self.pose, &self.wrench];
            if let Some((j, tf)) = &self.joints {
                all.insert(0, j);
                all.push(tf);
            }
            let mut names: Vec<String> = all.iter().map(|e| e.topic.clone()).collect();
            names.extend(
                self.latched
                    .iter()
                    .map(|l| format!("{} (latched)", l.topic)),
            );
            names
        }
    }

    /// The link each body is: the child link of its joint.
    pub(super) fn body_link(model: &Model, body: Option<usize>) -> &str {
        match body {
            Some(b) => &model.joints[b].child_link,
            None => &model.base_link,
        }
    }

    /// Wall-clock time since the epoch (ns), for stamps and attachments.
    pub fn now_ns() -> i64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64)
    }

    /// This site's ROS 2 node `name` in `settings`' domain and namespace.
    pub fn node_of(session: &zenoh::Session, settings: &Ros2Settings, name: &str) -> Node {
        Node {
            domain: settings.domain,
            zid: session.zid().to_string(),
            namespace: settings.namespace.clone(),
            name: name.into(),
        }
    }

    /// Declares a liveliness token (a node's or an endpoint's), naming it in the error.
    pub fn declare_token(
        session: &zenoh::Session,
        key: String,
    ) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
        session
            .liveliness()
            .declare_token(key.clone())
            .wait()
            .map_err(|e| anyhow::anyhow!("ROS 2 liveliness token `{key}`: {e}"))
    }

    /// Encodes `msg` into `buf` and puts it on `publisher` with rmw_zenoh's
    /// attachment (sequence `seq`, the publisher's `gid`); false when either failed.
    pub fn put<T: Serialize>(
        publisher: &zenoh::pubsub::Publisher<'_>,
        gid: [u8; 16],
        seq: i64,
        msg: &T,
        buf: &mut Vec<u8>,
    ) -> bool {
        if wire::encode(msg, buf).is_err() {
            return false;
        }
        let attachment = wire::Attachment {
            sequence: seq,
            source_time_ns: now_ns(),
            gid,
        };
        publisher
            .put(buf.clone())
            .attachment(attachment.to_bytes())
            .wait()
            .is_ok()
    }

    /// The publishing thread: one sample → every topic, until the control thread hangs up.
    fn publish(mut e: Endpoints, t: Ros2Topics, rx: Receiver<Ros2Sample>) -> Ros2Report {
        let model = &t.model;
        let n = model.nv();
        let mut data = Data::new(model);
        let mut q = DVector::zeros(n);
        let base = format!("{}/{}", t.arm, model.base_link);
        let names: Vec<String> = model.joints.iter().map(|j| j.name.clone()).collect();
        let mut report = Ros2Report::default();
        while let Ok(s) = rx.recv() {
            let header = |frame: &str| wire::Header {
                stamp: wire::Time::from_nanos(s.stamp_ns),
                frame_id: frame.to_string(),
            };
            let mut ok = true;
            if let Some((joint_states, _)) = &mut e.joints {
                let msg = wire::JointState {
                    header: header(""),
                    name: names.clone(),
                    position: s.q[..n].to_vec(),
                    velocity: s.qd[..n].to_vec(),
                    effort: s.effort[..n].to_vec(),
                };
                ok &= joint_states.writer.write(&msg);
            }
            let pose = wire::PoseStamped {
                header: header(&base),
                pose: (&s.pose).into(),
            };
            ok &= e.pose.writer.write(&pose);
            let v = |a: [f64; 3]| wire::Vector3 {
                x: a[0],
                y: a[1],
                z: a[2],
            };
            let wrench = wire::WrenchStamped {
                header: header(&base),
                wrench: wire::Wrench {
                    force: v(s.force),
                    torque: v(s.torque),
                },
            };
            ok &= e.wrench.writer.write(&wrench);
            let Some((_, tf)) = &mut e.joints else {
                report.published += ok as u64;
                report.put_errors += !ok as u64;
                continue;
            };
            // Each body's link from its parent's (the base's for the
            // first): the joints; the links fixed to them are on /tf_static.
            for i in 0..n {
                q[i] = s.q[i];
            }
            forward_kinematics(model, &mut data, &q);
            let transforms = (0..n)
                .map(|b| {
                    let (parent, x) = match b {
                        0 => (None, data.base_from_body[0]),
                        _ => (
                            Some(b - 1),
                            data.base_from_body[b - 1].inverse() * data.base_from_body[b],
                        ),
                    };
                    let p: wire::Pose = (&x).into();
                    wire::TransformStamped {
                        header: header(&format!("{}/{}", t.arm, body_link(model, parent))),
                        child_frame_id: format!("{}/{}", t.arm, body_link(model, Some(b))),
                        transform: wire::Transform {
                            translation: p.position,
                            rotation: p.orientation,
                        },
                    }
                })
                .collect();
            ok &= tf.writer.write(&wire::TfMessage { transforms });
            if ok {
                report.published += 1;
            } else {
                report.put_errors += 1;
            }
        }
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_checked_and_the_flag_lays_over_them() {
        assert!(Ros2Settings::default().validate("ros2").is_ok());
        let bad = Ros2Settings {
            rate_hz: 0.0,
            ..Default::default()
        };
        assert_eq!(bad.validate("ros2").unwrap_err().field, "ros2.rate_hz");
        let bad = Ros2Settings {
            domain: 300,
            ..Default::default()
        };
        assert_eq!(bad.validate("ros2").unwrap_err().field, "ros2.domain");
        let bad = Ros2Settings {
            namespace: "cell-1".into(),
            ..Default::default()
        };
        assert_eq!(bad.validate("ros2").unwrap_err().field, "ros2.namespace");
        let s = Ros2Args { ros2: Some(-1) }
            .over(Ros2Settings {
                domain: 7,
                ..Default::default()
            })
            .unwrap();
        assert!(s.enabled && s.domain == 7);
        let s = Ros2Args { ros2: Some(42) }
            .over(Ros2Settings::default())
            .unwrap();
        assert!(s.enabled && s.domain == 42);
        assert!(Ros2Args { ros2: Some(500) }
            .over(Ros2Settings::default())
            .is_err());
        assert!(
            !Ros2Args { ros2: None }
                .over(Ros2Settings::default())
                .unwrap()
                .enabled
        );
    }
}
