//! What the remote site enforces whatever the operator sends, and how it
//! reacts to a failing arm: hostile references, torque spikes on the wrist
//! sensor, joint speeds, invalid joint readings, non-finite torques and an
//! arm that refuses commands. The simulated slave stands in for the robot.

use nalgebra::{DVector, IsometryMatrix3, Rotation3, Translation3, Vector3};
use remote_site::lockstep::{default_slave, fixed, slave_home, SlaveRig};
use remote_site::node::RemoteNode;
use remote_site::{ControllerKind, Fault, RemoteConfig, SlaveReference};
use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};
use teleop_core::{Twist, Wrench};
use teleop_link::messages::MasterCommand;
use teleop_link::stream_filter::Arrival;
use teleop_sim::{Environment, SimArm};

/// A rig whose controller checks references as on a live link.
fn live_rig(kind: ControllerKind) -> SlaveRig {
    let mut r = SlaveRig::new(
        default_slave(),
        RemoteConfig::default(),
        kind,
        &slave_home(),
        Environment::default(),
    )
    .unwrap();
    r.controller.reference_rate_checks = true;
    r
}

fn effort() -> DVector<f64> {
    let m = default_slave();
    DVector::from_fn(m.nv(), |i, _| m.joints[i].limits.effort)
}

/// Runs `ticks` closed-loop ticks with `reference(k)`; returns the largest
/// |τᵢ| / effortᵢ, whether every tick with a fault held, and the faults seen.
fn hostile(
    kind: ControllerKind,
    ticks: usize,
    reference: impl Fn(usize, &IsometryMatrix3<f64>) -> SlaveReference,
) -> (f64, bool, Vec<Fault>) {
    let mut r = live_rig(kind);
    let home = r.arm.tool_pose();
    let limit = effort();
    let (mut worst, mut held, mut faults) = (0.0f64, true, Vec::new());
    for k in 0..ticks {
        let reference = reference(k, &home);
        r.tick(Some(&reference));
        let tau = &r.controller.tau;
        for i in 0..tau.len() {
            worst = worst.max(tau[i].abs() / limit[i]);
        }
        if let Some(f) = r.controller.status.fault {
            held &= r.controller.status.holding;
            if !faults.contains(&f) {
                faults.push(f);
            }
        }
    }
    (worst, held, faults)
}

#[test]
fn hostile_references_are_refused_and_torques_stay_within_the_urdf_limits() {
    for kind in ControllerKind::ALL {
        // 180° about z from the tool's orientation.
        let (w, held, faults) = hostile(kind, 300, |_, home| {
            let mut p = *home;
            p.rotation =
                Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI) * p.rotation;
            fixed(p)
        });
        assert!(
            faults.contains(&Fault::TargetAngleTooFar),
            "{kind:?}: {faults:?}"
        );
        assert!(held && w <= 1.0 + 1e-12, "{kind:?}: |τ|/effort {w}");
        // An angular reference speed of 100 rad/s.
        let (w, held, faults) = hostile(kind, 300, |_, home| SlaveReference {
            twist: Twist::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 100.0)),
            ..fixed(*home)
        });
        assert_eq!(faults, vec![Fault::ReferenceTooFast], "{kind:?}");
        assert!(held && w <= 1.0 + 1e-12, "{kind:?}: |τ|/effort {w}");
        // A 0.29 m step every tick (inside max_target_distance, so only the
        // step bound can catch it), back and forth.
        let (w, held, faults) = hostile(kind, 300, |k, home| {
            let dx = if k % 2 == 0 { 0.0 } else { 0.29 };
            fixed(IsometryMatrix3::from_parts(
                Translation3::from(home.translation.vector + Vector3::new(0.0, 0.0, -dx)),
                home.rotation,
            ))
        });
        assert!(
            faults.contains(&Fault::ReferenceJump) || faults.contains(&Fault::EngageTooFar),
            "{kind:?}: {faults:?}"
        );
        assert!(held && w <= 1.0 + 1e-12, "{kind:?}: |τ|/effort {w}");
    }
}

#[test]
fn a_reference_far_from_the_tool_does_not_start_a_follow() {
    let mut r = live_rig(ControllerKind::Impedance);
    let home = r.arm.tool_pose();
    let far = IsometryMatrix3::from_parts(
        Translation3::from(home.translation.vector + Vector3::new(0.05, 0.0, 0.0)),
        home.rotation,
    );
    r.tick(Some(&fixed(far)));
    assert_eq!(r.controller.status.fault, Some(Fault::EngageTooFar));
    assert!(r.controller.status.holding);
    // From where the tool is, it follows; and then small steps keep it following.
    r.tick(Some(&fixed(home)));
    assert!(!r.controller.status.holding);
    for k in 1..=100 {
        let p = IsometryMatrix3::from_parts(
            Translation3::from(home.translation.vector + Vector3::new(1e-4 * k as f64, 0.0, 0.0)),
            home.rotation,
        );
        r.tick(Some(&fixed(p)));
        assert!(
            !r.controller.status.holding,
            "tick {k}: {:?}",
            r.controller.status.fault
        );
    }
}

#[test]
fn a_wrist_torque_spike_is_a_bad_reading() {
    let mut r = live_rig(ControllerKind::Impedance);
    let home = r.arm.tool_pose();
    let q = slave_home();
    let qd = DVector::zeros(7);
    let spike = WristWrench {
        wrench_in_sensor: Wrench::new(Vector3::zeros(), Vector3::new(1e4, 0.0, 0.0)),
    };
    r.controller
        .step(&q, &qd, Some(&spike), Some(&fixed(home)), 1e-3);
    assert_eq!(r.controller.status.fault, Some(Fault::BadWrench));
    assert!(r.controller.status.holding);
    assert_eq!(
        r.controller.status.wrench,
        Wrench::default(),
        "the reading was not used"
    );
}

#[test]
fn holding_at_rest_is_gravity_compensation() {
    for kind in ControllerKind::ALL {
        let mut r = live_rig(kind);
        let q = slave_home();
        let qd = DVector::zeros(7);
        r.controller.step(&q, &qd, None, None, 1e-3);
        let g = r.controller.data.gravity_torque.clone();
        let tau = r.controller.step(&q, &qd, None, None, 1e-3).clone();
        assert!(r.controller.status.holding);
        let e = (&tau - &g).amax();
        assert!(e < 1e-6, "{kind:?}: |τ − g| = {e} (g {g})");
    }
}

#[test]
fn a_joint_faster_than_its_urdf_limit_holds() {
    let mut r = live_rig(ControllerKind::Impedance);
    let home = r.arm.tool_pose();
    let q = slave_home();
    let mut qd = DVector::zeros(7);
    qd[1] = 2.5; // slave7's limit is 2.175 rad/s
    r.controller.step(&q, &qd, None, Some(&fixed(home)), 1e-3);
    assert_eq!(r.controller.status.fault, Some(Fault::JointTooFast));
    assert!(r.controller.status.holding);
    qd[1] = 2.0;
    r.controller.step(&q, &qd, None, Some(&fixed(home)), 1e-3);
    assert_ne!(r.controller.status.fault, Some(Fault::JointTooFast));
}

#[test]
fn a_non_finite_control_torque_becomes_gravity_and_damping_within_limits() {
    let mut r = live_rig(ControllerKind::Impedance);
    let home = r.arm.tool_pose();
    let q = slave_home();
    // Finite but absurd joint speeds overflow the Coriolis terms.
    let qd = DVector::from_element(7, 1e200);
    let tau = r
        .controller
        .step(&q, &qd, None, Some(&fixed(home)), 1e-3)
        .clone();
    assert_eq!(r.controller.status.fault, Some(Fault::NonFiniteTorque));
    let limit = effort();
    for i in 0..7 {
        assert!(tau[i].is_finite() && tau[i].abs() <= limit[i], "τ {tau}");
        // Damping opposes the motion, saturated at the limit.
        assert_eq!(tau[i], -limit[i]);
    }
    assert!(!r.controller.status.stop);
}

/// The simulated slave behind a switch that corrupts its readings or
/// refuses its commands.
struct FaultyArm {
    arm: SimArm,
    /// Ticks (reads) from which q[2] reads NaN, and for how many.
    nan_from: usize,
    nan_for: usize,
    refuse_writes: bool,
    reads: usize,
}

impl ArmIo for FaultyArm {
    fn dof(&self) -> usize {
        self.arm.dof()
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
        self.arm.read_state(state)?;
        if (self.nan_from..self.nan_from + self.nan_for).contains(&self.reads) {
            state.q[2] = f64::NAN;
        }
        self.reads += 1;
        Ok(())
    }
    fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
        self.arm.read_wrist_wrench()
    }
    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault> {
        if self.refuse_writes {
            return Err(ArmFault::NoState);
        }
        self.arm.write_torques(tau)
    }
    fn stop(&mut self) -> Result<(), ArmFault> {
        self.arm.stop()
    }
}

/// A remote node holding the slave's home pose (a fresh command each tick)
/// over `ticks` with the arm behind `arm`; returns the tool's largest
/// displacement and the node.
fn closed_loop(mut arm: FaultyArm, ticks: usize) -> (f64, RemoteNode, FaultyArm) {
    let q0 = slave_home();
    let mut node = RemoteNode::new(default_slave(), RemoteConfig::default(), &q0).unwrap();
    let home = arm.arm.tool_pose();
    let mut state = JointState::zeros(7);
    let mut moved = 0.0f64;
    for k in 0..ticks {
        let now = k as f64 * 1e-3;
        let cmd = MasterCommand {
            seq: k as u64 + 1,
            time: now,
            pose: home,
            twist: Twist::default(),
            elbow: None,
            engaged: true,
            enabled: true,
            session: 3,
            energy_in: 0.0,
            passivity: false,
            gains: None,
        };
        node.tick(
            now,
            Some(&Arrival {
                msg: cmd,
                at: now,
                age: 0.0,
            }),
            &mut arm,
            &mut state,
        );
        arm.arm.step(1e-3);
        let p = arm.arm.tool_pose().translation.vector;
        moved = moved.max((p - home.translation.vector).norm());
    }
    (moved, node, arm)
}

fn faulty(nan_from: usize, nan_for: usize, refuse_writes: bool) -> FaultyArm {
    let m = default_slave();
    FaultyArm {
        arm: SimArm::new(m, Default::default(), Environment::default(), &slave_home()).unwrap(),
        nan_from,
        nan_for,
        refuse_writes,
        reads: 0,
    }
}

#[test]
fn one_nan_joint_reading_does_not_drop_the_arm() {
    // The review's M3: zero torque for a tick let the arm fall; the last
    // gravity torque holds it.
    let (moved, node, arm) = closed_loop(faulty(500, 1, false), 1000);
    println!("one NaN reading: moved {moved} m");
    // One tick of zero torque (the old reaction) moves the tool microns; the
    // held gravity torque is what the next tick commands anyway.
    assert!(moved < 1e-7, "moved {moved} m");
    assert_eq!(node.arm.invalid_state_ticks, 1);
    assert!(node.arm.stopped_at.is_none() && !arm.arm.stopped);
}

#[test]
fn a_lasting_nan_joint_reading_stops_the_arm_and_says_so() {
    let (moved, node, arm) = closed_loop(faulty(500, 100, false), 1000);
    println!("100 NaN readings: moved {moved} m, {:?}", node.arm);
    assert!(arm.arm.stopped, "ArmIo::stop was called");
    let at = node.arm.stopped_at.expect("the stop is reported");
    // After the grace (20 ms, 20 ticks) of gravity compensation.
    assert!((0.518..=0.521).contains(&at), "stopped at {at} s");
    assert!(node.arm.stop_reason.is_some());
    // Gravity held through the grace, then the brakes: zero torque for the
    // 20 ms grace would let it sag about 2 mm first.
    assert!(moved < 1e-5, "moved {moved} m");
    assert!(node.faults.invalid_state >= 100);
}

#[test]
fn an_arm_that_refuses_torque_commands_is_stopped() {
    let (_, node, arm) = closed_loop(faulty(usize::MAX, 0, true), 100);
    assert_eq!(
        node.arm.write_failures,
        teleop_core::arm_io::MAX_FAILURES_IN_A_ROW as u64
    );
    assert!(arm.arm.stopped);
    assert_eq!(
        node.arm.stop_reason,
        Some("the arm refused torque commands")
    );
}

/// An operator's gain request (adaptive impedance) is applied once per
/// epoch inside the remote's bounds, echoed in the state; one outside them
/// (above the gains the torque limits allowed, below 2 % of them, or with
/// absurd damping) is refused and counted, the gains kept; a law whose
/// gains cannot change refuses; a new operator session starts again from
/// the remote's own gains.
#[test]
fn gain_requests_are_bounded_echoed_and_reset_with_the_session() {
    use teleop_link::messages::GainRequest;
    let q0 = slave_home();
    let cmd = |session: u32, gains: Option<GainRequest>| MasterCommand {
        seq: 1,
        time: 0.0,
        pose: IsometryMatrix3::identity(),
        twist: Twist::default(),
        elbow: None,
        engaged: false,
        enabled: true,
        session,
        energy_in: 0.0,
        passivity: false,
        gains,
    };
    let mut node = RemoteNode::new(default_slave(), RemoteConfig::default(), &q0).unwrap();
    let (k0, d0) = node.base_gains;
    let request = |epoch: u32, scale_k: f64, scale_d: f64| GainRequest {
        epoch,
        stiffness: nalgebra::Vector6::from_fn(|i, _| if i < 3 { k0[i] * scale_k } else { k0[i] }),
        damping: nalgebra::Vector6::from_fn(|i, _| if i < 3 { d0[i] * scale_d } else { d0[i] }),
    };
    let stiffness = |n: &RemoteNode| n.controller.setup.gains.impedance.stiffness[0];
    node.receive(&cmd(7, Some(request(1, 0.3, 0.55))), 0.0, 0.0);
    assert_eq!(node.gains_applied, 1);
    assert!((stiffness(&node) - 0.3 * k0[0]).abs() < 1e-9);
    // The same epoch again changes nothing; out-of-bounds requests are refused.
    for (epoch, sk, sd) in [(2, 1.5, 1.0), (3, 0.01, 0.1), (4, 0.5, 3.0)] {
        node.receive(&cmd(7, Some(request(epoch, sk, sd))), 0.0, 0.0);
        assert_eq!(node.gains_applied, 1, "epoch {epoch} applied");
        assert!((stiffness(&node) - 0.3 * k0[0]).abs() < 1e-9);
    }
    assert_eq!(node.faults.gains_refused, 3);
    let mut state = JointState::zeros(7);
    let mut arm = SimArm::new(
        default_slave(),
        Default::default(),
        Environment::default(),
        &q0,
    )
    .unwrap();
    let s = node.tick(0.001, None, &mut arm, &mut state);
    assert_eq!(s.gains_epoch, 1);
    // A new operator session: back to the remote's own gains.
    node.receive(&cmd(8, None), 0.0, 0.0);
    assert_eq!((node.gains_applied, stiffness(&node)), (0, k0[0]));
    // Position-position cannot take task gains at run time.
    let mut cfg = RemoteConfig::default();
    cfg.controller.kind = ControllerKind::PositionPosition;
    let mut pp = RemoteNode::new(default_slave(), cfg, &q0).unwrap();
    pp.receive(&cmd(7, Some(request(1, 0.5, 0.7))), 0.0, 0.0);
    assert_eq!((pp.gains_applied, pp.faults.gains_refused), (0, 1));
}
