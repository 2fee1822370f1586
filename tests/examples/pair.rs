//! One pair of the pair matrix in one scenario, in detail: what was chosen
//! for each arm, the run's summary, the slave's fault counts, and how far
//! the handle and the tool moved.
//!
//!   cargo run -p teleop-tests --example pair -- MASTER SLAVE [SCENARIO]
//!
//! MASTER and SLAVE are labels of `teleop_tests::pairs` (master6, slave7,
//! panda, ur3, ur5, ur10, "kinova j2s6s200", xarm7, z1, so100, so101).

use teleop_tests::pairs::{self, Arm};
use teleop_tests::{scenario, CoupledRun, Setup};

fn find(label: &str) -> Arm {
    match label {
        "master6" => Arm::master6(),
        "slave7" => Arm::slave7(),
        _ => {
            let dir = pairs::robots_dir().expect("example-robot-data");
            pairs::third_party_arms(&dir)
                .into_iter()
                .find(|a| a.label == label)
                .unwrap_or_else(|| panic!("no arm `{label}`"))
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (m, s) = (find(&args[0]), find(&args[1]));
    let name = args.get(2).map(String::as_str).unwrap_or("circle");
    let setup = Setup::from_arms(m.load().unwrap(), s.load().unwrap()).unwrap();
    let slave = remote_site::arm_setup::SlaveSetup::resolve(
        &setup.slave,
        &setup.remote,
        Some(&setup.slave_q0),
    )
    .unwrap();
    let shoulder = slave.workspace.shoulder;
    println!("slave {}:\n{slave}", s.label);
    println!(
        "master start {:.3?}, scale {:.3}, boundary {:?} r {:.3}",
        setup.master_q0.as_slice(),
        setup.operator.mapping.scale(),
        setup.operator.boundary.center(),
        setup.operator.boundary.radius()
    );
    let mut run = CoupledRun::new(setup, scenario(name)).unwrap();
    let handle0 = run.sim_master_mut().arm.tool_pose().translation.vector;
    let r0 = run.sim_master_mut().arm.tool_pose().rotation;
    let ticks = (run.scenario.duration / run.period).round() as usize;
    let (mut handle_max, mut tool_max) = (0.0f64, 0.0f64);
    let tool0 = run.slave_arm.tool_pose().translation.vector;
    for k in 0..ticks {
        run.step();
        let h = run.operator.master.status.handle_pose.translation.vector;
        let t = run.slave_arm.tool_pose().translation.vector;
        if k > 10 {
            handle_max = handle_max.max((h - handle0).norm());
        }
        tool_max = tool_max.max((t - tool0).norm());
        if k % 500 == 0 {
            if let Some(c) = run.last_command {
                let e = teleop_core::pose_error(&c.pose, &run.remote.controller.status.tool_pose);
                println!(
                    "  command vs tool: {:.4?} engaged {}",
                    e.as_slice(),
                    c.engaged
                );
            }
            let r = run.sim_master_mut().arm.tool_pose().rotation;
            let tool_r = run.slave_arm.tool_pose();
            println!(
                "  handle turned {:.3} rad; slave q {:.2?}; tool {:.3} m from the shoulder",
                (r0.inverse() * r).angle(),
                run.slave_arm.state.q.as_slice(),
                (tool_r.translation.vector - shoulder).norm()
            );
            println!(
                "t {:.2}: handle {:+.4?} tool {:+.4?} holding {} fault {:?}",
                run.time(),
                (h - handle0).as_slice(),
                (t - tool0).as_slice(),
                run.remote.controller.status.holding,
                run.remote.controller.status.fault
            );
        }
    }
    println!("handle moved up to {handle_max:.4} m, tool {tool_max:.4} m");
    println!("slave faults {:?}", run.remote.faults);
    println!(
        "slave arm {:?}, stopped {}, step {:?}",
        run.remote.arm,
        run.slave_arm.stopped,
        run.slave_arm.physics_step_limit()
    );
    println!("q {:.3?}", run.slave_arm.state.q.as_slice());
    let sum = run.finish();
    println!(
        "rms {:.2} mm max {:.2} mm contact {:.2} N saturated {} failure {:?}",
        sum.tracking_rms * 1e3,
        sum.tracking_max * 1e3,
        sum.contact_peak,
        sum.slave_saturated_ticks,
        sum.failure
    );
}
