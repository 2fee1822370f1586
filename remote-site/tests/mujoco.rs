//! The slave controllers on MuJoCo (feature `mujoco`), a plant they do not
//! model: the impedance slave tracks a circle in free motion as on the
//! project's simulator, and stiffness control's contact equilibrium is
//! eq. 5.23 with MuJoCo's effective wall stiffness, measured from MuJoCo's
//! own contact force and penetration.

use std::sync::Arc;

use nalgebra::{DVector, IsometryMatrix3, Translation3, Vector3};
use remote_site::controller::SlaveController;
use remote_site::lockstep::{default_slave, fixed, slave_home, SlaveRig};
use remote_site::{ControllerKind, RemoteConfig, SlaveReference};
use teleop_core::arm_io::{ArmIo, JointState};
use teleop_core::{Model, Twist};
use teleop_sim::mujoco::{MujocoArm, MujocoSettings};
use teleop_sim::Environment;

const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");

/// A controller and the MuJoCo slave on one clock (the lock-step harness's
/// tick, over [`ArmIo`]).
struct MujocoRig {
    arm: MujocoArm,
    controller: SlaveController,
    state: JointState,
    period: f64,
    time: f64,
}

impl MujocoRig {
    fn new(kind: ControllerKind, environment: &Environment) -> Self {
        let model: Arc<Model> = default_slave();
        let mut config = RemoteConfig::default();
        config.controller.kind = kind;
        let q0 = slave_home();
        let setup =
            remote_site::arm_setup::SlaveSetup::resolve(&model, &config, Some(&q0)).unwrap();
        let arm = MujocoArm::new(
            model.clone(),
            &std::fs::read_to_string(URDF).unwrap(),
            URDF,
            MujocoSettings {
                sensor_frame: Some(setup.sensor.clone()),
                ..Default::default()
            },
            environment,
            &q0,
            config.controller.period,
        )
        .unwrap();
        let period = config.controller.period;
        let mut controller = SlaveController::new(model.clone(), config, &q0).unwrap();
        // MuJoCo has the URDF's joint damping (and its zero friction).
        let fraction = controller.config.controller.friction_compensation;
        controller.friction = teleop_core::friction::FrictionModel {
            viscous: DVector::from_fn(model.nv(), |i, _| fraction * model.joints[i].damping),
            coulomb: DVector::from_fn(model.nv(), |i, _| fraction * model.joints[i].friction),
        };
        // As the lock-step harness: the wall test steps its reference on purpose.
        controller.reference_rate_checks = false;
        Self {
            arm,
            controller,
            state: JointState::zeros(model.nv()),
            period,
            time: 0.0,
        }
    }

    fn tick(&mut self, reference: Option<&SlaveReference>) {
        self.arm.read_state(&mut self.state).unwrap();
        let w = self.arm.read_wrist_wrench();
        let tau = self.controller.step(
            &self.state.q,
            &self.state.qd,
            w.as_ref(),
            reference,
            self.period,
        );
        self.arm.write_torques(tau).unwrap();
        self.arm.finish_tick(self.period);
        assert!(self.arm.failure().is_none(), "{:?}", self.arm.failure());
        self.time += self.period;
    }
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
    }
}

#[test]
fn the_impedance_slave_tracks_a_circle_on_mujoco_as_on_the_simulator() {
    let mut mj = MujocoRig::new(ControllerKind::Impedance, &Environment::default());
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
        mj.tick(Some(&r));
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
    let home = MujocoRig::new(ControllerKind::Stiffness, &Environment::default())
        .arm
        .tool_pose();
    let radius = MujocoSettings::default().tool_radius;
    for k_e in [2000.0, 10000.0] {
        let x_wall = home.translation.x + radius + 0.005; // tool surface 5 mm from the wall
        let env = Environment::wall([x_wall, 0.0, 0.0], [-1.0, 0.0, 0.0], k_e, 20.0);
        let mut r = MujocoRig::new(ControllerKind::Stiffness, &env);
        let target = shifted(&home, Vector3::new(0.025, 0.0, 0.0));
        for _ in 0..3000 {
            r.tick(Some(&fixed(target)));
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
