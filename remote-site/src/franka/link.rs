//! The robot's own thread: franka-rs's blocking calls (connect, torque
//! control, the 1 kHz reads and writes, error recovery) away from the
//! control loop, which waits for each state at most
//! [`STATE_TIMEOUT`](super::STATE_TIMEOUT).

use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender};
use std::time::{Duration, Instant};

use super::{FrankaError, FrankaSettings, JOINTS, RECOVERY_INTERVAL};

/// What the control loop tells the robot's thread.
pub(super) enum ToRobot {
    /// The answer to the state of that cycle.
    Torques(u64, [f64; JOINTS]),
    /// End the motion (the robot's own controller holds the arm); answered
    /// with [`FromRobot::Stopped`].
    Stop,
}

/// What the robot's thread tells the control loop. (A state is sent by
/// value: a copy, where a box would allocate every cycle.)
#[allow(clippy::large_enum_variant)]
pub(super) enum FromRobot {
    /// The state of a cycle (numbered); `in_motion`: under torque control,
    /// the robot waits for that cycle's torques.
    State {
        state: franka::RobotState,
        cycle: u64,
        in_motion: bool,
    },
    /// The robot aborted the motion (a reflex), named; `recovering`: the
    /// thread runs the robot's error recovery.
    Reflex {
        named: String,
        recovering: bool,
    },
    Recovered,
    RecoveryRefused(String),
    /// The connection failed: franka-rs's error.
    Lost(String),
    Stopped,
}

/// The robot's own thread: connects, then reads a state, hands it to the
/// control loop and, in a motion, writes the torques it answers; runs the
/// error recovery after a reflex when allowed. Ends when the connection
/// fails, the motion is stopped or the control loop is gone.
pub(super) fn robot_thread(
    s: &FrankaSettings,
    ready: &SyncSender<Result<(String, String, franka::RobotState), FrankaError>>,
    commands: &Receiver<ToRobot>,
    states: &SyncSender<FromRobot>,
) {
    let err = |what| {
        let address = s.address.clone();
        move |source| FrankaError {
            address,
            what,
            source: Box::new(source),
        }
    };
    let realtime = if s.enforce_realtime {
        franka::RealtimeConfig::Enforce
    } else {
        franka::RealtimeConfig::Ignore
    };
    let connected = (|| {
        let robot = franka::Robot::new(&s.address, realtime).map_err(err("no connection"))?;
        let urdf = robot.robot_model().map_err(err("its model"))?;
        robot
            .set_collision_behavior_simple(
                s.collision_torque,
                s.collision_torque,
                s.collision_wrench,
                s.collision_wrench,
            )
            .map_err(err("collision thresholds refused"))?;
        let state = robot.read_once().map_err(err("no state"))?;
        Ok((robot, urdf, state))
    })();
    let robot = match connected {
        Ok((robot, urdf, state)) => {
            let version = format!("{:?}", robot.fci_version());
            if ready.send(Ok((urdf, version, state))).is_err() {
                return;
            }
            robot
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let mut control: Option<franka::ActiveTorqueControl<'_>> = None;
    let mut reflex = false;
    let mut last_recovery: Option<Instant> = None;
    let mut cycle = 0u64;
    // A failed call: a reflex holds (and recovers, if allowed), anything
    // else ends the thread (false).
    let failed = |e: franka::FrankaError, reflex: &mut bool| -> bool {
        match e {
            franka::FrankaError::Control(x) => {
                // Errors print as `["name", …]`: the names, comma-separated.
                let errors = x
                    .last_motion_errors
                    .to_string()
                    .replace(['[', ']', '"'], "");
                let named = if errors.trim().is_empty() {
                    x.message.clone()
                } else {
                    errors
                };
                *reflex = s.error_recovery;
                let _ = states.send(FromRobot::Reflex {
                    named,
                    recovering: s.error_recovery,
                });
                s.error_recovery
            }
            other => {
                let _ = states.send(FromRobot::Lost(other.to_string()));
                false
            }
        }
    };
    loop {
        if reflex && !last_recovery.is_some_and(|t| t.elapsed().as_secs_f64() < RECOVERY_INTERVAL) {
            last_recovery = Some(Instant::now());
            let heard = match robot.automatic_error_recovery() {
                Ok(()) => {
                    reflex = false;
                    states.send(FromRobot::Recovered)
                }
                Err(e) => states.send(FromRobot::RecoveryRefused(e.to_string())),
            };
            if heard.is_err() {
                return;
            }
        }
        if control.is_none() && !reflex {
            match robot.start_torque_control() {
                Ok(c) => control = Some(c),
                Err(e) => {
                    if failed(e, &mut reflex) {
                        continue;
                    }
                    return;
                }
            }
        }
        let read = match &mut control {
            Some(c) => c.read_once().map(|(s, _)| s),
            // Holding for a reflex: the robot's state, outside a motion.
            None => robot.read_once(),
        };
        let state = match read {
            Ok(state) => state,
            Err(e) => {
                control = None;
                if failed(e, &mut reflex) {
                    continue;
                }
                return;
            }
        };
        let in_motion = control.is_some();
        cycle += 1;
        let sent = FromRobot::State {
            state,
            cycle,
            in_motion,
        };
        if states.send(sent).is_err() {
            return;
        }
        let answer = if in_motion {
            // The control loop answers within the cycle; a late answer is
            // the robot's to count: after 20 ms the next state is read, and
            // an answer to an older state is dropped, never applied late.
            let until = Instant::now() + Duration::from_millis(20);
            loop {
                let left = until.saturating_duration_since(Instant::now());
                match commands.recv_timeout(left) {
                    Ok(ToRobot::Torques(c, _)) if c != cycle => continue,
                    Ok(a) => break Some(a),
                    Err(RecvTimeoutError::Timeout) => break None,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            }
        } else {
            commands.try_recv().ok()
        };
        match answer {
            Some(ToRobot::Torques(_, t)) => {
                if let Some(c) = &mut control {
                    if let Err(e) = c.write_once(&franka::Torques::new(t)) {
                        control = None;
                        if !failed(e, &mut reflex) {
                            return;
                        }
                    }
                }
            }
            Some(ToRobot::Stop) => {
                if let Some(mut c) = control.take() {
                    // The motion ends; the robot's own controller holds the arm.
                    let _ = c.write_once(&franka::motion_finished(franka::Torques::new(
                        [0.0; JOINTS],
                    )));
                }
                let _ = states.send(FromRobot::Stopped);
                return;
            }
            None => {}
        }
    }
}
