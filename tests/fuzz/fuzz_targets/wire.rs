//! Any bytes through the three decoders; whatever they accept goes through
//! the site's own tick (`RemoteNode::tick` for master commands,
//! `OperatorNode::tick` for slave states) over a simulated arm: no panic,
//! every decoded field finite, finite torques.
#![no_main]

use std::sync::{Arc, Mutex, OnceLock};

use libfuzzer_sys::fuzz_target;
use nalgebra::DVector;
use teleop_link::wire::{decode_info, decode_master, decode_slave};
use teleop_core::arm_io::JointState;
use teleop_core::{ChainSpec, Model};
use teleop_link::stream_filter::Arrival;
use teleop_sim::{Environment, SimArm};

struct Sites {
    remote: remote_site::node::RemoteNode,
    operator: operator_site::OperatorNode,
    slave_arm: SimArm,
    master_arm: operator_site::MasterIo<SimArm>,
    slave_state: JointState,
    now: f64,
}

fn repo(p: &str) -> String {
    format!("{}/../../{p}", env!("CARGO_MANIFEST_DIR"))
}

fn sites() -> &'static Mutex<Sites> {
    static S: OnceLock<Mutex<Sites>> = OnceLock::new();
    S.get_or_init(|| {
        let slave = Arc::new(
            Model::from_urdf_file(repo("robots/slave7.urdf"), &ChainSpec::default()).unwrap(),
        );
        let master = Arc::new(
            Model::from_urdf_file(repo("robots/master6.urdf"), &ChainSpec::default()).unwrap(),
        );
        let slave_q = remote_site::lockstep::slave_home();
        let master_q = master.neutral_configuration();
        let rc = remote_site::RemoteConfig::default();
        let remote = remote_site::node::RemoteNode::new(slave, rc, &slave_q).unwrap();
        let k: [f64; 6] = remote.controller.setup.gains.impedance.stiffness;
        let d: [f64; 6] = remote.controller.setup.gains.impedance.damping;
        let operator =
            operator_site::OperatorNode::new(master.clone(), Default::default(), &k, &d).unwrap();
        let arm = |m: &Arc<Model>, q: &DVector<f64>| {
            SimArm::new(m.clone(), Default::default(), Environment::default(), q).unwrap()
        };
        Mutex::new(Sites {
            slave_arm: arm(&remote.controller.model, &slave_q),
            master_arm: operator_site::MasterIo::arm(arm(&master, &master_q), master_q.len()),
            slave_state: JointState::zeros(slave_q.len()),
            remote,
            operator,
            now: 0.0,
        })
    })
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fuzz_target!(|data: &[u8]| {
    let mut s = sites().lock().unwrap();
    s.now += 0.001;
    let now = s.now;
    if let Ok(m) = decode_master(data) {
        assert!(m.time.is_finite() && m.energy_in.is_finite());
        assert!(
            finite(m.pose.translation.vector.as_slice())
                && finite(m.pose.rotation.matrix().as_slice())
        );
        assert!(finite(&m.twist.to_vector().as_slice()));
        let s = &mut *s;
        let arrival = Arrival { msg: m, at: now, age: 0.0 };
        s.remote
            .tick(now, Some(&arrival), &mut s.slave_arm, &mut s.slave_state);
        assert!(
            finite(s.remote.controller.tau.as_slice()),
            "non-finite slave torque"
        );
    }
    if let Ok(st) = decode_slave(data) {
        assert!(st.time.is_finite() && st.last_master_time.is_finite() && st.energy_in.is_finite());
        assert!(
            finite(st.pose.translation.vector.as_slice())
                && finite(st.pose.rotation.matrix().as_slice())
        );
        assert!(
            finite(st.wrench.to_vector().as_slice()) && finite(st.twist.to_vector().as_slice())
        );
        let s = &mut *s;
        let arrival = Arrival { msg: st, at: now, age: 0.0 };
        s.operator.tick(now, Some(&arrival), &mut s.master_arm);
        assert!(
            finite(s.operator.master.tau.as_slice()),
            "non-finite master torque"
        );
    }
    if let Ok(i) = decode_info(data) {
        assert!(
            finite(i.stiffness.as_slice())
                && finite(i.damping.as_slice())
                && finite(i.inertia.as_slice())
        );
        assert!(finite(i.start_pose.translation.vector.as_slice()));
    }
});
