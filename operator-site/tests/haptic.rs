//! The operator's tick with a Cartesian haptic device as the master
//! (`OperatorNode::tick_device`): the probe law in task space against its
//! closed form, the device's watchdog, dead-man, workspace and limits.

use std::sync::Arc;

use nalgebra::{IsometryMatrix3, Vector3};
use operator_site::OperatorNode;
use teleop_core::arm_io::{ArmFault, HandleState, HapticDevice, Switches};
use teleop_core::{ChainSpec, Model, Twist, Wrench};
use teleop_link::messages::SlaveState;
use teleop_link::stream_filter::Arrival;

const K_S: [f64; 6] = [1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0];
const D_S: [f64; 6] = [109.5, 109.5, 109.5, 7.75, 7.75, 7.75];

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
    let mut dev = Fake {
        handle: Some(handle_at(0.0)),
        ..Default::default()
    };
    let mut h = HandleState::default();
    // Engage with the slave where it starts: nothing is felt.
    for k in 1..=300 {
        let out = n.tick_device(
            k as f64 * 0.001,
            Some(&state(k, tool(0.0), Wrench::default())),
            &mut dev,
            &mut h,
        );
        assert!(out.command.is_some());
    }
    let last = *dev.written.last().unwrap();
    assert!(last.force.norm() < 1e-9, "{last:?}");
    assert!(n.last_slave().is_some() && n.reindexes == 1);
    // The slave held 20 mm short along x (task) against a 30 N wall: with
    // ρ = 1 and nothing moving, F = σ F_s + K_pm (x_s − x_m), the error in
    // the master's frame (x_s − x_m) = −0.02 / s (eq. 3.1, 3.4).
    let f_s = Wrench::new(Vector3::new(-30.0, 0.0, 0.0), Vector3::zeros());
    for k in 301..=700 {
        n.tick_device(
            k as f64 * 0.001,
            Some(&state(k, tool(-0.02), f_s)),
            &mut dev,
            &mut h,
        );
    }
    let (sigma, s) = (0.1, 10.0);
    let k_pm = n.master.stiffness[0];
    assert!(
        (k_pm - n.coupling.alpha * s * s * K_S[0]).abs() < 1e-9,
        "K_pm = α s² K_ps (3.15)"
    );
    let expected = sigma * -30.0 + k_pm * (-0.02 / s);
    let got = dev.written.last().unwrap();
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
    let mut dev = Fake::default();
    let mut h = HandleState::default();
    // Never heard: no command at all.
    for k in 1..=50 {
        let out = n.tick_device(
            k as f64 * 0.001,
            Some(&state(k, tool(0.0), Wrench::default())),
            &mut dev,
            &mut h,
        );
        assert!(out.command.is_none());
    }
    assert_eq!(n.device.waiting_ticks, 50);
    dev.handle = Some(handle_at(0.0));
    let wall = Wrench::new(Vector3::new(-20.0, 0.0, 0.0), Vector3::zeros());
    let mut k = 50;
    let mut tick = |n: &mut OperatorNode, dev: &mut Fake, h: &mut HandleState| {
        k += 1;
        n.tick_device(k as f64 * 0.001, Some(&state(k, tool(0.0), wall)), dev, h)
    };
    for _ in 0..300 {
        tick(&mut n, &mut dev, &mut h);
    }
    let engaged = tick(&mut n, &mut dev, &mut h).command.unwrap();
    assert!(engaged.engaged && engaged.enabled);
    assert!(dev.written.last().unwrap().force.norm() > 1.0);
    // Silent: disengaged at once, nothing rendered.
    dev.silent = true;
    for _ in 0..100 {
        let c = tick(&mut n, &mut dev, &mut h).command.unwrap();
        assert!(!c.engaged && !c.enabled);
        assert_eq!(*dev.written.last().unwrap(), Wrench::default());
    }
    assert_eq!(n.device.silent_ticks, 100);
    // Back, from a handle 10 mm further along y: re-indexed, so the target
    // is the slave's pose, not 10 cm away from it.
    dev.silent = false;
    dev.handle = Some(HandleState {
        pose: IsometryMatrix3::translation(0.0, 0.01, 0.0),
        twist: Twist::default(),
    });
    let c = tick(&mut n, &mut dev, &mut h).command.unwrap();
    assert!(c.engaged);
    assert_eq!(n.reindexes, 2);
    assert!((c.pose.translation.vector - tool(0.0).translation.vector).norm() < 1e-9);
}

#[test]
fn the_dead_man_and_the_workspace_stop_the_wrench() {
    let mut n = node();
    let mut dev = Fake {
        handle: Some(handle_at(0.0)),
        ..Default::default()
    };
    let mut h = HandleState::default();
    let wall = Wrench::new(Vector3::new(-20.0, 0.0, 0.0), Vector3::zeros());
    let mut k = 0;
    let mut tick = |n: &mut OperatorNode, dev: &mut Fake, h: &mut HandleState| {
        k += 1;
        n.tick_device(k as f64 * 0.001, Some(&state(k, tool(-0.01), wall)), dev, h)
    };
    for _ in 0..300 {
        tick(&mut n, &mut dev, &mut h);
    }
    assert!(dev.written.last().unwrap().force.norm() > 1.0);
    dev.released = true;
    let c = tick(&mut n, &mut dev, &mut h).command.unwrap();
    assert!(!c.engaged && !c.enabled);
    assert_eq!(*dev.written.last().unwrap(), Wrench::default());
    assert_eq!(n.device.released_ticks, 1);
    dev.released = false;
    // 0.08 m workspace + 1 cm: a handle reported at 0.1 m is not trusted.
    dev.handle = Some(handle_at(0.1));
    let c = tick(&mut n, &mut dev, &mut h).command.unwrap();
    assert!(!c.engaged);
    assert_eq!(*dev.written.last().unwrap(), Wrench::default());
    assert_eq!(n.device.outside_workspace_ticks, 1);
}

#[test]
fn the_device_limits_hold_whatever_the_slave_reports() {
    for torque_limit in [0.0, 0.05] {
        let mut n = node();
        n.config.device.torque_limit = torque_limit;
        let mut dev = Fake {
            handle: Some(handle_at(0.0)),
            ..Default::default()
        };
        let mut h = HandleState::default();
        let absurd = Wrench::new(Vector3::new(1e9, -1e6, 1e12), Vector3::new(1e6, 0.0, -1e9));
        for k in 1..=600u64 {
            let far = IsometryMatrix3::translation(10.0, -5.0, 3.0);
            n.tick_device(
                k as f64 * 0.001,
                Some(&state(k, if k < 10 { tool(0.0) } else { far }, absurd)),
                &mut dev,
                &mut h,
            );
            let w = dev.written.last().unwrap();
            assert!(w.force.norm() <= 8.0 * (1.0 + 1e-12), "{w:?}");
            assert!(w.torque.norm() <= torque_limit * (1.0 + 1e-12), "{w:?}");
        }
        assert!(n.device.limited_ticks > 0);
        assert!(n.device.peak_force_n <= 8.0 * (1.0 + 1e-12));
    }
}

/// The tick over the ROS 2 device (`Ros2Device`: the inbox taken with
/// `try_lock`, the wrench handed to its publisher) allocates nothing, with
/// a live driver publishing pose, twist and dead-man on a Zenoh session
/// and the wrench published on the device's own thread.
#[test]
fn the_ros2_device_tick_does_not_allocate() {
    use teleop_link::ros2 as wire;
    use zenoh::Wait;
    let session = teleop_link::transport::open(&Default::default()).unwrap();
    let mut n = node();
    let mut dev = operator_site::haptic::Ros2Device::start(
        &session,
        &n.config.ros2,
        &n.config.device,
        n.config.period.0,
    )
    .unwrap();
    let driver = session.clone();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stopped = stop.clone();
    let feeder = std::thread::spawn(move || {
        let key = |t: &str, ty| wire::topic_key(0, &format!("/device/{t}"), ty);
        let (pose, twist, enable) = (
            key("pose", &wire::POSE_STAMPED),
            key("twist", &wire::TWIST_STAMPED),
            key("enable", &wire::BOOL),
        );
        let mut buf = Vec::new();
        while !stopped.load(std::sync::atomic::Ordering::Relaxed) {
            let mut p = wire::PoseStamped::default();
            p.pose.orientation.w = 1.0;
            wire::encode(&p, &mut buf).unwrap();
            driver.put(&pose, buf.clone()).wait().unwrap();
            wire::encode(&wire::TwistStamped::default(), &mut buf).unwrap();
            driver.put(&twist, buf.clone()).wait().unwrap();
            wire::encode(&wire::Bool { data: true }, &mut buf).unwrap();
            driver.put(&enable, buf.clone()).wait().unwrap();
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    });
    let mut h = HandleState::default();
    let wall = Wrench::new(Vector3::new(-20.0, 0.0, 0.0), Vector3::zeros());
    // Until the driver is heard and the slave engaged.
    let mut k = 0;
    while n.device.waiting_ticks == k && k < 5000 {
        k += 1;
        dev.at(k as f64 * 1e-3);
        n.tick_device(
            k as f64 * 1e-3,
            Some(&state(k, tool(0.0), wall)),
            &mut dev,
            &mut h,
        );
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    let info = allocation_counter::measure(|| {
        for j in k + 1..k + 2001 {
            let t = j as f64 * 1e-3;
            dev.at(t);
            let a = state(j, tool(0.0), wall);
            std::hint::black_box(n.tick_device(t, Some(&a), &mut dev, &mut h));
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    feeder.join().unwrap();
    let report = dev.finish(n.device);
    assert_eq!(info.count_total, 0, "{info:?}");
    assert!(
        report.counts.poses > 100,
        "the driver was heard: {report:?}"
    );
    assert!(
        report.wrenches_published > 1000,
        "the wrench was published: {report:?}"
    );
    assert!(
        n.device.peak_force_n > 1.0,
        "a wrench was rendered: {:?}",
        n.device
    );
}
