//! An adaptive run's phases (between the hand's impedance changes): the
//! hand's true stiffness, the estimate and the slave's, for the summary.

use serde::{Deserialize, Serialize};

use super::AdaptiveMode;

/// One phase of an adaptive run (between the hand's impedance changes).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AdaptivePhase {
    pub start_s: f64,
    pub end_s: f64,
    /// The hand's static stiffness at the handle: arm and grip in series (N/m).
    pub true_stiffness_n_per_m: f64,
    /// The mean estimate over the phase's last 40 % (NaN if the run ended before).
    #[serde(deserialize_with = "teleop_core::serde_nan::or_nan")]
    pub estimated_stiffness_n_per_m: f64,
    /// The slave's translational stiffness over the same window (N/m), as
    /// the remote acknowledged it.
    #[serde(deserialize_with = "teleop_core::serde_nan::or_nan")]
    pub slave_stiffness_n_per_m: f64,
    /// The slave's motion at each dither tone over the same window (mm,
    /// amplitude over the three axes): what the dither drives it by.
    pub slave_motion_at_tones_mm: [f64; 2],
}

/// `adaptive` of a run's summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdaptiveSummary {
    pub mode: String,
    pub phases: Vec<AdaptivePhase>,
    /// Energy drawn from the tank by stiffness rises (J), and the rises it cut.
    pub tank_paid_j: f64,
    pub cut_rises: u64,
}

/// Collects the phases of an adaptive run from per-tick records.
#[derive(Clone, Debug)]
pub struct PhaseLog {
    phases: Vec<AdaptivePhase>,
    /// Per phase: Σ estimate, Σ slave stiffness, samples (in its last 40 %).
    sums: Vec<(f64, f64, f64)>,
    /// Per phase: Σ the slave's motion at each tone (m).
    tones: Vec<[f64; 2]>,
}

impl PhaseLog {
    /// `phases`: (start, end, true stiffness) of each phase.
    pub fn new(phases: &[(f64, f64, f64)]) -> Self {
        Self {
            phases: phases
                .iter()
                .map(|&(start_s, end_s, k)| AdaptivePhase {
                    start_s,
                    end_s,
                    true_stiffness_n_per_m: k,
                    ..Default::default()
                })
                .collect(),
            sums: vec![(0.0, 0.0, 0.0); phases.len()],
            tones: vec![[0.0; 2]; phases.len()],
        }
    }

    /// A tick at `t` of the adaptive layer `a`: its estimate, the slave's
    /// acknowledged stiffness, the slave's motion at the tones.
    pub fn record(&mut self, t: f64, a: &super::AdaptiveState) {
        let tones = a.slave_motion_at_tones();
        for ((p, s), m) in self.phases.iter().zip(&mut self.sums).zip(&mut self.tones) {
            if t >= p.end_s - 0.4 * (p.end_s - p.start_s) && t < p.end_s {
                s.0 += a.estimator.stiffness();
                s.1 += a.acknowledged;
                s.2 += 1.0;
                m[0] += tones[0];
                m[1] += tones[1];
            }
        }
    }

    pub fn summary(&self, mode: AdaptiveMode, tank_paid_j: f64, cut_rises: u64) -> AdaptiveSummary {
        let phases = self
            .phases
            .iter()
            .zip(&self.sums)
            .zip(&self.tones)
            .map(|((p, s), m)| AdaptivePhase {
                estimated_stiffness_n_per_m: s.0 / s.2,
                slave_stiffness_n_per_m: s.1 / s.2,
                slave_motion_at_tones_mm: m.map(|v| 1e3 * v / s.2),
                ..p.clone()
            })
            .collect();
        AdaptiveSummary {
            mode: mode.name().into(),
            phases,
            tank_paid_j,
            cut_rises,
        }
    }
}
