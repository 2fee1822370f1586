//! The slave controllers on MuJoCo (feature `mujoco`), a plant they do not
//! model: the impedance slave tracks a circle in free motion as on the
//! project's simulator; stiffness control's contact equilibrium is eq. 5.23
//! with MuJoCo's effective wall stiffness, measured from MuJoCo's own
//! contact force and penetration; the slave pushes a box and rests with its
//! elbow on an obstacle; Table 2's stiffness and coupling give the
//! simulator's verdicts; the tick allocates nothing.

use nalgebra::{IsometryMatrix3, Translation3, Vector3};
use remote_site::lockstep::{default_mujoco_rig, default_slave, fixed, slave_home, SlaveRig};
use remote_site::{ControllerKind, RemoteConfig, SlaveReference};
use teleop_core::arm_io::ArmIo;
use teleop_core::Twist;
use teleop_sim::mujoco::{MujocoArm, MujocoSettings};
use teleop_sim::Environment;

const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");

/// A controller and the MuJoCo slave on one clock: the lock-step harness
/// on MuJoCo, the slave's sensor at the link its setup chose.
type MujocoRig = SlaveRig<MujocoArm>;

/// One tick; MuJoCo must not have diverged.
fn step(r: &mut MujocoRig, reference: &SlaveReference) {
    r.tick(Some(reference));
    assert!(r.arm.failure().is_none(), "{:?}", r.arm.failure());
}

fn shifted(pose: &IsometryMatrix3<f64>, d: Vector3<f64>) -> IsometryMatrix3<f64> {
    IsometryMatrix3::from_parts(
        Translation3::from(pose.translation.vector + d),
        pose.rotation,
    )
}

/// A 3 cm circle in the y–z plane at 0.5 Hz around `home`, after a 0.5 s ramp-in.
fn circle(home: &IsometryMatrix3<f64>, t: f64) -> SlaveReference {
    let (r, w) = (0.03, std::f64::consts::PI);
    let a = (t / 0.5).min(1.0);
    let p = Vector3::new(0.0, r * (w * t).sin(), r * ((w * t).cos() - 1.0)) * a;
    let v = Vector3::new(0.0, r * w * (w * t).cos(), -r * w * (w * t).sin()) * a;
    SlaveReference {
        pose: shifted(home, p),
        twist: Twist::new(v, Vector3::zeros()),
        elbow: None,
        time: t,
        received: t,
    }
}

#[test]
fn the_impedance_slave_tracks_a_circle_on_mujoco_as_on_the_simulator() {
    let mut mj = default_mujoco_rig(ControllerKind::Impedance, &Environment::default());
    let home = mj.arm.tool_pose();
    let mut sim = SlaveRig::new(
        default_slave(),
        RemoteConfig::default(),
        ControllerKind::Impedance,
        &slave_home(),
        Environment::default(),
    )
    .unwrap();
    let (mut e_mj, mut e_sim, mut n) = (0.0, 0.0, 0.0);
    let mut worst: f64 = 0.0;
    for k in 0..4000 {
        let t = k as f64 * mj.period;
        let r = circle(&home, t);
        step(&mut mj, &r);
        sim.tick(Some(&r));
        if t > 1.0 {
            let a = (mj.arm.tool_pose().translation.vector - r.pose.translation.vector).norm();
            let b = (sim.arm.tool_pose().translation.vector - r.pose.translation.vector).norm();
            e_mj += a * a;
            e_sim += b * b;
            n += 1.0;
            worst = worst.max(a);
        }
    }
    let (rms_mj, rms_sim) = ((e_mj / n).sqrt(), (e_sim / n).sqrt());
    println!(
        "circle: rms {rms_mj:.5} m on MuJoCo, {rms_sim:.5} m on the simulator; worst {worst:.5} m"
    );
    assert!(
        rms_mj < 2e-3 && worst < 4e-3,
        "MuJoCo: rms {rms_mj}, worst {worst}"
    );
    assert!(
        (rms_mj - rms_sim).abs() < 0.25 * rms_sim,
        "the two plants: {rms_mj} vs {rms_sim} m"
    );
}

#[test]
fn stiffness_control_contact_equilibrium_is_eq_5_23_with_mujocos_measured_wall() {
    // x = (K_ps x_m + K_E x_E) / (K_ps + K_E) along the wall's normal
    // (report eq. 5.23), K_E the wall's stiffness as MuJoCo renders it:
    // its contact force over the tool's penetration, both MuJoCo's.
    let k_ps = 1000.0;
    let home = default_mujoco_rig(ControllerKind::Stiffness, &Environment::default())
        .arm
        .tool_pose();
    let radius = MujocoSettings::default().tool_radius;
    for k_e in [2000.0, 10000.0] {
        let x_wall = home.translation.x + radius + 0.005; // tool surface 5 mm from the wall
        let env = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], k_e, 20.0);
        let mut r = default_mujoco_rig(ControllerKind::Stiffness, &env);
        let target = shifted(&home, Vector3::new(0.025, 0.0, 0.0));
        for _ in 0..3000 {
            step(&mut r, &fixed(target));
        }
        let x = r.arm.tool_pose().translation.x;
        let (_, contact) = r.arm.contact_forces();
        let x_e = x_wall - radius; // the tool centre at the wall's surface
        let measured = contact.x.abs() / (x - x_e);
        let x_m = target.translation.x;
        let expected = (k_ps * x_m + measured * x_e) / (k_ps + measured);
        println!(
            "K_E {k_e}: MuJoCo renders {measured:.0} N/m; x {x:.6}, eq. 5.23 {expected:.6}, contact {:.3} N",
            contact.x
        );
        assert!(contact.x < -1.0, "the wall pushes back: {contact}");
        assert!(
            (x - expected).abs() < 2e-4,
            "K_E {k_e}: x {x} vs eq. 5.23 {expected}"
        );
        // The slave's tip stiffness on a plant it does not model: F = K_ps (x_m − x).
        let f = k_ps * (x_m - x);
        assert!(
            (f - contact.x.abs()).abs() < 0.03 * f,
            "K_ps (x_m − x) = {f} N against MuJoCo's {} N",
            contact.x.abs()
        );
    }
}

/// A reference that moves the tool by `d` from `home` over `seconds`, then holds.
fn ramp(home: &IsometryMatrix3<f64>, d: Vector3<f64>, seconds: f64, t: f64) -> SlaveReference {
    let s = (t / seconds).min(1.0);
    SlaveReference {
        pose: shifted(home, d * s),
        twist: Twist::new(
            if t < seconds {
                d / seconds
            } else {
                Vector3::zeros()
            },
            Vector3::zeros(),
        ),
        elbow: None,
        time: t,
        received: t,
    }
}

#[test]
fn the_impedance_slave_pushes_a_box_along_a_table() {
    use teleop_sim::environment::{SceneBody, SceneBodyKind};
    let home = default_mujoco_rig(ControllerKind::Impedance, &Environment::default())
        .arm
        .tool_pose();
    let p = home.translation.vector;
    // A table 4 cm under the tool's centre, a 6 cm box on it 3.5 cm ahead of the tool along +x.
    let top = p.z - 0.04;
    let env = Environment {
        obstacles: Vec::new(),
        bodies: vec![
            SceneBody {
                kind: SceneBodyKind::Block,
                center: [p.x + 0.1, p.y, top - 0.02],
                size: [0.25, 0.2, 0.02],
                mass: 1.0,
                friction: 0.3,
            },
            SceneBody {
                kind: SceneBodyKind::Box,
                center: [p.x + 0.015 + 0.035 + 0.03, p.y, top + 0.03],
                size: [0.03; 3],
                mass: 0.3,
                friction: 0.3,
            },
        ],
    };
    let mut r = default_mujoco_rig(ControllerKind::Impedance, &env);
    let start = r.arm.scene_body_pose(1).unwrap().translation.vector;
    let mut touched: f64 = 0.0;
    for k in 0..4000 {
        let t = k as f64 * r.period;
        step(&mut r, &ramp(&home, Vector3::new(0.15, 0.0, 0.0), 3.0, t));
        touched = touched.max(r.arm.contact_forces().0.norm());
    }
    let end = r.arm.scene_body_pose(1).unwrap().translation.vector;
    let moved = end - start;
    println!("box moved {moved:?} m, largest push {touched:.2} N");
    assert!(touched > 0.5, "the arm never touched the box: {touched} N");
    assert!(moved.x > 0.08, "the box moved {} m along x", moved.x);
    assert!(
        moved.y.abs() < 0.02 && moved.z.abs() < 0.01,
        "the box slid off its line or left the table: {moved:?}"
    );
}

#[test]
fn the_slave_stays_stable_when_its_elbow_meets_an_obstacle() {
    use teleop_sim::environment::{SceneBody, SceneBodyKind};
    // Where the elbow goes in free motion: the tool 12 cm towards the base.
    let d = Vector3::new(-0.12, 0.0, 0.0);
    let mut free = default_mujoco_rig(ControllerKind::Impedance, &Environment::default());
    let home = free.arm.tool_pose();
    let elbow = free.arm.body_index("slave_elbow").unwrap();
    let e0 = free.arm.body_pose(elbow).translation.vector;
    for k in 0..3000 {
        let t = k as f64 * free.period;
        step(&mut free, &ramp(&home, d, 2.0, t));
    }
    let e1 = free.arm.body_pose(elbow).translation.vector;
    let path = e1 - e0;
    assert!(path.norm() > 0.02, "the elbow moved only {} m", path.norm());
    // A 4 cm sphere the elbow's capsules meet three quarters along that path.
    let radius = 0.04;
    let link = MujocoSettings::default().link_radius;
    let center = e0 + path * 0.75 + path.normalize() * (link + radius);
    let env = Environment {
        obstacles: Vec::new(),
        bodies: vec![SceneBody {
            kind: SceneBodyKind::Sphere,
            center: center.into(),
            size: [radius, 0.0, 0.0],
            mass: 1.0,
            friction: 0.5,
        }],
    };
    let mut r = default_mujoco_rig(ControllerKind::Impedance, &env);
    let (mut on_links, mut speed_end, mut at_rest): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..4000 {
        let t = k as f64 * r.period;
        step(&mut r, &ramp(&home, d, 2.0, t));
        let (all, tool) = r.arm.contact_forces();
        on_links = on_links.max((all - tool).norm());
        at_rest = (all - tool).norm();
        if t > 3.8 {
            speed_end = speed_end.max(r.sample().qd.norm());
        }
    }
    let e = (r.arm.tool_pose().translation.vector - (home.translation.vector + d)).norm();
    println!(
        "elbow obstacle: largest push on the links {on_links:.2} N ({at_rest:.2} N at rest), joint speed at the end {speed_end:.5} rad/s, tool off its target {e:.4} m; status {:?}",
        (r.controller.status.holding, r.controller.status.fault, r.controller.status.stop)
    );
    assert!(
        at_rest > 1.0,
        "the elbow left the obstacle: {at_rest} N at the end"
    );
    assert!(
        !r.controller.status.holding,
        "the slave gave up and holds: {:?}",
        r.controller.status.fault
    );
    assert!(
        on_links > 1.0,
        "the elbow never met the obstacle: {on_links} N"
    );
    assert!(
        speed_end < 1e-2,
        "still moving at the end: {speed_end} rad/s"
    );
    assert!(e < 0.015, "the tool ended {e} m from its target");
}

/// The remote tick on the MuJoCo plant (the controller's step, MuJoCo's
/// steps, the sensor, the contact wrench the summaries read) allocates
/// nothing after start, in contact with a wall.
#[test]
fn the_tick_on_mujoco_does_not_allocate() {
    let radius = MujocoSettings::default().tool_radius;
    let home = default_mujoco_rig(ControllerKind::Impedance, &Environment::default())
        .arm
        .tool_pose();
    let x_wall = home.translation.x + radius + 0.005;
    let env = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], 5000.0, 20.0);
    let mut r = default_mujoco_rig(ControllerKind::Impedance, &env);
    let target = fixed(shifted(&home, Vector3::new(0.02, 0.0, 0.0)));
    for _ in 0..10 {
        step(&mut r, &target);
    }
    let mut contact = 0.0;
    let info = allocation_counter::measure(|| {
        for _ in 0..1000 {
            step(&mut r, &target);
            contact = r.arm.contact_wrench().unwrap().force.norm();
        }
    });
    assert!(contact > 1.0, "in contact: {contact} N");
    assert_eq!(info.count_total, 0, "{info:?}");
}

/// Table 2's stiffness and coupling columns on MuJoCo (`remote-site table2
/// --driver mujoco`), shortened to 4 configurations: the same
/// configurations, gains and probes as on the simulator, the same verdicts.
#[test]
fn table2_stiffness_and_coupling_on_mujoco_give_the_simulators_verdicts() {
    use remote_site::table2::{config_for, mujoco_row, plant_row, rig, spread_configurations};
    let model = default_slave();
    let cfg = config_for(&model);
    let configs = spread_configurations(&model, 4, 2);
    let urdf = remote_site::table2::UrdfText {
        text: std::fs::read_to_string(URDF).unwrap(),
        origin: URDF.to_string(),
    };
    let mut rows = Vec::new();
    for kind in ControllerKind::ALL {
        let sim = plant_row(&configs, |q| Ok(rig(&model, &cfg, kind, q))).unwrap();
        let mj = mujoco_row(&model, &urdf, &cfg, kind, &configs).unwrap();
        println!(
            "{:<18} stiffness_cv {:.4} (simulator {:.4}), coupling {:.4} (simulator {:.4})",
            kind.name(),
            mj.stiffness_cv,
            sim.stiffness_cv,
            mj.coupling,
            sim.coupling
        );
        // Each column within 5 % of the simulator's (plus a floor for the
        // columns near zero): the same arm, gains and probes on two engines.
        assert!(
            (mj.stiffness_cv - sim.stiffness_cv).abs() <= 0.05 * sim.stiffness_cv + 0.002,
            "{kind:?}: stiffness_cv {} vs {}",
            mj.stiffness_cv,
            sim.stiffness_cv
        );
        assert!(
            (mj.coupling - sim.coupling).abs() <= 0.05 * sim.coupling + 0.01,
            "{kind:?}: coupling {} vs {}",
            mj.coupling,
            sim.coupling
        );
        rows.push((kind, mj.stiffness_cv, mj.coupling));
    }
    // Table 2's verdicts, as `tests/table2.rs` asserts them on the simulator.
    let broken = remote_site::table2::broken_verdicts(&rows);
    assert!(broken.is_empty(), "on MuJoCo: {broken:?}");
}
