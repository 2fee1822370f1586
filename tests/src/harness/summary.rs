//! What a lock-step run reports.

use serde::Serialize;

/// What a run reports.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    pub scenario: String,
    /// Position tracking error |x_m − x_s| in the task frame while engaged (m).
    pub tracking_rms: f64,
    pub tracking_max: f64,
    /// The same maximum over the ticks the slave tool touches nothing (m).
    pub tracking_max_free: f64,
    /// Peak contact force on the slave tool (N).
    pub contact_peak: f64,
    /// Mean over the scenario's measuring window, in contact: force felt at the
    /// handle along the wall normal, and σ times the wall's force (N).
    pub felt_force: f64,
    pub expected_felt_force: f64,
    /// The felt force's predicted ratio to σF: (σ + α s)/σ, the coupling
    /// spring K_pm = α s² K_ps adding α s F at the handle in static contact.
    pub predicted_felt_ratio: f64,
    /// Adaptive impedance (report §3.3), when the operator runs it: per phase
    /// of the hand's stiffness, its true value, the estimate, the slave's.
    pub adaptive: Option<operator_site::master::adaptive::AdaptiveSummary>,
    /// The remote's translational stiffness at the end (N/m).
    pub slave_stiffness_end: f64,
    /// The Liapunov function of eq. 3.12 over time (every 10 ticks); with
    /// adaptive impedance, plus its tank and less the dither's work
    /// (`AdaptiveState::dither_work`).
    pub liapunov: Vec<(f64, f64)>,
    /// The largest increase of L between samples after the hand's release (J).
    pub liapunov_max_increase: f64,
    /// L just after the hand's release (J), if it released.
    pub liapunov_at_release: Option<f64>,
    /// |x_m − x_s| in the task frame at the end of the run (m).
    pub final_error: f64,
    /// Whether the boundary clipped the target at some point.
    pub reached_boundary: bool,
    /// Smallest distance of a slave joint to its limit over the run (rad).
    pub slave_joint_margin: f64,
    /// The coupling check of eq. 3.15: None when it holds, else why not.
    pub coupling_violation: Option<String>,
    /// Largest force the master put on the handle (N).
    pub master_force_max: f64,
    /// Round-trip times seen by the operator each tick: now − the echoed send time of the
    /// last command the slave applied (s).
    #[serde(skip)]
    pub round_trip: Vec<f64>,
    /// Median round trip (s).
    pub round_trip_p50: f64,
    /// Both ports' passivity books at the end of the run.
    pub passivity_master: teleop_link::passivity::PortEnergy,
    pub passivity_slave: teleop_link::passivity::PortEnergy,
    /// Net energy the channel created, at the end and its largest value over the run (J).
    pub channel_created: f64,
    pub channel_created_max: f64,
    /// |F| of the contact on the slave tool every 10 ticks (t, N).
    #[serde(skip)]
    pub contact_series: Vec<(f64, f64)>,
    /// Ticks at which the slave controller's torque reached a joint's limit.
    pub slave_saturated_ticks: u64,
    /// Largest |τ_i| / τ_max,i the slave controller commanded (after its clamp: ≤ 1).
    pub slave_torque_peak_fraction: f64,
    /// The run stopped early: an arm's simulation diverged (the message names the joint).
    pub failure: Option<String>,
}
