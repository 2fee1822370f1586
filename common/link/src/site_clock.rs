//! The clock a site stamps its messages with and reads arrivals by, and the
//! link faults that can be injected at a site for tests and demonstrations.
//!
//! ```text
//! site time  t_site = t · (1 + Y·10⁻⁶) + X     t: seconds since the site started
//! ```
//! with X = `--clock-offset-ms` / 1000 and Y = `--clock-drift-ppm`: two
//! machines' clocks differ by an offset and drift apart, and one machine
//! can show what a pair of them would do. Run lengths, statistics intervals
//! and `--cut-after` stay on t, the site's own run time.

use std::time::Instant;

/// The site's clock: its run time t and the site time it stamps.
#[derive(Clone, Copy, Debug)]
pub struct SiteClock {
    pub epoch: Instant,
    /// X (s).
    pub offset_s: f64,
    /// Y (ppm).
    pub drift_ppm: f64,
}

impl SiteClock {
    pub fn new(epoch: Instant, faults: &LinkFaults) -> Self {
        Self {
            epoch,
            offset_s: faults.clock_offset_ms * 1e-3,
            drift_ppm: faults.clock_drift_ppm,
        }
    }

    /// t: seconds since the site started.
    pub fn run_time(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// The site time at run time `t`.
    pub fn at(&self, t: f64) -> f64 {
        t * (1.0 + self.drift_ppm * 1e-6) + self.offset_s
    }

    /// The site time now.
    pub fn now(&self) -> f64 {
        self.at(self.run_time())
    }
}

/// Link faults injected at one site (`--clock-offset-ms`, `--clock-drift-ppm`, `--cut-after`).
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[cfg_attr(feature = "cli", command(next_help_heading = "Fault injection"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkFaults {
    /// Fault injection: offset X of this site's clock (ms); the site stamps
    /// and reads t·(1 + Y·10⁻⁶) + X. Range ±10⁹.
    #[cfg_attr(
        feature = "cli",
        arg(long, default_value_t = 0.0, allow_hyphen_values = true)
    )]
    pub clock_offset_ms: f64,
    /// Fault injection: drift Y of this site's clock (ppm). Range ±10⁵.
    #[cfg_attr(
        feature = "cli",
        arg(long, default_value_t = 0.0, allow_hyphen_values = true)
    )]
    pub clock_drift_ppm: f64,
    /// Fault injection: from this many seconds into the run on, this site
    /// drops everything it receives (a one-way cut) [never].
    #[cfg_attr(feature = "cli", arg(long))]
    pub cut_after: Option<f64>,
}

impl LinkFaults {
    /// Checks the ranges; the error names the option.
    pub fn validate(&self) -> Result<(), crate::Invalid> {
        use crate::Invalid;
        if !(self.clock_offset_ms.is_finite() && self.clock_offset_ms.abs() <= 1e9) {
            return Err(Invalid::new(
                "--clock-offset-ms",
                self.clock_offset_ms,
                "must be a number of milliseconds within ±1e9",
            ));
        }
        if !(self.clock_drift_ppm.is_finite() && self.clock_drift_ppm.abs() <= 1e5) {
            return Err(Invalid::new(
                "--clock-drift-ppm",
                self.clock_drift_ppm,
                "must be within ±100000",
            ));
        }
        if let Some(c) = self.cut_after {
            if !(c.is_finite() && c >= 0.0) {
                return Err(Invalid::new(
                    "--cut-after",
                    c,
                    "must be a number of seconds ≥ 0",
                ));
            }
        }
        Ok(())
    }
}

/// What a site did after `--cut-after` (run times, s; forces, N): at the
/// remote "hold" is the slave holding, at the operator a command that does
/// not engage the slave.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CutReport {
    pub at_s: f64,
    pub first_hold_s: Option<f64>,
    pub last_follow_s: Option<f64>,
    pub contact_at_cut_n: f64,
    pub contact_max_after_n: f64,
}

impl CutReport {
    /// The report to keep when `faults` cut this site's receive path.
    pub fn for_faults(faults: &LinkFaults) -> Option<Self> {
        faults.cut_after.map(|at_s| Self {
            at_s,
            ..Default::default()
        })
    }

    /// Books one tick at run time `t`.
    pub fn tick(&mut self, t: f64, holding: bool, contact_n: f64) {
        if t < self.at_s {
            self.contact_at_cut_n = contact_n;
            return;
        }
        self.contact_max_after_n = self.contact_max_after_n.max(contact_n);
        if holding {
            self.first_hold_s.get_or_insert(t);
        } else {
            self.last_follow_s = Some(t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn site_time_is_offset_plus_drifted_run_time() {
        let c = SiteClock {
            epoch: Instant::now(),
            offset_s: 2.0,
            drift_ppm: 5000.0,
        };
        assert!((c.at(10.0) - (10.05 + 2.0)).abs() < 1e-12);
        assert!((c.at(0.0) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn prefixes_with_wildcards_are_refused() {
        for p in ["", "teleop/**", "a/*/b", "/a", "a/", "a//b", "a$b", "a b"] {
            assert_eq!(
                crate::security::validate_prefix(p).unwrap_err().field,
                "--prefix"
            );
        }
        assert!(crate::security::validate_prefix("teleop/cell1").is_ok());
    }

    #[test]
    fn bad_fault_options_are_refused_naming_the_option() {
        let f = LinkFaults {
            clock_drift_ppm: f64::NAN,
            ..Default::default()
        };
        assert_eq!(f.validate().unwrap_err().field, "--clock-drift-ppm");
        let f = LinkFaults {
            cut_after: Some(-1.0),
            ..Default::default()
        };
        assert_eq!(f.validate().unwrap_err().field, "--cut-after");
        assert!(LinkFaults::default().validate().is_ok());
    }
}
