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
//!   within `enable_timeout`; or, with `[device] enable = "latched"`, the
//!   last value said (a transient-local topic, published on change: its
//!   subscriber is Zenoh's advanced subscriber with history, as rmw_zenoh
//!   declares a transient-local one, so a value said before this site
//!   started is heard), from the driver whose poses are taken, and
//!   released when another driver's poses are.
//!
//! The tick never waits: the subscribers' callbacks leave the latest
//! messages behind a mutex the tick only `try_lock`s, and the wrench goes to
//! a publishing thread through a bounded queue ([`Handover`]).

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use serde::Serialize;
use teleop_core::arm_io::{ArmFault, HandleState, HapticDevice, Switches};
use teleop_core::Wrench;
use teleop_link::ros2::{self as wire, MessageType, Role};
use teleop_site::handover::Handover;
use teleop_site::ros2::Ros2Settings;
use zenoh::Wait;

use crate::config::DeviceConfig;

mod inbox;

use inbox::Inbox;
pub use inbox::{DeviceCounts, QUATERNION_TOLERANCE};

/// What a subscriber does with a sample (counting what it refuses).
type Take = Box<dyn Fn(&zenoh::sample::Sample, &mut Inbox) + Send + Sync>;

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
    /// When the tick made it: wall-clock ns since the epoch, read in the
    /// tick (a stall of the publishing thread does not move it).
    stamp_ns: i64,
    wrench: Wrench,
}

/// `--device ros2`.
#[derive(Debug)]
pub struct Ros2Device {
    inbox: Arc<Mutex<Inbox>>,
    timeout: Duration,
    enable_timeout: Duration,
    latched: bool,
    /// The last values the tick took (kept when the inbox is busy).
    handle: Option<(HandleState, Instant, Instant)>,
    enabled: Option<(bool, Instant)>,
    /// Site time of the tick (the periods finished), for the wrench's
    /// stamp and schedule.
    t: f64,
    queue: Handover<WrenchSample>,
    thread: Option<JoinHandle<(u64, u64)>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _enable: zenoh_ext::AdvancedSubscriber<()>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

/// A transient-local subscriber's history query never times out
/// (rmw_zenoh's `query_timeout_ms = u64::max()`,
/// `src/detail/rmw_subscription_data.cpp`).
const HISTORY_QUERY_TIMEOUT: Duration = Duration::from_millis(u64::MAX);

/// The entity ids of the device's endpoints in node `teleop_operator`
/// (the site's own ROS 2 publishers are 1–4, `cmd_vel` 100).
const ENTITIES: [u32; 4] = [101, 102, 103, 104];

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
            Box::new(move |s, g| g.take_pose(s, Instant::now(), origin)),
        )?;
        subscribe(
            ENTITIES[1],
            "twist",
            &wire::TWIST_STAMPED,
            Box::new(move |s, g| g.take_twist(s, Instant::now(), origin)),
        )?;
        // The dead-man, as rmw_zenoh subscribes to a transient-local,
        // reliable, depth-1 topic: history from publishers that joined
        // before (and later ones), recovery of a missed last sample.
        let enable = {
            use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};
            let t = topic("enable");
            let key = wire::topic_key(ros2.domain, &t, &wire::BOOL);
            let slot = inbox.clone();
            let qos = wire::Qos::LATCHED;
            let subscriber = session
                .declare_subscriber(key.clone())
                .callback(move |s| {
                    let mut g = slot.lock().unwrap_or_else(|e| e.into_inner());
                    g.take_enable(&s, Instant::now(), origin);
                })
                .advanced()
                .history(
                    HistoryConfig::default()
                        .detect_late_publishers()
                        .max_samples(qos.depth),
                )
                .query_timeout(HISTORY_QUERY_TIMEOUT)
                .subscriber_detection()
                .recovery(RecoveryConfig::default().heartbeat())
                .wait()
                .map_err(|e| anyhow::anyhow!("subscribing to `{key}`: {e}"))?;
            tokens.push(token(node.endpoint_token_with(
                ENTITIES[2],
                Role::Subscriber,
                &t,
                &wire::BOOL,
                qos,
            ))?);
            subscriber
        };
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
            latched: device.enable == crate::config::EnableMode::Latched,
            handle: None,
            enabled: None,
            t: 0.0,
            queue,
            thread: Some(thread),
            _subscribers: subscribers,
            _enable: enable,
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
        let (counts, streams) = (g.counts, g.streams());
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
        // A heartbeat: true only while it was said recently; latched: the
        // last value said (the handle's watchdog still disengages a silent
        // driver).
        let enabled = self
            .enabled
            .is_some_and(|(on, at)| on && (self.latched || at.elapsed() <= self.enable_timeout));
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
                stamp_ns: teleop_site::ros2::now_ns(),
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
    while let Ok(s) = rx.recv() {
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
                stamp: wire::Time::from_nanos(s.stamp_ns),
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
