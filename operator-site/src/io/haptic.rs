//! `operator-site run --device ros2`: the master is a Cartesian haptic device
//! (a 3D Systems Touch, a Force Dimension, a Haply, a Falcon) run by its own
//! ROS 2 driver, spoken to in rmw_zenoh's format on this site's session:
//!
//! ```text
//! <ns>/device/pose            geometry_msgs/msg/PoseStamped   in   the handle in the device's base frame
//! <ns>/device/twist           geometry_msgs/msg/TwistStamped  in   its twist, base axes
//! <ns>/device/enable          std_msgs/msg/Bool               in   the dead-man (a heartbeat; false until heard)
//! <ns>/device/wrench_command  geometry_msgs/msg/WrenchStamped out  the wrench to render, base axes,
//!                                                                  moment about the handle point
//! ```
//! (`device` is `[device] topics`.) The watchdog: a handle state is fresh
//! while both the pose and the twist arrived within `[device] timeout`;
//! otherwise [`HapticDevice::read_handle`] says `NoState` and the site
//! disengages the slave and sends a zero wrench
//! ([`crate::io::master_io`]).
//!
//! What is believed of the device's streams (each refusal counted):
//!
//! - **One publisher per topic**: each topic is bound to the publisher (the
//!   gid in rmw_zenoh's attachment) first heard; another publisher's samples
//!   are refused until the bound one has been silent `[device] rebind_after`.
//!   A sample without the attachment is refused.
//! - **Stamps on time and in order**: `header.stamp` within `max_clock_offset`
//!   of this machine's clock, then a [`StreamFilter`] per topic on the
//!   attachment's sequence number and the stamp (duplicates, replays,
//!   stamps going backwards, running ahead or older than `timeout` beyond
//!   the fastest delivery refused).
//! - **One frame**: poses and twists in `[device] frame` (or the first frame
//!   heard), at most [`MAX_FRAME_ID`] bytes.
//! - **No glitches**: a pose further from the last than `max_speed` allows
//!   over the time between their stamps is refused; the handle then falls
//!   silent and the map is re-indexed when it speaks steadily again.
//! - **The dead-man is a heartbeat**: released unless `enable` said true
//!   within `enable_timeout`.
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
use teleop_link::ros2::{self as wire, Attachment, MessageType, Role};
use teleop_link::stream_filter::StreamFilter;
use teleop_site::handover::Handover;
use teleop_site::ros2::Ros2Settings;
use zenoh::Wait;

use crate::config::{DeviceConfig, MAX_FRAME_ID};

/// How far a quaternion's norm may be from 1 before the pose is refused.
pub const QUATERNION_TOLERANCE: f64 = 1e-2;

/// What a subscriber does with a sample (counting what it refuses).
type Take = Box<dyn Fn(&zenoh::sample::Sample, &mut Inbox) + Send + Sync>;

/// The latest of each stream, left by the subscribers.
#[derive(Debug)]
struct Inbox {
    /// The last pose taken, its stamp (s since the epoch) and arrival.
    pose: Option<(IsometryMatrix3<f64>, f64, Instant)>,
    twist: Option<(Twist, Instant)>,
    enabled: Option<(bool, Instant)>,
    /// The device's frame (`[device] frame`, or the first heard), echoed in the wrench's.
    frame: Option<String>,
    guards: [TopicGuard; 3],
    limits: Limits,
    counts: DeviceCounts,
}

/// The `[device]` bounds the callbacks check against.
#[derive(Clone, Copy, Debug)]
struct Limits {
    timeout: f64,
    max_clock_offset: f64,
    max_speed: f64,
    rebind_after: f64,
}

/// One topic's checks: the publisher it is bound to, and its stamps.
#[derive(Debug)]
struct TopicGuard {
    publisher: Option<[u8; 16]>,
    heard: Option<Instant>,
    /// The stamp of the last sample taken (s since the epoch).
    last_stamp: f64,
    filter: StreamFilter,
}

/// The clock the per-topic filters read arrivals on (s since the device started).
fn since(origin: Instant, at: Instant) -> f64 {
    at.duration_since(origin).as_secs_f64()
}

/// This machine's system time (s since the epoch), as ROS stamps are.
fn system_time() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl TopicGuard {
    fn new(limits: &Limits) -> Self {
        Self {
            publisher: None,
            heard: None,
            last_stamp: f64::NEG_INFINITY,
            filter: StreamFilter::new(limits.timeout),
        }
    }

    /// Whether to take a sample with `attachment` and header `stamp` (s
    /// since the epoch) that arrived at `at`; a refusal is counted.
    fn admit(
        &mut self,
        attachment: Option<Attachment>,
        stamp: f64,
        at: Instant,
        origin: Instant,
        limits: &Limits,
        counts: &mut DeviceCounts,
    ) -> bool {
        let Some(a) = attachment else {
            counts.refused += 1;
            return false;
        };
        let silent = self
            .heard
            .is_none_or(|h| at.duration_since(h).as_secs_f64() > limits.rebind_after);
        match self.publisher {
            Some(p) if p != a.gid && !silent => {
                counts.other_publisher += 1;
                return false;
            }
            Some(p) if p != a.gid => {
                // The bound publisher fell silent: a restarted driver.
                self.filter.reset();
                self.last_stamp = f64::NEG_INFINITY;
                counts.rebinds += 1;
            }
            _ => {}
        }
        if !stamp.is_finite() || (system_time() - stamp).abs() > limits.max_clock_offset {
            counts.clock_offset += 1;
            return false;
        }
        // One publisher's stamps never go backwards.
        if stamp < self.last_stamp {
            counts.bad_stamp += 1;
            return false;
        }
        let session = u32::from_le_bytes([a.gid[0], a.gid[1], a.gid[2], a.gid[3]]);
        let seq = a.sequence.max(0) as u64;
        if self
            .filter
            .check(session, seq, stamp, since(origin, at))
            .is_err()
        {
            counts.bad_stamp += 1;
            return false;
        }
        self.publisher = Some(a.gid);
        self.heard = Some(at);
        self.last_stamp = stamp;
        true
    }
}

impl Inbox {
    fn new(device: &DeviceConfig) -> Self {
        let limits = Limits {
            timeout: device.timeout,
            max_clock_offset: device.max_clock_offset,
            max_speed: device.max_speed,
            rebind_after: device.rebind_after,
        };
        Self {
            pose: None,
            twist: None,
            enabled: None,
            frame: device.frame.clone(),
            guards: [
                TopicGuard::new(&limits),
                TopicGuard::new(&limits),
                TopicGuard::new(&limits),
            ],
            limits,
            counts: DeviceCounts::default(),
        }
    }

    /// Whether `frame` is the device's (binding the first one heard).
    fn in_frame(&mut self, frame: &str) -> bool {
        if frame.len() > MAX_FRAME_ID {
            self.counts.wrong_frame += 1;
            return false;
        }
        match &self.frame {
            Some(f) if f != frame => {
                self.counts.wrong_frame += 1;
                false
            }
            Some(_) => true,
            None => {
                self.frame = Some(frame.to_string());
                true
            }
        }
    }
}

/// The topics' slots in [`Inbox::guards`].
const POSE: usize = 0;
const TWIST: usize = 1;
const ENABLE: usize = 2;

/// What the device's streams brought over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct DeviceCounts {
    pub poses: u64,
    pub twists: u64,
    pub enables: u64,
    /// Messages refused: no attachment, not decodable, not finite, a
    /// quaternion not of unit norm.
    pub refused: u64,
    /// Samples of another publisher than the one the topic is bound to.
    pub other_publisher: u64,
    /// Stamps stale, duplicated, out of order or running ahead (the topic's
    /// stream filter on the attachment's sequence number and the stamp).
    pub bad_stamp: u64,
    /// Stamps further from this machine's clock than `max_clock_offset`.
    pub clock_offset: u64,
    /// Poses and twists in another frame (or a frame_id too long).
    pub wrong_frame: u64,
    /// Poses further from the last than the handle's speed allows.
    pub jumps: u64,
    /// A topic taken over by a new publisher after its bound one fell silent.
    pub rebinds: u64,
}

/// The device's report at the end of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DeviceReport {
    #[serde(flatten)]
    pub counts: DeviceCounts,
    /// Wrench commands published, dropped by the queue, failed to publish.
    pub wrenches_published: u64,
    pub wrenches_dropped: u64,
    pub put_errors: u64,
    /// What the ticks saw (the watchdog, the workspace, the dead-man, the limits).
    #[serde(flatten)]
    pub ticks: crate::io::master_io::DeviceTicks,
    /// The pose, twist and enable streams' checks of sequence and stamp.
    pub streams: [teleop_link::stream_filter::RejectCounts; 3],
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
    enable_timeout: Duration,
    /// The last values the tick took (kept when the inbox is busy).
    handle: Option<(HandleState, Instant, Instant)>,
    enabled: Option<(bool, Instant)>,
    /// Site time of the tick (the periods finished), for the wrench's
    /// stamp and schedule.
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

/// rmw_zenoh's attachment of a sample (publisher gid, sequence, source time).
fn attachment(s: &zenoh::sample::Sample) -> Option<Attachment> {
    s.attachment().and_then(Attachment::from_bytes)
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
        let inbox = Arc::new(Mutex::new(Inbox::new(device)));
        let origin = Instant::now();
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
                        take(&s, &mut g);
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
            Box::new(move |s, g| {
                let at = Instant::now();
                let Some(m) = decoded::<wire::PoseStamped>(s) else {
                    g.counts.refused += 1;
                    return;
                };
                let Some(p) = handle_pose(&m.pose) else {
                    g.counts.refused += 1;
                    return;
                };
                let stamp = m.header.stamp.as_secs();
                let limits = g.limits;
                let Inbox { guards, counts, .. } = &mut *g;
                if !guards[POSE].admit(attachment(s), stamp, at, origin, &limits, counts)
                    || !g.in_frame(&m.header.frame_id)
                {
                    return;
                }
                // A glitch: further than the handle moves between the stamps
                // (while the stream is live; after a silence it starts over).
                if let Some((last, last_stamp, last_at)) = g.pose {
                    let live = at.duration_since(last_at).as_secs_f64() <= limits.timeout;
                    let reach = limits.max_speed * (stamp - last_stamp).max(0.0) + 1e-3;
                    if live && (p.translation.vector - last.translation.vector).norm() > reach {
                        g.counts.jumps += 1;
                        return;
                    }
                }
                g.pose = Some((p, stamp, at));
                g.counts.poses += 1;
            }),
        )?;
        subscribe(
            ENTITIES[1],
            "twist",
            &wire::TWIST_STAMPED,
            Box::new(move |s, g| {
                let at = Instant::now();
                let Some((m, t)) = decoded::<wire::TwistStamped>(s)
                    .and_then(|m| handle_twist(&m.twist).map(|t| (m, t)))
                else {
                    g.counts.refused += 1;
                    return;
                };
                let limits = g.limits;
                let Inbox { guards, counts, .. } = &mut *g;
                let stamp = m.header.stamp.as_secs();
                if !guards[TWIST].admit(attachment(s), stamp, at, origin, &limits, counts)
                    || !g.in_frame(&m.header.frame_id)
                {
                    return;
                }
                g.twist = Some((t, at));
                g.counts.twists += 1;
            }),
        )?;
        subscribe(
            ENTITIES[2],
            "enable",
            &wire::BOOL,
            Box::new(move |s, g| {
                let at = Instant::now();
                let Some(b) = decoded::<wire::Bool>(s) else {
                    g.counts.refused += 1;
                    return;
                };
                // A Bool has no header: the attachment's source time is its stamp.
                let a = attachment(s);
                let stamp = a.map_or(f64::NAN, |a| a.source_time_ns as f64 * 1e-9);
                let limits = g.limits;
                let Inbox { guards, counts, .. } = &mut *g;
                if !guards[ENABLE].admit(a, stamp, at, origin, &limits, counts) {
                    return;
                }
                g.enabled = Some((b.data, at));
                g.counts.enables += 1;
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
            enable_timeout: Duration::from_secs_f64(device.enable_timeout),
            handle: None,
            enabled: None,
            t: 0.0,
            queue,
            thread: Some(thread),
            _subscribers: subscribers,
            _tokens: tokens,
        })
    }

    /// What the device's streams brought so far.
    pub fn counts(&self) -> DeviceCounts {
        self.inbox
            .lock()
            .map_or_else(|e| e.into_inner().counts, |g| g.counts)
    }

    /// Stops the publisher and reports (`ticks`: what the node saw).
    pub fn finish(mut self, ticks: crate::io::master_io::DeviceTicks) -> DeviceReport {
        self.queue.close();
        let (published, put_errors) = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        let g = self.inbox.lock().unwrap_or_else(|e| e.into_inner());
        let streams = [
            g.guards[POSE].filter.counts,
            g.guards[TWIST].filter.counts,
            g.guards[ENABLE].filter.counts,
        ];
        let counts = g.counts;
        drop(g);
        DeviceReport {
            counts,
            streams,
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
            if let (Some((pose, _, tp)), Some((twist, tt))) = (g.pose, g.twist) {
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
        // A heartbeat: true only while it was said recently.
        let enabled = self
            .enabled
            .is_some_and(|(on, at)| on && at.elapsed() <= self.enable_timeout);
        Some(Switches {
            clutch_closed: true,
            enabled,
        })
    }

    fn finish_tick(&mut self, period: f64) {
        self.t += period;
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
    let (mut published, mut failed) = (0u64, 0u64);
    let mut writer = teleop_site::ros2::TopicWriter::new(publisher, gid);
    let mut epoch_offset: Option<f64> = None;
    while let Ok(s) = rx.recv() {
        let offset =
            *epoch_offset.get_or_insert_with(|| teleop_site::ros2::now_ns() as f64 * 1e-9 - s.t);
        let frame = inbox
            .lock()
            .map(|g| g.frame.clone().unwrap_or_default())
            .unwrap_or_default();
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
        if writer.write(&msg) {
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
