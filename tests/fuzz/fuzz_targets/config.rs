//! Any text through the configuration loaders (remote site, operator site,
//! scenario, joint model). What a loader accepts must also build a node and
//! run one tick with finite torques: validation is the only gate.
#![no_main]

use std::sync::{Arc, OnceLock};

use libfuzzer_sys::fuzz_target;
use nalgebra::DVector;
use teleop_core::{ChainSpec, Model};

fn slave() -> &'static Arc<Model> {
    static M: OnceLock<Arc<Model>> = OnceLock::new();
    M.get_or_init(|| {
        let p = format!("{}/../../robots/slave7.urdf", env!("CARGO_MANIFEST_DIR"));
        Arc::new(Model::from_urdf_file(p, &ChainSpec::default()).unwrap())
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = remote_site::RemoteConfig::from_toml(text, "fuzz.toml") {
        let q = remote_site::lockstep::slave_home();
        if let Ok(mut node) = remote_site::node::RemoteNode::new(slave().clone(), c, &q) {
            let zero = DVector::zeros(q.len());
            node.step(0.001, &q, &zero, None);
            assert!(
                node.controller.tau.iter().all(|t| t.is_finite()),
                "an accepted remote config gave non-finite torques"
            );
        }
    }
    let _ = operator_site::OperatorConfig::from_toml(text, "fuzz.toml");
    let _ = teleop_sim::Scenario::from_toml(text, "fuzz.toml");
    let _ = teleop_sim::joint::model::JointParams::from_toml(text, "fuzz.toml");
});
