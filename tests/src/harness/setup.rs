//! How a lock-step run is built: the pair of arms, their configurations,
//! the delay and the faults.

use std::sync::Arc;

use nalgebra::DVector;
use operator_site::OperatorConfig;
use remote_site::RemoteConfig;
use teleop_core::{Data, Model};
use teleop_link::delay::DelaySettings;
use teleop_link::site_clock::LinkFaults;

use crate::{load, master_home, repo};

/// How to build a run.
#[derive(Clone, Debug)]
pub struct Setup {
    pub master: Arc<Model>,
    pub slave: Arc<Model>,
    pub master_q0: DVector<f64>,
    pub slave_q0: DVector<f64>,
    pub operator: OperatorConfig,
    pub remote: RemoteConfig,
    /// Replace the master gains (unchecked) to break eq. 3.15 on purpose.
    pub master_gains: Option<([f64; 6], [f64; 6])>,
    /// Delay, jitter and loss inserted in each receive path (the remote's seed + 1 for the other way).
    pub delay: DelaySettings,
    /// Each site's clock offset and drift, and a cut of what it receives.
    pub operator_faults: LinkFaults,
    pub remote_faults: LinkFaults,
}

impl Setup {
    /// The default pair: master6 → slave7, shipped configurations.
    pub fn default_pair() -> Self {
        Self {
            master: load("robots/master6.urdf"),
            slave: load("robots/slave7.urdf"),
            master_q0: master_home(),
            slave_q0: remote_site::lockstep::slave_home(),
            operator: OperatorConfig::from_file(&repo().join("config/operator.toml"))
                .expect("config/operator.toml"),
            remote: RemoteConfig::from_file(&repo().join("config/remote.toml"))
                .expect("config/remote.toml"),
            master_gains: None,
            delay: DelaySettings::default(),
            operator_faults: LinkFaults::default(),
            remote_faults: LinkFaults::default(),
        }
    }

    /// Any pair with the shipped configurations and nothing tuned: each
    /// start, the slave's elbow, sensor and gains, the scale and the
    /// boundary chosen from the two arms as the programs choose them.
    pub fn from_arms(master: Arc<Model>, slave: Arc<Model>) -> Result<Self, String> {
        let mut operator = OperatorConfig::from_file(&repo().join("config/operator.toml"))
            .map_err(|e| e.to_string())?;
        let remote = RemoteConfig::from_file(&repo().join("config/remote.toml"))
            .map_err(|e| e.to_string())?;
        let slave_setup = remote_site::arm_setup::SlaveSetup::resolve(&slave, &remote, None)
            .and_then(|s| s.check_start(&slave, &remote).map(|()| s))
            .map_err(|e| format!("slave {}: {e}", slave.name))?;
        let master_arm = operator_site::arm_setup::MasterArm::resolve(&master, &operator)
            .map_err(|e| format!("master {}: {e}", master.name))?;
        let mut data = Data::new(&slave);
        teleop_core::kinematics::forward_kinematics(&slave, &mut data, &slave_setup.start);
        let geometry = operator_site::arm_setup::SlaveGeometry {
            workspace: slave_setup.workspace,
            tool_start: data.base_from_tip.translation.vector,
            follow_center: slave_setup.follow_center,
            follow_radius: slave_setup.follow_radius,
        };
        operator_site::arm_setup::map_to_slave(
            &mut operator,
            &master_arm.workspace,
            Some(&geometry),
        );
        operator_site::arm_setup::check_engageable(&operator, &geometry)
            .map_err(|e| format!("operator: {e}"))?;
        let g = &slave_setup.gains.impedance;
        operator_site::arm_setup::limit_alpha(
            &mut operator,
            &master,
            &master_arm.start,
            &g.stiffness,
            &g.damping,
        );
        Ok(Self {
            master,
            slave,
            master_q0: master_arm.start,
            slave_q0: slave_setup.start,
            operator,
            remote,
            master_gains: None,
            delay: DelaySettings::default(),
            operator_faults: LinkFaults::default(),
            remote_faults: LinkFaults::default(),
        })
    }

    /// The slave arm used as its own master (identical kinematics), scale 1.
    pub fn identical_pair() -> Self {
        let mut s = Self::default_pair();
        s.master = s.slave.clone();
        s.master_q0 = s.slave_q0.clone();
        s.operator.mapping.position_scale = Some(1.0);
        s.operator.boundary.stiffness = 300.0;
        s
    }
}
