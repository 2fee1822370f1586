//! The remote site's bookkeeping, after each tick (copper's `postprocess`):
//! the run summary's figures, the plots and poses handed to the Rerun
//! logger. Nothing here feeds back into control.

use nalgebra::Vector3;
use teleop_core::arm_io::{ArmIo, JointState};
use teleop_core::Wrench;
use teleop_link::messages::SlaveState;
use teleop_site::site_loop::Tick;
use teleop_site::viz::{Arrow, Sample, Viz};

use crate::node::RemoteNode;
use crate::run::RunSummary;

/// The remote site's plots, by name.
#[derive(Clone, Copy, Debug, Default)]
pub struct RemotePlots {
    pub position_error_mm: f64,
    pub orientation_error_deg: f64,
    pub contact_force_n: f64,
    pub link_contact_force_n: f64,
    pub command_age_ms: f64,
    pub late_ticks: f64,
    pub rejected_messages: f64,
    pub holding: f64,
    pub passivity_observed_j: f64,
    pub passivity_energy_in_j: f64,
    pub passivity_energy_out_j: f64,
    pub passivity_yield_mm: f64,
    pub passivity_active: f64,
    pub tool_speed_mm_s: f64,
    pub joint_limit_potential: f64,
    pub elbow_tracking_potential: f64,
    pub elbow_error_mm: f64,
    pub elbow_obstacle_potential: f64,
    pub force_transmission_ratio: f64,
    pub velocity_transmission_ratio: f64,
}

impl RemotePlots {
    /// Each plot's path in the viewer and its value.
    pub fn pairs(&self) -> [(&'static str, f64); 20] {
        [
            ("tracking/position_error_mm", self.position_error_mm),
            ("tracking/orientation_error_deg", self.orientation_error_deg),
            ("forces/contact_force_n", self.contact_force_n),
            ("forces/link_contact_force_n", self.link_contact_force_n),
            ("link/command_age_ms", self.command_age_ms),
            ("link/late_ticks", self.late_ticks),
            ("link/rejected_messages", self.rejected_messages),
            ("link/holding", self.holding),
            ("passivity/passivity_observed_j", self.passivity_observed_j),
            (
                "passivity/passivity_energy_in_j",
                self.passivity_energy_in_j,
            ),
            (
                "passivity/passivity_energy_out_j",
                self.passivity_energy_out_j,
            ),
            ("passivity/passivity_yield_mm", self.passivity_yield_mm),
            ("passivity/passivity_active", self.passivity_active),
            ("tracking/tool_speed_mm_s", self.tool_speed_mm_s),
            (
                "redundancy/joint_limit_potential",
                self.joint_limit_potential,
            ),
            (
                "redundancy/elbow_tracking_potential",
                self.elbow_tracking_potential,
            ),
            ("redundancy/elbow_error_mm", self.elbow_error_mm),
            (
                "redundancy/elbow_obstacle_potential",
                self.elbow_obstacle_potential,
            ),
            (
                "redundancy/force_transmission_ratio",
                self.force_transmission_ratio,
            ),
            (
                "redundancy/velocity_transmission_ratio",
                self.velocity_transmission_ratio,
            ),
        ]
    }

    /// The plots' paths, in the logger's order.
    pub fn names() -> Vec<&'static str> {
        Self::default().pairs().iter().map(|(n, _)| *n).collect()
    }
}

fn norm3(v: &[f64]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// What the bookkeeping carries from tick to tick.
#[derive(Debug)]
pub struct Telemetry {
    pub summary: RunSummary,
    sample: Sample,
    viz_samples: u64,
    rejected_seen: u64,
    start_position: Option<Vector3<f64>>,
    /// The tool where the current hold began, and when (site time).
    hold_start: Option<(Vector3<f64>, f64)>,
    /// The tool once the current hold had stopped it.
    hold_settled: Option<Vector3<f64>>,
    hold_contact_start: f64,
    was_holding: bool,
    /// When the newest command was sent, on this site's clock.
    last_fresh: f64,
    /// The plant's moving bodies, read for the viewer.
    bodies: [nalgebra::IsometryMatrix3<f64>; teleop_site::viz::MAX_BODIES],
}

impl Telemetry {
    pub fn new(summary: RunSummary) -> Self {
        Self {
            summary,
            sample: Sample::default(),
            viz_samples: 0,
            rejected_seen: 0,
            start_position: None,
            hold_start: None,
            hold_settled: None,
            hold_contact_start: 0.0,
            was_holding: true,
            last_fresh: f64::NEG_INFINITY,
            bodies: [nalgebra::IsometryMatrix3::identity(); teleop_site::viz::MAX_BODIES],
        }
    }

    /// One tick's bookkeeping: `s` the state sent, `command_sent_here` the
    /// send time of a command that arrived this tick, `arm` the slave (its
    /// true contact wrench and moving bodies, where it knows them).
    pub fn observe(
        &mut self,
        tick: Tick,
        s: &SlaveState,
        node: &RemoteNode,
        state: &JointState,
        command_sent_here: Option<f64>,
        arm: &dyn ArmIo,
        late_ticks: u64,
        viz: &Viz,
        rejected: impl FnOnce() -> Option<u64>,
    ) {
        let (t, now) = (tick.t, tick.now);
        let contact = arm.contact_wrench();
        let links = arm.link_contact_force();
        let sum = &mut self.summary;
        if let Some(sent) = command_sent_here {
            self.last_fresh = sent;
        }
        let contact_n = contact.map_or(0.0, |w| w.force.norm());
        if !s.holding {
            sum.followed_command_age_max_s =
                sum.followed_command_age_max_s.max(node.command_age(now));
        }
        if let Some(c) = &mut sum.cut {
            c.tick(t, s.holding, contact_n);
        }
        sum.holding_ticks += s.holding as u64;
        sum.at_limit_ticks += node.controller.status.at_limit as u64;
        let p = s.pose.translation.vector;
        let start = *self.start_position.get_or_insert(p);
        if t < 1.0 {
            sum.start_displacement_max_m = sum.start_displacement_max_m.max((p - start).norm());
        }
        sum.displacement_max_m = sum.displacement_max_m.max((p - start).norm());
        if s.holding {
            if !self.was_holding {
                self.hold_contact_start = contact_n;
                if self.last_fresh.is_finite() {
                    sum.hold_reaction_max_s = sum.hold_reaction_max_s.max(now - self.last_fresh);
                }
            }
            sum.hold_contact_rise_max_n = sum
                .hold_contact_rise_max_n
                .max(contact_n - self.hold_contact_start);
            let (start_p, start_t) = *self.hold_start.get_or_insert((p, now));
            if now - start_t < 0.2 {
                sum.hold_stopping_max_m = sum.hold_stopping_max_m.max((p - start_p).norm());
            } else {
                let from = *self.hold_settled.get_or_insert(p);
                sum.hold_drift_max_m = sum.hold_drift_max_m.max((p - from).norm());
            }
        } else {
            self.hold_start = None;
            self.hold_settled = None;
        }
        self.was_holding = s.holding;
        sum.tool_speed_max = sum.tool_speed_max.max(s.twist.linear.norm());
        sum.passivity_offset_max_m = sum
            .passivity_offset_max_m
            .max(norm3(&node.passivity_offset));
        sum.contact_peak_n = sum.contact_peak_n.max(contact_n);
        if let Some(f) = links {
            sum.link_contact_peak_n = sum.link_contact_peak_n.max(f);
        }
        sum.final_tool_position = p.into();
        if viz.wants(t) {
            let moving = arm.moving_bodies(&mut self.bodies);
            self.log(
                t, now, s, node, state, contact, links, moving, late_ticks, viz, rejected,
            );
        }
    }

    /// Fills the logger's sample and hands it over (it never waits).
    fn log(
        &mut self,
        t: f64,
        now: f64,
        s: &SlaveState,
        node: &RemoteNode,
        state: &JointState,
        contact: Option<Wrench>,
        links: Option<f64>,
        moving: usize,
        late_ticks: u64,
        viz: &Viz,
        rejected: impl FnOnce() -> Option<u64>,
    ) {
        self.viz_samples += 1;
        if self.viz_samples % 20 == 1 {
            if let Some(r) = rejected() {
                self.rejected_seen = r;
            }
        }
        let sample = &mut self.sample;
        let status = &node.controller.status;
        sample.sim_time = t;
        sample.base = Some([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        for i in 0..state.q.len() {
            sample.q[i] = state.q[i];
        }
        let e = &status.pose_error;
        sample.target = (!s.holding).then(|| {
            let mut target = teleop_site::viz::pose7(&s.pose);
            for i in 0..3 {
                target[i] += e[i];
            }
            target
        });
        let f = contact.unwrap_or_default();
        let shown = f.force.norm() > 0.0;
        let origin: [f64; 3] = s.pose.translation.vector.into();
        sample.arrows[0] = Arrow {
            origin,
            vector: (f.force * 0.01).into(),
            shown,
        };
        sample.arrows[1] = Arrow {
            origin,
            vector: (f.torque * 0.1).into(),
            shown,
        };
        sample.elbow_target = node.elbow_target().map(|e| e.into());
        for (slot, pose) in sample.bodies.iter_mut().zip(&self.bodies[..moving]) {
            *slot = teleop_site::viz::pose7(pose);
        }
        let r = &node.controller.redundancy.values;
        let plots = RemotePlots {
            position_error_mm: 1e3 * norm3(&e.as_slice()[..3]),
            orientation_error_deg: norm3(&e.as_slice()[3..]).to_degrees(),
            contact_force_n: f.force.norm(),
            link_contact_force_n: links.unwrap_or(f64::NAN),
            command_age_ms: if self.last_fresh.is_finite() {
                1e3 * (now - self.last_fresh)
            } else {
                f64::NAN
            },
            late_ticks: late_ticks as f64,
            rejected_messages: self.rejected_seen as f64,
            holding: s.holding as u8 as f64,
            passivity_observed_j: node.passivity.observed(),
            passivity_energy_in_j: node.passivity.energy_in,
            passivity_energy_out_j: node.passivity.energy_out,
            passivity_yield_mm: 1e3 * norm3(&node.passivity_offset),
            passivity_active: s.passivity as u8 as f64,
            tool_speed_mm_s: 1e3 * s.twist.linear.norm(),
            joint_limit_potential: r.joint_limit_potential,
            elbow_tracking_potential: r.elbow_tracking_potential,
            elbow_error_mm: 1e3 * r.elbow_error,
            elbow_obstacle_potential: r.elbow_obstacle_potential,
            force_transmission_ratio: r.force_transmission_ratio,
            velocity_transmission_ratio: r.velocity_transmission_ratio,
        };
        for (slot, (_, v)) in sample.scalars.iter_mut().zip(plots.pairs()) {
            *slot = v;
        }
        viz.offer(sample);
    }
}
