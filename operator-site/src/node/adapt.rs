//! The node's side of adaptive impedance (report §3.3): the layer built
//! for the slave's gains and the remote's bounds, its tick, and the
//! master's coupling following the gains the remote acknowledged.

use teleop_core::arm_io::WristWrench;
use teleop_link::messages::{GainBounds, MasterCommand};

use super::OperatorNode;
use crate::config::gains_from_alpha;
use crate::master::adaptive::{AdaptiveState, CouplingNow, HandleNow};
use crate::master::coupling::in_master_axes;

impl OperatorNode {
    /// The adaptive layer for a slave with these gains (None when off).
    pub(super) fn adaptive_for(&self, k: &[f64; 6], d: &[f64; 6]) -> Option<AdaptiveState> {
        AdaptiveState::new(
            &self.config.adaptive,
            self.config.period.0,
            k,
            d,
            &self.gain_bounds,
        )
    }

    /// The remote's bounds on gain requests (its session-start answer): the
    /// adaptive schedule asks only for what the remote takes.
    pub fn set_gain_bounds(&mut self, bounds: &GainBounds) {
        if let Some(a) = &mut self.adaptive {
            a.scheduler = a.scheduler.clone().bounded_by(bounds);
        }
        self.gain_bounds = *bounds;
    }

    /// The master's coupling for the slave gains `k`, `d` (task axes) with
    /// the α checked at session start (eq. 3.15), without the check's
    /// allocations: the acknowledged gains of adaptive impedance.
    pub(super) fn match_slave_gains(&mut self, k: &[f64; 6], d: &[f64; 6]) {
        let s = self.config.mapping.scale();
        let rotation = &self.map.rotation;
        if let (Ok(k_m), Ok(d_m)) = (in_master_axes(rotation, k), in_master_axes(rotation, d)) {
            let (km, dm) = gains_from_alpha(self.coupling.alpha, &k_m, &d_m, s);
            self.master.stiffness = km;
            self.master.damping = dm;
            self.coupling.stiffness = km;
            self.coupling.damping = dm;
        }
    }

    /// The adaptive layer's tick ([`crate::master::adaptive`]): the hand's
    /// wrench on the handle into the estimator, the dither onto the
    /// torques (τ += J_vᵀ f_d), the dither's tones notched out of the
    /// command and the slave's motion at them measured, and in `apply` mode
    /// the request put in the command (the master's gains follow the
    /// remote's echo; an unanswered request falls back).
    pub(super) fn adapt(
        &mut self,
        now: f64,
        wrist: Option<&WristWrench>,
        command: &mut MasterCommand,
    ) {
        let Some(a) = self.adaptive.as_mut() else {
            return;
        };
        let st = self.master.status;
        let Some(w) = wrist else {
            if !a.no_sensor {
                tracing::warn!(
                    "adaptive impedance: the master reports no handle wrench (no F/T sensor at the handle); nothing is estimated"
                );
                a.no_sensor = true;
            }
            return;
        };
        a.notch_command(self.reindexes, command);
        if let Some(s) = &self.last_slave {
            a.hear_slave(&s.pose.translation.vector);
        }
        let force = st.handle_pose.rotation * w.wrench_in_sensor.force; // the hand's force on the handle (base frame)
        let coupling = CouplingNow {
            error: st.coupling_error,
            rate: st.coupling_rate,
            damping: self.master.damping,
            alpha: self.coupling.alpha,
            scale: self.config.mapping.scale(),
            round_trip: self.round_trip.max(self.expected_round_trip),
        };
        let (f_d, request) = a.tick(
            &self.config.adaptive,
            self.config.period.0,
            now,
            &HandleNow {
                position: st.handle_pose.translation.vector,
                velocity: st.handle_twist.linear,
                force,
            },
            &coupling,
            self.gain_bounds.accepts,
        );
        self.master.add_handle_force(&f_d); // τ += J_vᵀ f_d
        command.gains = request;
    }
}
