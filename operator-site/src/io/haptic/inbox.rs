//! The device's streams as the subscribers leave them: each sample checked
//! (publisher, stamp, order, frame, speed) before it replaces the last,
//! every refusal counted.

use std::time::Instant;

use nalgebra::{IsometryMatrix3, Vector3};
use serde::Serialize;
use teleop_core::Twist;
use teleop_link::ros2::{self as wire, Attachment};
use teleop_link::stream_filter::{RejectCounts, StreamFilter};

use crate::config::{DeviceConfig, EnableMode, MAX_FRAME_ID};

/// How far a quaternion's norm may be from 1 before the pose is refused.
pub const QUATERNION_TOLERANCE: f64 = 1e-2;

/// The latest of each stream, left by the subscribers.
#[derive(Debug)]
pub(super) struct Inbox {
    /// The last pose taken, its stamp (s since the epoch) and arrival.
    pub(super) pose: Option<(IsometryMatrix3<f64>, f64, Instant)>,
    pub(super) twist: Option<(Twist, Instant)>,
    pub(super) enabled: Option<(bool, Instant)>,
    /// The device's frame (`[device] frame`, or the first heard), echoed in the wrench's.
    pub(super) frame: Option<String>,
    guards: [TopicGuard; 3],
    limits: Limits,
    /// `[device] enable = "latched"`.
    latched: bool,
    pub(super) counts: DeviceCounts,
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
    /// Its sequence number (the attachment's).
    last_seq: i64,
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
            last_seq: i64::MIN,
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
        if let Err(r) = self.filter.check(session, seq, stamp, since(origin, at)) {
            // Zenoh's thread, never the control loop's.
            tracing::debug!(
                "operator site: refused a device sample (seq {seq}, {:.3} s into the run): {r}",
                since(origin, at)
            );
            counts.bad_stamp += 1;
            return false;
        }
        self.take(&a, stamp, at);
        true
    }

    fn take(&mut self, a: &Attachment, stamp: f64, at: Instant) {
        self.publisher = Some(a.gid);
        self.heard = Some(at);
        self.last_stamp = stamp;
        self.last_seq = a.sequence;
    }

    /// Whether to take a latched topic's sample (the dead-man said on
    /// change and kept by its publisher for subscribers that join later):
    /// from the bound publisher only (bound anew only when the driver's
    /// poses are: [`Inbox::take_pose`]), later in sequence and stamp than
    /// the last taken, not stamped ahead of this machine's clock. Its age is
    /// not held against it: a latched value is as old as its last change.
    fn admit_latched(
        &mut self,
        attachment: Option<Attachment>,
        stamp: f64,
        at: Instant,
        limits: &Limits,
        counts: &mut DeviceCounts,
    ) -> bool {
        let Some(a) = attachment else {
            counts.refused += 1;
            return false;
        };
        if self.publisher.is_some_and(|p| p != a.gid) {
            counts.other_publisher += 1;
            return false;
        }
        if !stamp.is_finite() || stamp - system_time() > limits.max_clock_offset {
            counts.clock_offset += 1;
            return false;
        }
        if a.sequence <= self.last_seq || stamp < self.last_stamp {
            counts.bad_stamp += 1;
            return false;
        }
        self.take(&a, stamp, at);
        true
    }

    /// Unbinds the topic (its publisher's driver was replaced).
    fn unbind(&mut self) {
        self.publisher = None;
        self.heard = None;
        self.last_stamp = f64::NEG_INFINITY;
        self.last_seq = i64::MIN;
        self.filter.reset();
    }
}

impl Inbox {
    pub(super) fn new(device: &DeviceConfig) -> Self {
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
            latched: device.enable == EnableMode::Latched,
            counts: DeviceCounts::default(),
        }
    }

    /// The per-topic stream filters' counts (pose, twist, enable).
    pub(super) fn streams(&self) -> [RejectCounts; 3] {
        [
            self.guards[POSE].filter.counts,
            self.guards[TWIST].filter.counts,
            self.guards[ENABLE].filter.counts,
        ]
    }

    /// A `device/pose` sample that arrived at `at`.
    pub(super) fn take_pose(&mut self, s: &zenoh::sample::Sample, at: Instant, origin: Instant) {
        let Some(m) = decoded::<wire::PoseStamped>(s) else {
            self.counts.refused += 1;
            return;
        };
        let Some(p) = handle_pose(&m.pose) else {
            self.counts.refused += 1;
            return;
        };
        let stamp = m.header.stamp.as_secs();
        let limits = self.limits;
        let bound = self.guards[POSE].publisher;
        if !self.guards[POSE].admit(attachment(s), stamp, at, origin, &limits, &mut self.counts)
            || !self.in_frame(&m.header.frame_id)
        {
            return;
        }
        // Another driver's poses: a latched dead-man said by the one
        // before no longer holds; the new one's is bound when it says it.
        if self.latched && bound.is_some() && bound != self.guards[POSE].publisher {
            self.enabled = None;
            self.guards[ENABLE].unbind();
        }
        // A glitch: further than the handle moves between the stamps
        // (while the stream is live; after a silence it starts over).
        if let Some((last, last_stamp, last_at)) = self.pose {
            let live = at.duration_since(last_at).as_secs_f64() <= limits.timeout;
            let reach = limits.max_speed * (stamp - last_stamp).max(0.0) + 1e-3;
            if live && (p.translation.vector - last.translation.vector).norm() > reach {
                self.counts.jumps += 1;
                return;
            }
        }
        self.pose = Some((p, stamp, at));
        self.counts.poses += 1;
    }

    /// A `device/twist` sample that arrived at `at`.
    pub(super) fn take_twist(&mut self, s: &zenoh::sample::Sample, at: Instant, origin: Instant) {
        let Some((m, t)) =
            decoded::<wire::TwistStamped>(s).and_then(|m| handle_twist(&m.twist).map(|t| (m, t)))
        else {
            self.counts.refused += 1;
            return;
        };
        let limits = self.limits;
        let stamp = m.header.stamp.as_secs();
        if !self.guards[TWIST].admit(attachment(s), stamp, at, origin, &limits, &mut self.counts)
            || !self.in_frame(&m.header.frame_id)
        {
            return;
        }
        self.twist = Some((t, at));
        self.counts.twists += 1;
    }

    /// A `device/enable` sample that arrived at `at`.
    pub(super) fn take_enable(&mut self, s: &zenoh::sample::Sample, at: Instant, origin: Instant) {
        let Some(b) = decoded::<wire::Bool>(s) else {
            self.counts.refused += 1;
            return;
        };
        // A Bool has no header: the attachment's source time is its stamp.
        let a = attachment(s);
        let stamp = a.map_or(f64::NAN, |a| a.source_time_ns as f64 * 1e-9);
        let limits = self.limits;
        let taken = match self.latched {
            true => self.guards[ENABLE].admit_latched(a, stamp, at, &limits, &mut self.counts),
            false => self.guards[ENABLE].admit(a, stamp, at, origin, &limits, &mut self.counts),
        };
        if !taken {
            return;
        }
        self.enabled = Some((b.data, at));
        self.counts.enables += 1;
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
