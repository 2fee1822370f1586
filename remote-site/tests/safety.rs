//! What the remote site enforces whatever the operator sends, and how it
//! reacts to a failing arm: hostile references, torque spikes on the wrist
//! sensor, joint speeds, invalid joint readings, non-finite torques and an
//! arm that refuses commands. The simulated slave stands in for the robot.

use nalgebra::{DVector, IsometryMatrix3, Rotation3, Translation3, Vector3};
use remote_site::lockstep::{default_slave, fixed, slave_home, still_command, SlaveRig};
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

/// The review's N2: the step bound measured from when the target last
/// changed, and took the sender's times, so after a still handle (2 s of
/// bit-identical references) or with send times running 20 ms ahead per
/// tick, one tick's jump of 0.2 m passed. It is bounded by the time between
/// the commands, at most `max_reference_gap`, and never more than
/// `max_reference_step` a tick.
#[test]
fn a_jump_after_a_still_reference_or_with_racing_send_times_is_refused() {
    for racing in [false, true] {
        let mut r = live_rig(ControllerKind::Impedance);
        let home = r.arm.tool_pose();
        let reference = |k: usize, pose: IsometryMatrix3<f64>| {
            let now = k as f64 * 1e-3;
            SlaveReference {
                time: if racing { 0.02 * k as f64 } else { now },
                received: now,
                ..fixed(pose)
            }
        };
        for k in 0..2000 {
            r.tick(Some(&reference(k, home)));
            assert!(!r.controller.status.holding, "tick {k}");
        }
        let mut far = home;
        far.translation.vector.z -= 0.2;
        r.tick(Some(&reference(2000, far)));
        assert_eq!(
            r.controller.status.fault,
            Some(Fault::ReferenceJump),
            "racing send times: {racing}"
        );
        assert!(r.controller.status.holding);
        // A step the speed limit covers in one tick (3 m/s × 1 ms) still passes.
        let mut r = live_rig(ControllerKind::Impedance);
        for k in 0..100 {
            r.tick(Some(&reference(k, home)));
        }
        let mut near = home;
        near.translation.vector.z -= 0.002;
        r.tick(Some(&reference(100, near)));
        assert_eq!(r.controller.status.fault, None, "racing: {racing}");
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

/// [`hold_home`] on a faulty arm, the arm handed back.
fn closed_loop(mut arm: FaultyArm, ticks: usize) -> (f64, RemoteNode, FaultyArm) {
    let (moved, node) = hold_home(&mut arm, ticks);
    (moved, node, arm)
}

/// A wrapper of the simulated slave behind `ArmIo`: the simulator under it.
trait OnSim: ArmIo {
    fn sim(&mut self) -> &mut SimArm;
}

impl OnSim for FaultyArm {
    fn sim(&mut self) -> &mut SimArm {
        &mut self.arm
    }
}

/// A remote node holding the slave's home pose (a fresh command each tick)
/// over `ticks` with the arm behind `arm`; the tool's largest displacement
/// and the node.
fn hold_home(arm: &mut impl OnSim, ticks: usize) -> (f64, RemoteNode) {
    let q0 = slave_home();
    let mut node = RemoteNode::new(arm.sim().model.clone(), RemoteConfig::default(), &q0).unwrap();
    let home = arm.sim().tool_pose();
    let mut state = JointState::zeros(7);
    let mut moved = 0.0f64;
    for k in 0..ticks {
        let now = k as f64 * 1e-3;
        let arrival = Arrival {
            msg: still_command(k as u64 + 1, now, home, node.session),
            at: now,
            age: 0.0,
        };
        node.tick(now, Some(&arrival), arm, &mut state);
        arm.sim().step(1e-3);
        let p = arm.sim().tool_pose().translation.vector;
        moved = moved.max((p - home.translation.vector).norm());
    }
    (moved, node)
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
        Some(teleop_core::arm_io::StopReason::TorquesRefused)
    );
}

/// A remote node and its simulated slave, driven by commands built here
/// (the operator's session 7, for this node's session), one per tick.
struct Rig {
    node: RemoteNode,
    arm: SimArm,
    state: JointState,
    home: IsometryMatrix3<f64>,
    k: u64,
}

impl Rig {
    fn new(kind: ControllerKind) -> Self {
        let q0 = slave_home();
        let mut cfg = RemoteConfig::default();
        cfg.controller.kind = kind;
        let node = RemoteNode::new(default_slave(), cfg, &q0).unwrap();
        let mut arm = SimArm::new(
            default_slave(),
            Default::default(),
            Environment::default(),
            &q0,
        )
        .unwrap();
        let home = arm.tool_pose();
        Self {
            node,
            arm,
            state: JointState::zeros(7),
            home,
            k: 0,
        }
    }

    fn now(&self) -> f64 {
        self.k as f64 * 1e-3
    }

    /// One tick following `pose` (engaged unless `hold`), with `gains` asked for.
    fn tick(
        &mut self,
        pose: IsometryMatrix3<f64>,
        hold: bool,
        gains: Option<teleop_link::messages::GainRequest>,
    ) -> teleop_link::messages::SlaveState {
        self.k += 1;
        let now = self.now();
        let cmd = MasterCommand {
            seq: self.k,
            time: now,
            pose,
            twist: Twist::default(),
            elbow: None,
            engaged: !hold,
            enabled: true,
            session: 7,
            energy_in: 0.0,
            passivity: false,
            gains,
            remote: self.node.session,
            wave: None,
        };
        let s = self.node.tick(
            now,
            Some(&Arrival {
                msg: cmd,
                at: now,
                age: 0.0,
            }),
            &mut self.arm,
            &mut self.state,
        );
        self.arm.step(1e-3);
        s
    }
}

/// A request scaling the base translational stiffness by `sk` and damping by `sd`.
fn request(node: &RemoteNode, epoch: u32, sk: f64, sd: f64) -> teleop_link::messages::GainRequest {
    let (k0, d0) = node.base_gains;
    teleop_link::messages::GainRequest {
        epoch,
        stiffness: nalgebra::Vector6::from_fn(|i, _| if i < 3 { k0[i] * sk } else { k0[i] }),
        damping: nalgebra::Vector6::from_fn(|i, _| if i < 3 { d0[i] * sd } else { d0[i] }),
    }
}

/// An operator's gain request (adaptive impedance) is applied once per
/// epoch while the slave follows, inside the remote's bounds, and echoed;
/// each refusal is counted by its reason and leaves the gains as they were:
/// above the site's own stiffness or below its floor, damping above twice
/// its own, damping that leaves ζ below 0.5 (D = 0 among them: the review's
/// forged request that kept the slave oscillating), a change faster than
/// the rate bound, an epoch further ahead than an operator counts (the
/// forged 0xFFFFFFFF that locked adaptation out), a law whose gains are
/// fixed. A hold goes back to the site's own gains and says epoch 0.
#[test]
fn gain_requests_are_bounded_echoed_and_undone_by_a_hold() {
    let mut r = Rig::new(ControllerKind::Impedance);
    let home = r.home;
    let (k0, d0) = r.node.base_gains;
    let stiffness = |r: &Rig| r.node.controller.setup.gains.impedance.stiffness[0];
    for _ in 0..100 {
        r.tick(home, false, None);
    }
    // ζ kept: D scales with √K.
    let ok = request(&r.node, 1, 0.95, 0.95f64.sqrt());
    assert_eq!(r.tick(home, false, Some(ok)).gains_epoch, 1);
    assert!((stiffness(&r) - 0.95 * k0[0]).abs() < 1e-9);
    let refused = |r: &mut Rig, g, what: &str| {
        let before = r.node.faults.gains_refused;
        for _ in 0..50 {
            assert_eq!(
                r.tick(home, false, Some(g)).gains_epoch,
                1,
                "{what} applied"
            );
        }
        assert!((stiffness(r) - 0.95 * k0[0]).abs() < 1e-9, "{what}");
        let after = r.node.faults.gains_refused;
        assert_eq!(after.total(), before.total() + 1, "{what}: counted once");
        after
    };
    let g = request(&r.node, 2, 1.5, 1.0);
    let a = refused(&mut r, g, "above the site's own");
    assert_eq!(a.outside_bounds, 1);
    let g = request(&r.node, 3, 0.01, 0.1);
    let a = refused(&mut r, g, "below the floor");
    assert_eq!(a.outside_bounds, 2);
    let g = request(&r.node, 4, 0.95, 3.0);
    let a = refused(&mut r, g, "damping above twice");
    assert_eq!(a.outside_bounds, 3);
    let g = request(&r.node, 5, 0.95, 0.0);
    let a = refused(&mut r, g, "no damping");
    assert_eq!(a.underdamped, 1);
    // ζ = 0.4 (the base gains are critically damped, ζ = 1).
    let g = request(&r.node, 6, 0.95, 0.4 * 0.95f64.sqrt());
    let a = refused(&mut r, g, "ζ 0.4");
    assert_eq!(a.underdamped, 2);
    let g = request(&r.node, 7, 0.5, 0.5f64.sqrt());
    let a = refused(&mut r, g, "half at once");
    assert_eq!(a.too_fast, 1);
    let g = request(&r.node, u32::MAX, 0.95, 0.95f64.sqrt());
    let a = refused(&mut r, g, "epoch lock");
    assert_eq!(a.epoch_jump, 1);
    // The lock was not taken: the operator's next real epoch is applied.
    let next = request(&r.node, 8, 0.9, 0.9f64.sqrt());
    assert_eq!(r.tick(home, false, Some(next)).gains_epoch, 8);
    assert!((stiffness(&r) - 0.9 * k0[0]).abs() < 1e-9);
    // A hold (the clutch open) runs on the site's own gains, echoes 0 and
    // takes no request; following again does not bring the old one back.
    let s = r.tick(home, true, Some(request(&r.node, 9, 0.85, 0.85f64.sqrt())));
    assert_eq!((s.gains_epoch, stiffness(&r)), (0, k0[0]));
    assert_eq!(r.node.controller.setup.gains.impedance.damping[0], d0[0]);
    assert_eq!(r.tick(home, false, Some(next)).gains_epoch, 0);
    // Position-position cannot take task gains at run time.
    let mut pp = Rig::new(ControllerKind::PositionPosition);
    let g = request(&pp.node, 1, 0.95, 0.95f64.sqrt());
    for _ in 0..50 {
        pp.tick(pp.home, false, Some(g));
    }
    assert_eq!(pp.node.gains_applied, 0);
    assert_eq!(pp.node.faults.gains_refused.fixed_law, 1);
    assert!(!pp.node.gain_bounds().accepts && r.node.gain_bounds().accepts);
}

/// The worst requests the bounds let through: the stiffest and the softest
/// stiffness with damping at the ζ floor, reached by accepted steps; then a
/// 5 cm move and a hold. The slave settles within a millimetre in each,
/// its joints inside their speed limits; the review's D = 0 request (now
/// refused) left it oscillating 2–6 mm for good.
#[test]
fn the_worst_accepted_gains_still_settle_after_a_move_and_in_hold() {
    for target in [1.0, 0.02] {
        let mut r = Rig::new(ControllerKind::Impedance);
        let home = r.home;
        let zeta = r.node.controller.config.safety.min_damping_ratio;
        // Walk to the target stiffness and to damping on the ζ floor in
        // accepted steps: at most 5 % of the site's own per 0.1 s.
        let (mut sk, mut sd, mut epoch) = (1.0f64, 1.0f64, 0u32);
        for _ in 0..10 {
            r.tick(home, false, None);
        }
        while sk > target || sd > zeta * sk.sqrt() + 1e-12 {
            sk = (sk - 0.05).max(target);
            sd = (sd - 0.05).max(zeta * sk.sqrt());
            epoch += 1;
            let g = request(&r.node, epoch, sk, sd);
            for _ in 0..100 {
                r.tick(home, false, Some(g));
            }
        }
        assert_eq!(
            r.node.gains_applied, epoch,
            "target {target}: {:?}",
            r.node.faults
        );
        let g = Some(request(&r.node, epoch, sk, sd));
        // A 5 cm move at 0.25 m/s, then 10 s still; then 20 s of hold.
        let start = r.home.translation.vector;
        let mut worst_speed = 0.0f64;
        for k in 0..10_200u32 {
            let d = (k as f64 * 0.25e-3).min(0.05);
            let mut p = home;
            p.translation.vector = start + Vector3::new(0.0, d, 0.0);
            r.tick(p, false, g);
            worst_speed = worst_speed.max(r.arm.tool_twist().linear.norm());
        }
        let end = start + Vector3::new(0.0, 0.05, 0.0);
        let err = (r.arm.tool_pose().translation.vector - end).norm();
        assert!(
            err < 1e-3,
            "target {target}: {err} m from the target after 10 s"
        );
        let mut p = home;
        p.translation.vector = end;
        let mut range = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..20_000u32 {
            r.tick(p, true, g);
            if k > 1_000 {
                let y = r.arm.tool_pose().translation.vector.y;
                range = (range.0.min(y), range.1.max(y));
            }
        }
        assert!(
            range.1 - range.0 < 1e-3,
            "target {target}: hold range {range:?}"
        );
        assert_eq!(r.node.faults.joint_too_fast, 0, "target {target}");
        assert!(worst_speed < 0.5, "target {target}: {worst_speed} m/s");
    }
}

/// Turns the slave's target about the tool's own z axis at 0.5 rad/s up to
/// `turn` rad, on law `kind` (the target-angle check opened, which would
/// otherwise hold first); returns the closest approach of any joint to its
/// limits (rad, negative beyond), that joint, whether the limit hold acted,
/// and the faults seen.
fn turn_past_the_limits(kind: ControllerKind, turn: f64) -> (f64, usize, bool, Vec<Fault>) {
    let mut config = RemoteConfig::default();
    config.safety.max_target_angle = 3.0;
    let mut r = SlaveRig::new(
        default_slave(),
        config,
        kind,
        &slave_home(),
        Environment::default(),
    )
    .unwrap();
    let home = r.arm.tool_pose();
    let model = default_slave();
    let axis = home.rotation * Vector3::z();
    let (mut closest, mut joint, mut held, mut faults) = (f64::INFINITY, 0, false, Vec::new());
    for s in r.run(turn / 0.5 + 1.0, |t| {
        let a = (0.5 * t).min(turn);
        let mut p = home;
        p.rotation = Rotation3::new(axis * a) * home.rotation;
        let w = if a < turn { 0.5 } else { 0.0 };
        Some(SlaveReference {
            twist: Twist::new(Vector3::zeros(), axis * w),
            ..fixed(p)
        })
    }) {
        for (i, j) in model.joints.iter().enumerate() {
            let d = (s.q[i] - j.limits.lower).min(j.limits.upper - s.q[i]);
            if d < closest {
                (closest, joint) = (d, i);
            }
        }
        held |= r.controller.status.at_limit;
        if let Some(f) = r.controller.status.fault {
            if !faults.contains(&f) {
                faults.push(f);
            }
        }
    }
    (closest, joint, held, faults)
}

#[test]
fn no_law_drives_a_joint_past_its_limit_whatever_the_target() {
    // A turn of 3.4 rad about the tool: the last joint (±2.9 rad) meets its
    // limit unless something holds it (the simulated arm's limit is a stiff
    // spring beyond it; the hold acts before it).
    let runs: Vec<_> = ControllerKind::ALL
        .into_iter()
        .map(|kind| (kind, turn_past_the_limits(kind, 3.4)))
        .collect();
    for (kind, (closest, joint, held, faults)) in &runs {
        println!(
            "{kind:?}: joint {joint} came {closest:.4} rad from its limit; held {held}; {faults:?}"
        );
    }
    // Without the hold every law took a joint 5–10 mrad past its limit.
    for (kind, (closest, joint, held, faults)) in runs {
        assert!(
            closest < remote_site::controller::LIMIT_ZONE,
            "{kind:?}: no joint reached its limit zone: not a test of the hold"
        );
        assert!(
            closest >= 0.0,
            "{kind:?}: joint {joint} went {:.4} rad past its limit",
            -closest
        );
        if kind == ControllerKind::Hybrid {
            // Its joint gains are fixed at the start; turned this far with
            // the last joint held, its shoulder races and the speed check
            // holds it (`max_target_angle` would have held first).
            continue;
        }
        assert!(held, "{kind:?}: the hold never acted");
        assert!(
            !faults.contains(&Fault::JointTooFast),
            "{kind:?}: {faults:?}"
        );
    }
}

#[test]
fn a_target_beyond_the_arms_stretch_is_refused() {
    // 40 cm out along +x is past slave7's stretch (its elbow nearly
    // straight, near a singularity): the target leaves the follow radius
    // and the slave holds inside it, without a joint too fast.
    let mut r = live_rig(ControllerKind::Impedance);
    let follow = r.controller.setup.follow_radius;
    let shoulder = r.controller.setup.workspace.shoulder;
    let home = r.arm.tool_pose();
    let mut faults = Vec::new();
    let mut farthest = 0.0f64;
    for s in r.run(5.0, |t| {
        let mut p = home;
        p.translation.vector.x += (0.1 * t).min(0.4);
        Some(SlaveReference {
            twist: Twist::new(Vector3::new(0.1, 0.0, 0.0), Vector3::zeros()),
            ..fixed(p)
        })
    }) {
        farthest = farthest.max((s.tool_pose.translation.vector - shoulder).norm());
        if let Some(f) = r.controller.status.fault {
            if !faults.contains(&f) {
                faults.push(f);
            }
        }
    }
    println!("follow radius {follow:.3} m; the tool went {farthest:.3} m out; {faults:?}");
    assert!(
        faults.contains(&Fault::TargetOutsideWorkspace),
        "{faults:?}"
    );
    assert!(!faults.contains(&Fault::JointTooFast), "{faults:?}");
    // The target stops at the radius (and its tolerance); the tool trails it by the law's error.
    assert!(
        farthest <= follow + remote_site::controller::FOLLOW_TOLERANCE + 5e-3,
        "{farthest} m out"
    );
}

/// The simulated slave as a Franka takes torques: it adds its own gravity
/// compensation g(q) to what it is sent, and (`says_so`) tells the node.
struct GravityAddingArm {
    arm: SimArm,
    data: teleop_core::Data,
    says_so: bool,
    q: DVector<f64>,
}

impl ArmIo for GravityAddingArm {
    fn dof(&self) -> usize {
        self.arm.dof()
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
        self.arm.read_state(state)?;
        self.q.copy_from(&state.q);
        Ok(())
    }
    fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
        self.arm.read_wrist_wrench()
    }
    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault> {
        let g = teleop_core::rnea::gravity_torque(&self.arm.model, &mut self.data, &self.q);
        self.arm.write_torques(&(tau + g))
    }
    fn stop(&mut self) -> Result<(), ArmFault> {
        self.arm.stop()
    }
    fn adds_gravity(&self) -> bool {
        self.says_so
    }
}

/// The node's hold (`ticks` of a fresh command at home) on an arm that adds
/// its own gravity; the tool's largest displacement.
fn hold_on_gravity_adding_arm(says_so: bool, ticks: usize) -> f64 {
    let m = default_slave();
    let mut arm = GravityAddingArm {
        arm: SimArm::new(
            m.clone(),
            Default::default(),
            Environment::default(),
            &slave_home(),
        )
        .unwrap(),
        data: teleop_core::Data::new(&m),
        says_so,
        q: slave_home(),
    };
    hold_home(&mut arm, ticks).0
}

impl OnSim for GravityAddingArm {
    fn sim(&mut self) -> &mut SimArm {
        &mut self.arm
    }
}

#[test]
fn an_arm_that_adds_its_own_gravity_is_sent_none() {
    // Told, the node leaves g(q) out and the slave holds as on any arm;
    // untold (the gravity sent twice), the arm's own weight lifts it away.
    let told = hold_on_gravity_adding_arm(true, 1000);
    let twice = hold_on_gravity_adding_arm(false, 1000);
    println!("an arm adding its own gravity: moved {told} m told, {twice} m untold");
    assert!(told < 1e-5, "moved {told} m");
    assert!(twice > 1e-3, "moved only {twice} m with gravity sent twice");
}
