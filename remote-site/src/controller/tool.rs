//! The tool below the wrist sensor: its mass properties, the environment's
//! wrench with the tool's weight removed, and its inertia about the tool
//! point (what the sensor sees of the tool's own motion).

use nalgebra::{Vector3, Vector6};
use teleop_core::arm_io::WristWrench;
use teleop_core::kinematics::frame_pose;
use teleop_core::spatial::Inertia;
use teleop_core::Model;

use super::SlaveController;

/// The tool below the wrist sensor: the body it rides on, and its mass
/// properties in that body's frame about its centre of mass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct ToolBody {
    pub(super) body: usize,
    pub(super) mass: f64,
    pub(super) com: Vector3<f64>,
    pub(super) about_com: nalgebra::Matrix3<f64>,
}

impl ToolBody {
    /// The links after the sensor frame on its body (`Model::distal_inertia`);
    /// nothing without a sensor.
    pub(super) fn new(model: &Model, sensor_frame: Option<usize>) -> Self {
        let inertia = sensor_frame
            .map(|f| model.distal_inertia(f))
            .unwrap_or(Inertia::ZERO);
        Self {
            body: sensor_frame.and_then(|f| model.frames[f].body).unwrap_or(0),
            mass: inertia.mass,
            com: inertia.com(),
            about_com: inertia.rotational_about_com(),
        }
    }
}

impl SlaveController {
    /// F_s in the base frame about the tool centre, from a sensor reading,
    /// with the static weight of the tool below the sensor removed:
    /// the sensor sees W_env plus the tool's weight (sim::ft_sensor), so
    /// W_env = W_sensor − W_weight. None if the reading is unusable.
    pub(super) fn environment_wrench(
        &self,
        model: &Model,
        frame: usize,
        w: &WristWrench,
    ) -> Option<Vector6<f64>> {
        let ws = w.wrench_in_sensor;
        let safety = &self.config.safety;
        if !ws.is_finite()
            || ws.force.norm() > safety.max_wrench_force
            || ws.torque.norm() > safety.max_wrench_torque
        {
            return None;
        }
        let base_from_sensor = frame_pose(model, &self.data, frame);
        let r = base_from_sensor.rotation;
        let s = base_from_sensor.translation.vector;
        let f = r * ws.force;
        let tau_s = r * ws.torque; // about the sensor origin
                                   // Tool weight: force m g at the tool's centre of mass c (base frame).
        let x_body = &self.data.base_from_body[self.tool.body];
        let c = x_body * nalgebra::Point3::from(self.tool.com);
        let weight = model.gravity * self.tool.mass;
        let f_env = f - weight;
        let tau_env_about_s = tau_s - (c.coords - s).cross(&weight);
        // Moment about the tool centre.
        let p = self.data.base_from_tip.translation.vector;
        let tau_env = tau_env_about_s - (p - s).cross(&f_env);
        Some(Vector6::new(
            f_env.x, f_env.y, f_env.z, tau_env.x, tau_env.y, tau_env.z,
        ))
    }

    /// The tool's spatial inertia about the tool point and its velocity
    /// terms, so that the inertial wrench the sensor sees is
    /// I_t ẍ + b (ẍ the tool's classical acceleration, task order), into
    /// `tool_about_tip` and `tool_bias`.
    ///
    /// With R, t the pose of the tool's body, c = R c_b + t its centre of
    /// mass, r = c − p its offset from the tool point p and I_c = R I_c,b Rᵀ:
    /// ```text
    /// I_t = [ m 1     −[m r]× ]      b = I_p (−ω × v, 0) + V ×* I_p V,   V = (ω, v)
    ///       [ [m r]×   I_p    ]      I_p = I_c + m (|r|² 1 − r rᵀ)
    /// ```
    /// (task order, linear rows first; b in the spatial algebra's (angular,
    /// linear) order, returned in task order).
    pub(super) fn update_tool_inertia(&mut self, xd: &Vector6<f64>) {
        let tool = &self.tool;
        let x = &self.data.base_from_body[tool.body];
        let r = x.rotation.matrix();
        let offset =
            r * tool.com + x.translation.vector - self.data.base_from_tip.translation.vector;
        let about_p = r * tool.about_com * r.transpose()
            + teleop_core::spatial::parallel_axis(tool.mass, &offset);
        let ip = Inertia {
            mass: tool.mass,
            first_moment: offset * tool.mass,
            rotational: about_p,
        };
        self.tool_about_tip = ip;
        let twist = teleop_core::spatial::Motion::from_task_vector(xd);
        let mut b = ip.mul_motion(&teleop_core::spatial::Motion::new(
            Vector3::zeros(),
            -twist.angular.cross(&twist.linear),
        ));
        b.add_assign(&twist.cross_force(&ip.mul_motion(&twist)));
        self.tool_bias = b.to_task_vector();
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{DVector, Matrix6};

    use super::*;
    use crate::config::RemoteConfig;
    use crate::controller::jacobian_times;

    /// The tool's inertia about the tool point and its velocity wrench
    /// against the spatial algebra's parametric transforms
    /// (`Inertia::transformed`, `from_com`, `to_matrix`, `mul_motion`),
    /// at several configurations and speeds.
    #[test]
    fn tool_inertia_matches_the_spatial_algebra() {
        let model = crate::lockstep::default_slave();
        let q0 = crate::lockstep::slave_home();
        let mut ctl = SlaveController::new(model.clone(), RemoteConfig::default(), &q0).unwrap();
        let frame = ctl
            .sensor_frame
            .expect("the default slave has a wrist sensor");
        let inertia = model.distal_inertia(frame);
        for k in 0..6 {
            let q = &q0 + DVector::from_fn(7, |i, _| 0.4 * ((i + 3 * k) as f64).sin());
            let qd = DVector::from_fn(7, |i, _| 0.8 * ((i * k + 1) as f64).cos());
            ctl.step(&q, &qd, None, None, 0.001);
            let x = ctl.data.base_from_body[model.frames[frame].body.unwrap()];
            let ib = inertia.transformed(x.rotation.matrix(), &x.translation.vector);
            let p = ctl.data.base_from_tip.translation.vector;
            let ip = Inertia::from_com(ib.mass, &(ib.com() - p), &ib.rotational_about_com());
            let m = ip.to_matrix();
            let task_order =
                |m: Matrix6<f64>| Matrix6::from_fn(|r, c| m[((r + 3) % 6, (c + 3) % 6)]);
            let expected = task_order(m);
            let got = task_order(ctl.tool_about_tip.to_matrix());
            let xd = jacobian_times(&ctl.data.jacobian, &qd);
            let twist = teleop_core::spatial::Motion::new(
                xd.fixed_rows::<3>(3).into(),
                xd.fixed_rows::<3>(0).into(),
            );
            let centripetal = teleop_core::spatial::Motion::new(
                Vector3::zeros(),
                -twist.angular.cross(&twist.linear),
            );
            let b = ip.mul_motion(&centripetal).to_vector()
                + twist.cross_force(&ip.mul_motion(&twist)).to_vector();
            let expected_bias = Vector6::from_fn(|r, _| b[(r + 3) % 6]);
            assert!(
                m.fixed_view::<3, 3>(0, 3).amax() > 1e-3,
                "the tool's centre of mass is off the tool point"
            );
            assert!(
                expected_bias.amax() > 1e-4,
                "the tool moves: {expected_bias}"
            );
            assert!((got - expected).amax() < 1e-12, "{}", got - expected);
            assert!(
                (ctl.tool_bias - expected_bias).amax() < 1e-12,
                "{}",
                ctl.tool_bias - expected_bias
            );
        }
    }
}
