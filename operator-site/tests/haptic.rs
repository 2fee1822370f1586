//! The operator's tick with a Cartesian haptic device as the master
//! (`OperatorNode::tick` over `MasterIo::Device`): the probe law in task space against its
//! closed form, the device's watchdog, dead-man, workspace and limits.

use std::sync::Arc;

use nalgebra::{IsometryMatrix3, Vector3};
use operator_site::{MasterIo, OperatorNode};
use teleop_core::arm_io::{ArmFault, HandleState, HapticDevice, Switches};
use teleop_core::{ChainSpec, Model, Twist, Wrench};
use teleop_link::messages::SlaveState;
use teleop_link::stream_filter::Arrival;

const K_S: [f64; 6] = [1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0];
const D_S: [f64; 6] = [109.5, 109.5, 109.5, 7.75, 7.75, 7.75];

/// The master as the node sees it: the fake device behind `MasterIo`.
type Dev = MasterIo<Box<dyn teleop_core::arm_io::ArmIo + Send>, Fake>;

/// The fake inside.
fn fake(m: &mut Dev) -> &mut Fake {
    match m {
        MasterIo::Device(d) => &mut d.io,
        MasterIo::Arm(_) => unreachable!(),
    }
}

/// A device whose handle, freshness and dead-man the test sets.
#[derive(Debug, Default)]
struct Fake {
    handle: Option<HandleState>,
    silent: bool,
    released: bool,
    written: Vec<Wrench>,
}

impl HapticDevice for Fake {
    fn read_handle(&mut self, out: &mut HandleState) -> Result<(), ArmFault> {
        match self.handle {
            Some(h) if !self.silent => {
                *out = h;
                Ok(())
            }
            _ => Err(ArmFault::NoState),
        }
    }
    fn read_switches(&mut self) -> Option<Switches> {
        Some(Switches {
            clutch_closed: true,
            enabled: !self.released,
        })
    }
    fn write_wrench(&mut self, w: &Wrench) -> Result<(), ArmFault> {
        self.written.push(*w);
        Ok(())
    }
}

fn node() -> OperatorNode {
    let model = Arc::new(
        Model::from_urdf_file(
            concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/master6.urdf"),
            &ChainSpec::default(),
        )
        .unwrap(),
    );
    let mut config = operator_site::OperatorConfig::default();
    config.mapping.position_scale = Some(10.0);
    config.mapping.force_scale = 0.1;
    config.device.force_limit = 8.0;
    OperatorNode::new(model, config, &K_S, &D_S).unwrap()
}

fn state(seq: u64, pose: IsometryMatrix3<f64>, wrench: Wrench) -> Arrival<SlaveState> {
    let now = seq as f64 * 0.001;
    Arrival {
        msg: SlaveState {
            seq,
            time: now,
            pose,
            twist: Twist::default(),
            wrench,
            holding: false,
            fault: 0,
            last_master_seq: 0,
            last_master_time: 0.0,
            last_master_received: 0.0,
            energy_in: 0.0,
            passivity: false,
            session: 5,
            gains_epoch: 0,
            wave: None,
        },
        at: now,
        age: 0.0,
    }
}

fn handle_at(x: f64) -> HandleState {
    HandleState {
        pose: IsometryMatrix3::translation(x, 0.0, 0.0),
        twist: Twist::default(),
    }
}

/// The slave's tool at start (task frame).
fn tool(dx: f64) -> IsometryMatrix3<f64> {
    IsometryMatrix3::translation(0.6 + dx, 0.0, 0.3)
}

#[test]
fn the_device_is_sent_the_probe_law_in_task_space() {
    let mut n = node();
    let mut dev = MasterIo::device(Fake {
        handle: Some(handle_at(0.0)),
        ..Default::default()
    });
    // Engage with the slave where it starts: nothing is felt.
    for k in 1..=300 {
        let out = n.tick(
            k as f64 * 0.001,
            Some(&state(k, tool(0.0), Wrench::default())),
            &mut dev,
        );
        assert!(out.command.is_some());
    }
    let last = *fake(&mut dev).written.last().unwrap();
    assert!(last.force.norm() < 1e-9, "{last:?}");
    assert!(n.last_slave().is_some() && n.reindexes == 1);
    // The slave held 20 mm short along x (task) against a 30 N wall: with
    // ρ = 1 and nothing moving, F = σ F_s + K_pm (x_s − x_m), the error in
    // the master's frame (x_s − x_m) = −0.02 / s (eq. 3.1, 3.4).
    let f_s = Wrench::new(Vector3::new(-30.0, 0.0, 0.0), Vector3::zeros());
    for k in 301..=700 {
        n.tick(
            k as f64 * 0.001,
            Some(&state(k, tool(-0.02), f_s)),
            &mut dev,
        );
    }
    let (sigma, s) = (0.1, 10.0);
    let k_pm = n.master.stiffness[0];
    assert!(
        (k_pm - n.coupling.alpha * s * s * K_S[0]).abs() < 1e-9,
        "K_pm = α s² K_ps (3.15)"
    );
    let expected = sigma * -30.0 + k_pm * (-0.02 / s);
    let got = fake(&mut dev).written.last().unwrap();
    assert!(
        (got.force.x - expected).abs() < 1e-9
            && got.force.y.abs() < 1e-9
            && got.force.z.abs() < 1e-9,
        "sent {got:?}, expected F_x = {expected}"
    );
    // A force-only device (torque_limit 0) is sent no moment.
    assert_eq!(got.torque, Vector3::zeros());
    assert_eq!(
        n.master.status.felt, *got,
        "what is felt is what is rendered"
    );
}

#[test]
fn a_silent_device_disengages_the_slave_and_is_re_indexed_when_it_returns() {
    let mut n = node();
    let mut dev = MasterIo::device(Fake::default());
    // Never heard: no command at all.
    for k in 1..=50 {
        let out = n.tick(
            k as f64 * 0.001,
            Some(&state(k, tool(0.0), Wrench::default())),
            &mut dev,
        );
        assert!(out.command.is_none());
    }
    assert_eq!(dev.device_ticks().unwrap().waiting_ticks, 50);
    fake(&mut dev).handle = Some(handle_at(0.0));
    let wall = Wrench::new(Vector3::new(-20.0, 0.0, 0.0), Vector3::zeros());
    let mut k = 50;
    let mut tick = |n: &mut OperatorNode, dev: &mut Dev| {
        k += 1;
        n.tick(k as f64 * 0.001, Some(&state(k, tool(0.0), wall)), dev)
    };
    for _ in 0..300 {
        tick(&mut n, &mut dev);
    }
    let engaged = tick(&mut n, &mut dev).command.unwrap();
    assert!(engaged.engaged && engaged.enabled);
    assert!(fake(&mut dev).written.last().unwrap().force.norm() > 1.0);
    // Silent: disengaged at once, nothing rendered.
    fake(&mut dev).silent = true;
    for _ in 0..100 {
        let c = tick(&mut n, &mut dev).command.unwrap();
        assert!(!c.engaged && !c.enabled);
        assert_eq!(*fake(&mut dev).written.last().unwrap(), Wrench::default());
    }
    assert_eq!(dev.device_ticks().unwrap().silent_ticks, 100);
    // Back, from a handle 10 mm further along y: re-indexed, so the target
    // is the slave's pose, not 10 cm away from it.
    fake(&mut dev).silent = false;
    fake(&mut dev).handle = Some(HandleState {
        pose: IsometryMatrix3::translation(0.0, 0.01, 0.0),
        twist: Twist::default(),
    });
    let c = tick(&mut n, &mut dev).command.unwrap();
    assert!(c.engaged);
    assert_eq!(n.reindexes, 2);
    assert!((c.pose.translation.vector - tool(0.0).translation.vector).norm() < 1e-9);
}

#[test]
fn the_dead_man_and_the_workspace_stop_the_wrench() {
    let mut n = node();
    let mut dev = MasterIo::device(Fake {
        handle: Some(handle_at(0.0)),
        ..Default::default()
    });
    let wall = Wrench::new(Vector3::new(-20.0, 0.0, 0.0), Vector3::zeros());
    let mut k = 0;
    let mut tick = |n: &mut OperatorNode, dev: &mut Dev| {
        k += 1;
        n.tick(k as f64 * 0.001, Some(&state(k, tool(-0.01), wall)), dev)
    };
    for _ in 0..300 {
        tick(&mut n, &mut dev);
    }
    assert!(fake(&mut dev).written.last().unwrap().force.norm() > 1.0);
    fake(&mut dev).released = true;
    let c = tick(&mut n, &mut dev).command.unwrap();
    assert!(!c.engaged && !c.enabled);
    assert_eq!(*fake(&mut dev).written.last().unwrap(), Wrench::default());
    assert_eq!(dev.device_ticks().unwrap().released_ticks, 1);
    fake(&mut dev).released = false;
    // 0.08 m workspace + 1 cm: a handle reported at 0.1 m is not trusted.
    fake(&mut dev).handle = Some(handle_at(0.1));
    let c = tick(&mut n, &mut dev).command.unwrap();
    assert!(!c.engaged);
    assert_eq!(*fake(&mut dev).written.last().unwrap(), Wrench::default());
    assert_eq!(dev.device_ticks().unwrap().outside_workspace_ticks, 1);
}

#[test]
fn the_device_limits_hold_whatever_the_slave_reports() {
    for torque_limit in [0.0, 0.05] {
        let mut n = node();
        n.config.device.torque_limit = torque_limit;
        let mut dev = MasterIo::device(Fake {
            handle: Some(handle_at(0.0)),
            ..Default::default()
        });
        let absurd = Wrench::new(Vector3::new(1e9, -1e6, 1e12), Vector3::new(1e6, 0.0, -1e9));
        for k in 1..=600u64 {
            let far = IsometryMatrix3::translation(10.0, -5.0, 3.0);
            n.tick(
                k as f64 * 0.001,
                Some(&state(k, if k < 10 { tool(0.0) } else { far }, absurd)),
                &mut dev,
            );
            let w = fake(&mut dev).written.last().unwrap();
            assert!(w.force.norm() <= 8.0 * (1.0 + 1e-12), "{w:?}");
            assert!(w.torque.norm() <= torque_limit * (1.0 + 1e-12), "{w:?}");
        }
        assert!(dev.device_ticks().unwrap().limited_ticks > 0);
        assert!(dev.device_ticks().unwrap().peak_force_n <= 8.0 * (1.0 + 1e-12));
    }
}

/// A device driver on a Zenoh session as rmw_zenoh publishes: the topics'
/// CDR, the attachment (one gid for the driver here, a sequence number per
/// publisher, the source time), stamps on this machine's clock.
struct Driver {
    pose: TopicWriter,
    twist: TopicWriter,
    enable: TopicWriter,
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

impl Driver {
    fn new(session: &zenoh::Session, gid: u8) -> Self {
        use zenoh::Wait;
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

    /// The handle at `x` (m) with `stamp` (s since the epoch) in `frame`, and its twist.
    fn handle(&mut self, x: f64, stamp: f64, frame: &str) {
        let header = wire::Header {
            stamp: wire::Time::from_secs(stamp),
            frame_id: frame.into(),
        };
        let mut p = wire::PoseStamped {
            header: header.clone(),
            ..Default::default()
        };
        p.pose.position.x = x;
        p.pose.orientation.w = 1.0;
        assert!(self.pose.write(&p));
        let t = wire::TwistStamped {
            header,
            ..Default::default()
        };
        assert!(self.twist.write(&t));
    }

    fn enable(&mut self, on: bool) {
        assert!(self.enable.write(&wire::Bool { data: on }));
    }
}

use teleop_link::ros2 as wire;
use teleop_site::ros2::TopicWriter;

/// A device on a session of its own, and the operator's `Ros2Device` on another.
fn device_pair() -> (
    zenoh::Session,
    operator_site::io::haptic::Ros2Device,
    OperatorNode,
) {
    let session = teleop_link::transport::open(&Default::default()).unwrap();
    let n = node();
    let dev = operator_site::io::haptic::Ros2Device::start(
        &session,
        &n.config.ros2,
        &n.config.device,
        n.config.period.0,
    )
    .unwrap();
    (session, dev, n)
}

/// Polls `cond` every millisecond for up to `secs` (the driver's samples
/// arrive on Zenoh's thread).
fn until(secs: f64, mut cond: impl FnMut() -> bool) -> bool {
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs_f64() < secs {
        if cond() {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    cond()
}

/// The dead-man is a heartbeat: one `true` and then silence (the pose and
/// twist still coming) is released after `[device] enable_timeout`; the
/// review's driver stayed enabled 6 s on one message and the slave
/// followed 14 cm.
#[test]
fn a_dead_man_that_stops_saying_true_is_released() {
    let (session, mut dev, n) = device_pair();
    let mut driver = Driver::new(&session, 1);
    let mut h = HandleState::default();
    driver.enable(true);
    assert!(until(5.0, || {
        driver.handle(0.0, now_s(), "base");
        dev.read_handle(&mut h).is_ok() && dev.read_switches().unwrap().enabled
    }));
    let released_at = std::time::Instant::now();
    // Pose and twist go on; enable says nothing more.
    assert!(until(5.0, || {
        driver.handle(0.0, now_s(), "base");
        let _ = dev.read_handle(&mut h);
        !dev.read_switches().unwrap().enabled
    }));
    let after = released_at.elapsed().as_secs_f64();
    assert!(
        after >= n.config.device.enable_timeout * 0.9,
        "released {after} s after the last enable"
    );
    assert!(
        dev.read_handle(&mut h).is_ok(),
        "the handle itself still streams"
    );
}

/// What a second publisher, stale or backward stamps, another frame or a
/// 6 cm glitch bring is refused and counted, and the handle stays where
/// the bound driver put it.
#[test]
fn another_publisher_stale_stamps_another_frame_and_a_glitch_are_refused() {
    let (session, mut dev, n) = device_pair();
    let mut driver = Driver::new(&session, 1);
    let mut intruder = Driver::new(&session, 2);
    let mut h = HandleState::default();
    driver.enable(true);
    assert!(until(5.0, || {
        driver.handle(0.01, now_s(), "base");
        dev.read_handle(&mut h).is_ok()
    }));
    let at = |dev: &mut operator_site::io::haptic::Ros2Device, h: &mut HandleState| {
        std::thread::sleep(std::time::Duration::from_millis(30));
        let _ = dev.read_handle(h);
        h.pose.translation.vector.x
    };
    let counts = |dev: &operator_site::io::haptic::Ros2Device| dev.counts();
    // Another publisher's pose (the review's D8).
    for _ in 0..5 {
        intruder.handle(0.05, now_s(), "base");
    }
    assert_eq!(at(&mut dev, &mut h), 0.01);
    assert!(counts(&dev).other_publisher >= 5, "{:?}", counts(&dev));
    // An hour-old stamp (D6), then one behind the last.
    driver.handle(0.02, now_s() - 3600.0, "base");
    assert_eq!(at(&mut dev, &mut h), 0.01);
    assert!(counts(&dev).clock_offset >= 1, "{:?}", counts(&dev));
    let before = counts(&dev).bad_stamp;
    driver.handle(0.02, now_s() - 0.2, "base");
    assert_eq!(at(&mut dev, &mut h), 0.01);
    assert!(counts(&dev).bad_stamp > before, "{:?}", counts(&dev));
    // Another frame (D7), and a frame id of 60 000 bytes.
    driver.handle(0.02, now_s(), "world");
    driver.handle(0.02, now_s(), &"x".repeat(60_000));
    assert_eq!(at(&mut dev, &mut h), 0.01);
    assert_eq!(
        counts(&dev).wrong_frame,
        4,
        "pose and twist, twice: {:?}",
        counts(&dev)
    );
    // A 6 cm glitch from one sample to the next (D3).
    let t = now_s();
    driver.handle(0.01, t, "base");
    driver.handle(0.07, t + 0.001, "base");
    assert_eq!(at(&mut dev, &mut h), 0.01);
    assert!(counts(&dev).jumps >= 1, "{:?}", counts(&dev));
    // The bound driver moving at 5 cm/s is followed.
    for k in 1..=20 {
        driver.handle(0.01 + 5e-5 * k as f64, now_s(), "base");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert!(at(&mut dev, &mut h) > 0.01);
    let _ = n;
}

/// The tick over the ROS 2 device (`Ros2Device`: the inbox taken with
/// `try_lock`, the wrench handed to its publisher) allocates nothing, with
/// a live driver publishing pose, twist and dead-man on a Zenoh session
/// and the wrench published on the device's own thread.
#[test]
fn the_ros2_device_tick_does_not_allocate() {
    let session = teleop_link::transport::open(&Default::default()).unwrap();
    let mut n = node();
    let mut dev = MasterIo::device(
        operator_site::io::haptic::Ros2Device::start(
            &session,
            &n.config.ros2,
            &n.config.device,
            n.config.period.0,
        )
        .unwrap(),
    );
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stopped = stop.clone();
    let mut driver = Driver::new(&session, 7);
    let feeder = std::thread::spawn(move || {
        while !stopped.load(std::sync::atomic::Ordering::Relaxed) {
            driver.handle(0.0, now_s(), "base");
            driver.enable(true);
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    });
    let wall = Wrench::new(Vector3::new(-20.0, 0.0, 0.0), Vector3::zeros());
    let waiting = |m: &MasterIo<Box<dyn teleop_core::arm_io::ArmIo + Send>, _>| {
        m.device_ticks().unwrap().waiting_ticks
    };
    // Until the driver is heard and the slave engaged.
    let mut k = 0;
    while waiting(&dev) == k && k < 5000 {
        k += 1;
        n.tick(k as f64 * 1e-3, Some(&state(k, tool(0.0), wall)), &mut dev);
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    let info = allocation_counter::measure(|| {
        for j in k + 1..k + 2001 {
            let t = j as f64 * 1e-3;
            let a = state(j, tool(0.0), wall);
            std::hint::black_box(n.tick(t, Some(&a), &mut dev));
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    feeder.join().unwrap();
    let MasterIo::Device(d) = dev else {
        unreachable!()
    };
    let ticks = d.ticks;
    let report = d.io.finish(ticks);
    assert_eq!(info.count_total, 0, "{info:?}");
    assert!(
        report.counts.poses > 100,
        "the driver was heard: {report:?}"
    );
    assert!(
        report.wrenches_published > 1000,
        "the wrench was published: {report:?}"
    );
    assert!(ticks.peak_force_n > 1.0, "a wrench was rendered: {ticks:?}");
}
