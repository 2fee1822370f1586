//! The map between the master's frame and the shared task frame (the slave's
//! base frame), and the clutch that re-indexes it.
//!
//! ```text
//! p_task = s R_map p_m + offset           R_task = R_map R_m R_index
//! v_task = s R_map v_m,  ω_task = R_map ω_m
//! f_m = σ R_mapᵀ f_task,  τ_m = σ R_mapᵀ τ_task        (report eq. 3.1, force scale σ)
//! ```
//! Engaging the clutch recomputes `offset` and `R_index` so that the mapped
//! master pose equals the slave's current pose: nothing jumps.

use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
use teleop_core::{Twist, Wrench};

use crate::config::MappingConfig;

/// Master ↔ task frame map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskMap {
    /// R_map: task_from_master rotation.
    pub rotation: Rotation3<f64>,
    /// s.
    pub position_scale: f64,
    /// σ.
    pub force_scale: f64,
    /// Position offset (task frame, m).
    pub offset: Vector3<f64>,
    /// Orientation index, right-multiplied (handle → tool alignment).
    pub index: Rotation3<f64>,
}

impl TaskMap {
    pub fn new(c: &MappingConfig) -> Self {
        Self {
            rotation: Rotation3::from_euler_angles(
                c.rotation_rpy[0],
                c.rotation_rpy[1],
                c.rotation_rpy[2],
            ),
            position_scale: c.scale(),
            force_scale: c.force_scale,
            offset: Vector3::zeros(),
            index: Rotation3::identity(),
        }
    }

    /// Re-indexes so that `master` maps onto `slave` (clutch engage).
    pub fn engage(&mut self, master: &IsometryMatrix3<f64>, slave: &IsometryMatrix3<f64>) {
        self.offset = slave.translation.vector
            - self.rotation * master.translation.vector * self.position_scale;
        self.index = (self.rotation * master.rotation).inverse() * slave.rotation;
    }

    pub fn pose_to_task(&self, m: &IsometryMatrix3<f64>) -> IsometryMatrix3<f64> {
        IsometryMatrix3::from_parts(
            Translation3::from(
                self.rotation * m.translation.vector * self.position_scale + self.offset,
            ),
            self.rotation * m.rotation * self.index,
        )
    }

    pub fn pose_to_master(&self, t: &IsometryMatrix3<f64>) -> IsometryMatrix3<f64> {
        let inv = self.rotation.inverse();
        IsometryMatrix3::from_parts(
            Translation3::from(inv * (t.translation.vector - self.offset) / self.position_scale),
            inv * t.rotation * self.index.inverse(),
        )
    }

    pub fn twist_to_task(&self, m: &Twist) -> Twist {
        Twist::new(
            self.rotation * m.linear * self.position_scale,
            self.rotation * m.angular,
        )
    }

    pub fn twist_to_master(&self, t: &Twist) -> Twist {
        let inv = self.rotation.inverse();
        Twist::new(inv * t.linear / self.position_scale, inv * t.angular)
    }

    /// σ-scaled wrench in the master frame (report eq. 3.1).
    pub fn wrench_to_master(&self, t: &Wrench) -> Wrench {
        let inv = self.rotation.inverse();
        Wrench::new(
            inv * t.force * self.force_scale,
            inv * t.torque * self.force_scale,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Unit;

    #[test]
    fn engage_maps_master_onto_slave_and_round_trips() {
        let mut map = TaskMap::new(&MappingConfig {
            rotation_rpy: [0.1, -0.2, 0.7],
            position_scale: Some(1.7),
            force_scale: 0.4,
        });
        let master = IsometryMatrix3::from_parts(
            Translation3::new(0.3, -0.1, 0.2),
            Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, 2.0, 0.5)), 0.8),
        );
        let slave = IsometryMatrix3::from_parts(
            Translation3::new(0.5, 0.2, 0.4),
            Rotation3::from_axis_angle(&Vector3::x_axis(), 3.0),
        );
        map.engage(&master, &slave);
        let t = map.pose_to_task(&master);
        assert!(teleop_core::pose_error(&slave, &t).norm() < 1e-12);
        assert!(teleop_core::pose_error(&master, &map.pose_to_master(&t)).norm() < 1e-12);
        // A master displacement maps scaled and rotated.
        let moved = IsometryMatrix3::from_parts(
            Translation3::from(master.translation.vector + Vector3::new(0.01, 0.0, 0.0)),
            master.rotation,
        );
        let dp = map.pose_to_task(&moved).translation.vector - t.translation.vector;
        assert!((dp - map.rotation * Vector3::new(0.017, 0.0, 0.0)).norm() < 1e-12);
        let tw = Twist::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(-0.1, 0.0, 0.4));
        assert!(
            (map.twist_to_master(&map.twist_to_task(&tw)).to_vector() - tw.to_vector()).norm()
                < 1e-12
        );
    }
}
