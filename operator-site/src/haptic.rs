//! `operator-site run --device ros2`: the master is a Cartesian haptic device
//! (a 3D Systems Touch, a Force Dimension, a Haply, a Falcon) run by its own
//! ROS 2 driver, spoken to in rmw_zenoh's format on this site's session:
//!
//! ```text
//! <ns>/device/pose            geometry_msgs/msg/PoseStamped   in   the handle in the device's base frame
//! <ns>/device/twist           geometry_msgs/msg/TwistStamped  in   its twist, base axes
//! <ns>/device/enable          std_msgs/msg/Bool               in   the dead-man (latched; false until heard)
//! <ns>/device/wrench_command  geometry_msgs/msg/WrenchStamped out  the wrench to render, base axes,
//!                                                                  moment about the handle point
//! ```
//! (`device` is `[device] topics`.) The watchdog: a handle state is fresh
//! while both the pose and the twist arrived within `[device] timeout`;
//! otherwise [`HapticDevice::read_handle`] says `NoState` and the site
//! disengages the slave and sends a zero wrench
//! ([`crate::node::OperatorNode::tick_device`]).
//!
//! The tick never waits: the subscribers' callbacks leave the latest
//! messages behind a mutex the tick only `try_lock`s, and the wrench goes to
//! a publishing thread through a bounded queue ([`Handover`]).

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::{IsometryMatrix3, Vector3};
use serde::Serialize;
use teleop_core::arm_io::{ArmFault, HandleState, HapticDevice, Switches};
use teleop_core::{Twist, Wrench};
use teleop_link::ros2::{self as wire, MessageType, Role};
use teleop_site::handover::Handover;
use teleop_site::ros2::Ros2Settings;
use zenoh::Wait;

use crate::config::DeviceConfig;

/// How far a quaternion's norm may be from 1 before the pose is refused.
pub const QUATERNION_TOLERANCE: f64 = 1e-2;

/// What a subscriber does with a sample: false refuses it (counted).
type Take = Box<dyn Fn(&zenoh::sample::Sample, &mut Inbox) -> bool + Send + Sync>;

/// The latest of each stream, left by the subscribers.
#[derive(Debug, Default)]
struct Inbox {
    pose: Option<(IsometryMatrix3<f64>, Instant)>,
    twist: Option<(Twist, Instant)>,
    enabled: bool,
    /// The pose's `header.frame_id`, echoed in the wrench's.
    frame: String,
    counts: DeviceCounts,
}

/// What the device's streams brought over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DeviceCounts {
    pub poses: u64,
    pub twists: u64,
    pub enables: u64,
    /// Messages refused: not decodable, not finite, a quaternion not of unit norm.
    pub refused: u64,
}

/// The device's report at the end of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DeviceReport {
    #[serde(flatten)]
    pub counts: DeviceCounts,
    /// Wrench commands published, dropped by the queue, failed to publish.
    pub wrenches_published: u64,
    pub wrenches_dropped: u64,
    pub put_errors: u64,
    /// What the ticks saw (the watchdog, the workspace, the dead-man, the limits).
    #[serde(flatten)]
    pub ticks: crate::node::DeviceTicks,
}

/// One wrench for the publisher (site time, s).
#[derive(Clone, Copy, Debug, Default)]
struct WrenchSample {
    t: f64,
    wrench: Wrench,
}

/// `--device ros2`.
#[derive(Debug)]
pub struct Ros2Device {
    inbox: Arc<Mutex<Inbox>>,
    timeout: Duration,
    /// The last values the tick took (kept when the inbox is busy).
    handle: Option<(HandleState, Instant, Instant)>,
    enabled: bool,
    /// Site time of the tick, for the wrench's stamp.
    t: f64,
    queue: Handover<WrenchSample>,
    thread: Option<JoinHandle<(u64, u64)>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

/// The entity ids of the device's endpoints in node `teleop_operator`
/// (the site's own ROS 2 publishers are 1–4, `cmd_vel` 100).
const ENTITIES: [u32; 4] = [101, 102, 103, 104];

fn decoded<T: for<'de> serde::Deserialize<'de>>(s: &zenoh::sample::Sample) -> Option<T> {
    wire::decode::<T>(&s.payload().to_bytes()).ok()
}

/// A pose to trust: finite, its quaternion of unit norm (then normalised).
fn handle_pose(p: &wire::Pose) -> Option<IsometryMatrix3<f64>> {
    let o = &p.orientation;
    let v = [p.position.x, p.position.y, p.position.z, o.w, o.x, o.y, o.z];
    let n = (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z).sqrt();
    (v.iter().all(|x| x.is_finite()) && (n - 1.0).abs() <= QUATERNION_TOLERANCE).then(|| p.into())
}

fn handle_twist(t: &wire::Twist) -> Option<Twist> {
    let (l, a) = (&t.linear, &t.angular);
    let v = [l.x, l.y, l.z, a.x, a.y, a.z];
    v.iter()
        .all(|x| x.is_finite())
        .then(|| Twist::new(Vector3::new(l.x, l.y, l.z), Vector3::new(a.x, a.y, a.z)))
}

impl Ros2Device {
    /// Subscribes to the device's pose, twist and dead-man, declares the
    /// wrench publisher and every endpoint's liveliness token (node
    /// `teleop_operator`; its node token too when the site's own ROS 2
    /// publishing is off), and starts the publishing thread.
    pub fn start(
        session: &zenoh::Session,
        ros2: &Ros2Settings,
        device: &DeviceConfig,
        period: f64,
    ) -> anyhow::Result<Self> {
        let node = teleop_site::ros2::node_of(session, ros2, "teleop_operator");
        let topic = |t: &str| wire::qualified(&ros2.namespace, &format!("{}/{t}", device.topics));
        let token = |key: String| teleop_site::ros2::declare_token(session, key);
        let mut tokens = Vec::new();
        if !ros2.enabled {
            tokens.push(token(node.node_token())?);
        }
        let inbox: Arc<Mutex<Inbox>> = Default::default();
        let mut subscribers = Vec::new();
        let mut subscribe =
            |entity: u32, name: &str, ty: &MessageType, take: Take| -> anyhow::Result<()> {
                let t = topic(name);
                let key = wire::topic_key(ros2.domain, &t, ty);
                let slot = inbox.clone();
                let subscriber = session
                    .declare_subscriber(key.clone())
                    .callback(move |s| {
                        let mut g = slot.lock().unwrap_or_else(|e| e.into_inner());
                        if !take(&s, &mut g) {
                            g.counts.refused += 1;
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("subscribing to `{key}`: {e}"))?;
                subscribers.push(subscriber);
                tokens.push(token(node.endpoint_token(
                    entity,
                    Role::Subscriber,
                    &t,
                    ty,
                ))?);
                Ok(())
            };
        subscribe(
            ENTITIES[0],
            "pose",
            &wire::POSE_STAMPED,
            Box::new(|s, g| {
                let Some(m) = decoded::<wire::PoseStamped>(s) else {
                    return false;
                };
                let Some(p) = handle_pose(&m.pose) else {
                    return false;
                };
                g.pose = Some((p, Instant::now()));
                if g.frame != m.header.frame_id {
                    g.frame = m.header.frame_id;
                }
                g.counts.poses += 1;
                true
            }),
        )?;
        subscribe(
            ENTITIES[1],
            "twist",
            &wire::TWIST_STAMPED,
            Box::new(|s, g| {
                let Some(t) = decoded::<wire::TwistStamped>(s).and_then(|m| handle_twist(&m.twist))
                else {
                    return false;
                };
                g.twist = Some((t, Instant::now()));
                g.counts.twists += 1;
                true
            }),
        )?;
        subscribe(
            ENTITIES[2],
            "enable",
            &wire::BOOL,
            Box::new(|s, g| {
                let Some(b) = decoded::<wire::Bool>(s) else {
                    return false;
                };
                g.enabled = b.data;
                g.counts.enables += 1;
                true
            }),
        )?;
        let wrench_topic = topic("wrench_command");
        let key = wire::topic_key(ros2.domain, &wrench_topic, &wire::WRENCH_STAMPED);
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("ROS 2 publisher `{key}`: {e}"))?;
        let lv = node.endpoint_token(
            ENTITIES[3],
            Role::Publisher,
            &wrench_topic,
            &wire::WRENCH_STAMPED,
        );
        let gid = wire::gid(&lv);
        tokens.push(token(lv)?);
        let (queue, rx) = Handover::new(64, device.rate_hz.min(1.0 / period));
        let frames = inbox.clone();
        let thread = std::thread::Builder::new()
            .name("device-wrench".into())
            .spawn(move || publish(publisher, gid, frames, rx))?;
        tracing::info!(
            "operator site: the master is a haptic device on {} (pose, twist, enable in; wrench_command out at {} Hz), watchdog {} ms",
            topic(""),
            device.rate_hz,
            device.timeout * 1e3
        );
        Ok(Self {
            inbox,
            timeout: Duration::from_secs_f64(device.timeout),
            handle: None,
            enabled: false,
            t: 0.0,
            queue,
            thread: Some(thread),
            _subscribers: subscribers,
            _tokens: tokens,
        })
    }

    /// The site time of this tick (for the wrench's stamp and schedule).
    pub fn at(&mut self, t: f64) {
        self.t = t;
    }

    /// Stops the publisher and reports (`ticks`: what the node saw).
    pub fn finish(mut self, ticks: crate::node::DeviceTicks) -> DeviceReport {
        self.queue.close();
        let (published, put_errors) = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        let counts = self
            .inbox
            .lock()
            .map(|g| g.counts)
            .unwrap_or_else(|e| e.into_inner().counts);
        DeviceReport {
            counts,
            wrenches_published: published,
            wrenches_dropped: self.queue.dropped(),
            put_errors,
            ticks,
        }
    }
}

impl HapticDevice for Ros2Device {
    fn read_handle(&mut self, out: &mut HandleState) -> Result<(), ArmFault> {
        if let Ok(g) = self.inbox.try_lock() {
            if let (Some((pose, tp)), Some((twist, tt))) = (g.pose, g.twist) {
                self.handle = Some((HandleState { pose, twist }, tp, tt));
            }
            self.enabled = g.enabled;
        }
        let Some((h, tp, tt)) = self.handle else {
            return Err(ArmFault::NoState);
        };
        *out = h;
        if tp.elapsed() <= self.timeout && tt.elapsed() <= self.timeout {
            Ok(())
        } else {
            Err(ArmFault::NoState)
        }
    }

    fn read_switches(&mut self) -> Option<Switches> {
        Some(Switches {
            clutch_closed: true,
            enabled: self.enabled,
        })
    }

    fn write_wrench(&mut self, wrench: &Wrench) -> Result<(), ArmFault> {
        let v = wrench.to_vector();
        if !v.iter().all(|x| x.is_finite()) {
            return Err(ArmFault::NonFiniteCommand);
        }
        if self.queue.wants(self.t) {
            self.queue.offer(&WrenchSample {
                t: self.t,
                wrench: *wrench,
            });
        }
        Ok(())
    }
}

/// The publishing thread: each wrench as a `WrenchStamped` with rmw_zenoh's
/// attachment, until the tick hangs up. Returns (published, failed).
fn publish(
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    inbox: Arc<Mutex<Inbox>>,
    rx: std::sync::mpsc::Receiver<WrenchSample>,
) -> (u64, u64) {
    let (mut published, mut failed, mut seq) = (0u64, 0u64, 0i64);
    let mut buf = Vec::with_capacity(256);
    let mut epoch_offset: Option<f64> = None;
    while let Ok(s) = rx.recv() {
        seq += 1;
        let offset =
            *epoch_offset.get_or_insert_with(|| teleop_site::ros2::now_ns() as f64 * 1e-9 - s.t);
        let frame = inbox.lock().map(|g| g.frame.clone()).unwrap_or_default();
        let v = |a: &Vector3<f64>| wire::Vector3 {
            x: a.x,
            y: a.y,
            z: a.z,
        };
        let msg = wire::WrenchStamped {
            header: wire::Header {
                stamp: wire::Time::from_secs(s.t + offset),
                frame_id: frame,
            },
            wrench: wire::Wrench {
                force: v(&s.wrench.force),
                torque: v(&s.wrench.torque),
            },
        };
        if teleop_site::ros2::put(&publisher, gid, seq, &msg, &mut buf) {
            published += 1;
        } else {
            failed += 1;
        }
    }
    (published, failed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_must_be_finite_with_a_unit_quaternion() {
        let mut p = wire::Pose::default();
        p.orientation.w = 1.0;
        p.position.x = 0.02;
        let h = handle_pose(&p).unwrap();
        assert_eq!(h.translation.vector.x, 0.02);
        p.orientation.w = 1.005; // within the tolerance: normalised
        let h = handle_pose(&p).unwrap();
        assert!((h.rotation.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-12);
        p.orientation.w = 0.5;
        assert!(handle_pose(&p).is_none());
        p.orientation.w = 1.0;
        p.position.y = f64::NAN;
        assert!(handle_pose(&p).is_none());
        let mut t = wire::Twist::default();
        assert!(handle_twist(&t).is_some());
        t.angular.z = f64::INFINITY;
        assert!(handle_twist(&t).is_none());
    }
}
