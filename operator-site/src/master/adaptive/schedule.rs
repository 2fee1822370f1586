//! The slave gains adaptive impedance asks for, and the energy tank that
//! pays their rises (report §3.3, eq. 3.12).

use super::AdaptiveConfig;

/// The slave gains the adaptive layer asks for, and the tank that pays rises.
#[derive(Clone, Debug)]
pub struct GainScheduler {
    /// The slave's gains at session start (task axes, the remote's info).
    pub base_stiffness: [f64; 6],
    pub base_damping: [f64; 6],
    /// The translational stiffness asked for now (N/m).
    pub stiffness: f64,
    /// Energy in the tank (J), and what rises have drawn from it in total.
    pub tank: f64,
    pub paid: f64,
    /// Rises cut short because the tank could not pay all of them.
    pub cut_rises: u64,
    /// Epoch of the request in force (0: none sent yet).
    pub epoch: u32,
    /// The remote's bounds (its session-start answer): the lowest stiffness
    /// (N/m) and the fastest change (N/m per s) it takes.
    pub floor: f64,
    pub max_rate: f64,
    since_update: f64,
}

impl GainScheduler {
    pub fn new(base_stiffness: [f64; 6], base_damping: [f64; 6]) -> Self {
        Self {
            base_stiffness,
            base_damping,
            stiffness: base_stiffness[0],
            tank: 0.0,
            paid: 0.0,
            cut_rises: 0,
            epoch: 0,
            floor: 0.0,
            max_rate: f64::INFINITY,
            since_update: 0.0,
        }
    }

    /// Keeps the requests inside what the remote said it takes: stiffness
    /// down to `min_fraction` of its own, changes at most `max_rate` of its
    /// own per second (the damping follows the slave's own damping ratio,
    /// so its ζ floor holds whenever the slave's own gains meet it).
    pub fn bounded_by(mut self, bounds: &teleop_link::messages::GainBounds) -> Self {
        self.floor = bounds.min_fraction * self.base_stiffness[0];
        self.max_rate = bounds.max_rate * self.base_stiffness[0];
        self
    }

    /// The requested slave gains (task axes): translational stiffness as
    /// scheduled, damping at the slave's own damping ratio, rotation as it was.
    pub fn gains(&self) -> ([f64; 6], [f64; 6]) {
        self.gains_at(self.stiffness)
    }

    /// The slave gains for a translational `stiffness` (N/m), as [`GainScheduler::gains`].
    pub fn gains_at(&self, stiffness: f64) -> ([f64; 6], [f64; 6]) {
        let mut k = self.base_stiffness;
        let mut d = self.base_damping;
        for i in 0..3 {
            k[i] = stiffness;
            d[i] = self.base_damping[i] * (stiffness / self.base_stiffness[i]).sqrt();
        }
        (k, d)
    }

    /// Starts the schedule again from what the remote has (`stiffness`,
    /// N/m): after a refusal, or a hold that put the slave back on its own
    /// gains. The next change is a new epoch.
    pub fn rebase(&mut self, stiffness: f64) {
        self.stiffness = stiffness;
        self.since_update = 0.0;
    }

    /// One tick: fill the tank with the coupling damper's dissipation
    /// (`dissipated_power`, W), and every `update_period` move the stiffness
    /// toward `estimate`. `rise_cost_per_n_per_m` is ½ α s² |e_m|², the
    /// potential one N/m more of slave stiffness adds. True when the gains
    /// changed (a new epoch).
    pub fn step(
        &mut self,
        config: &AdaptiveConfig,
        period: f64,
        estimate: f64,
        dissipated_power: f64,
        rise_cost_per_n_per_m: f64,
    ) -> bool {
        self.tank = (self.tank + period * dissipated_power.max(0.0)).min(config.tank_capacity);
        self.since_update += period;
        if self.since_update + 1e-12 < config.update_period || !estimate.is_finite() {
            return false;
        }
        // At most one update period: the wait for the first estimate (a
        // whole memory) is not a licence for one large step.
        let dt = self.since_update.min(config.update_period);
        self.since_update = 0.0;
        let max = config
            .max_stiffness
            .unwrap_or(self.base_stiffness[0])
            .min(self.base_stiffness[0]);
        let min = config.min_stiffness.max(self.floor).min(max);
        let target = estimate.clamp(min, max);
        let rate = config.rate.min(self.max_rate);
        let mut next = self.stiffness + (target - self.stiffness).clamp(-rate * dt, rate * dt);
        // The damping follows √(K/K₀) and the remote bounds its rate too
        // (max_rate / K₀ of D₀ per second): below K₀/4 that is the tighter
        // bound, so √(K/K₀) moves by at most that fraction × dt.
        if self.max_rate.is_finite() {
            let k0 = self.base_stiffness[0];
            let r = self.max_rate / k0 * dt;
            let now = (self.stiffness / k0).sqrt();
            next = next.clamp((now - r).max(0.0).powi(2) * k0, (now + r).powi(2) * k0);
        }
        let step = next - self.stiffness;
        if step > 0.0 {
            let cost = step * rise_cost_per_n_per_m;
            if cost > self.tank {
                next = self.stiffness + self.tank / rise_cost_per_n_per_m.max(f64::MIN_POSITIVE);
                self.cut_rises += 1;
            }
            let spent = (next - self.stiffness) * rise_cost_per_n_per_m;
            self.tank -= spent;
            self.paid += spent;
        }
        if (next - self.stiffness).abs() < 1e-9 {
            return false;
        }
        self.stiffness = next;
        self.epoch += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::master::adaptive::AdaptiveMode;

    /// A rise is paid from the tank: with the tank empty and a coupling
    /// error present, the stiffness may fall but not rise; the damper's
    /// dissipation fills the tank and buys exactly that much rise; the tank
    /// never exceeds its capacity and what was paid equals what was drawn.
    #[test]
    fn rises_are_paid_from_the_tank_and_falls_are_free() {
        let config = AdaptiveConfig {
            mode: AdaptiveMode::Apply,
            tank_capacity: 0.01,
            rate: 1e6,
            update_period: 0.001,
            ..Default::default()
        };
        let h = 0.001;
        let mut g = GainScheduler::new([1000.0; 6], [60.0; 6]);
        // Falls: free, immediate (rate unbounded here).
        assert!(g.step(&config, h, 300.0, 0.0, 1e-3));
        assert_eq!(g.stiffness, 300.0);
        assert_eq!(g.paid, 0.0);
        // A rise with an empty tank: refused, counted.
        assert!(!g.step(&config, h, 600.0, 0.0, 1e-3));
        assert_eq!((g.stiffness, g.cut_rises), (300.0, 1));
        // 2 W dissipated for one tick: 2e-3 J in the tank buys 2 N/m at 1e-3 J per N/m.
        g.step(&config, h, 600.0, 2.0, 1e-3);
        assert!((g.stiffness - 302.0).abs() < 1e-9, "{}", g.stiffness);
        assert!(g.tank.abs() < 1e-12 && (g.paid - 2e-3).abs() < 1e-12);
        // The tank is capped.
        for _ in 0..100 {
            g.step(&config, h, 302.0, 1000.0, 1e-3);
        }
        assert!(g.tank <= config.tank_capacity + 1e-15);
        // The damping keeps the slave's ratio: D = D₀ √(K/K₀).
        let (k, d) = g.gains();
        assert!((d[0] - 60.0 * (k[0] / 1000.0).sqrt()).abs() < 1e-9);
        assert_eq!((k[3], d[3]), (1000.0, 60.0));
    }
}
