//! The wall held against delay: the lock-step runs the passivity tests and
//! the delay sweep are built on, judged by their contact-force oscillation
//! and the energy the channel created.

use serde::Serialize;
use teleop_link::delay::DelaySettings;

use crate::harness::{CoupledRun, Setup};
use crate::scenario;

/// One run of the delay sweep (`examples/delay_sweep.rs`, the passivity tests).
#[derive(Clone, Debug, Serialize)]
pub struct DelayRun {
    pub scenario: String,
    pub round_trip_ms: f64,
    pub jitter_ms: f64,
    pub loss: f64,
    pub passivity: &'static str,
    pub contact_peak: f64,
    /// Peak-to-peak contact force over the last 0.5 s before the hand lets go (N).
    pub late_oscillation: f64,
    /// The same over 0.5 s one second earlier (N): growth shows as late > early.
    pub early_oscillation: f64,
    /// Net energy the channel created, at the end and at its largest (J).
    pub created: f64,
    pub created_max: f64,
    pub dissipated_master: f64,
    pub master_gain_max: f64,
    pub slave_gain_max: f64,
    pub master_books: teleop_link::passivity::PortEnergy,
    pub slave_books: teleop_link::passivity::PortEnergy,
    pub tracking_rms: f64,
    pub stable: bool,
    /// |F| every 10 ms (t, N).
    #[serde(skip)]
    pub contact_series: Vec<(f64, f64)>,
}

/// Peak-to-peak of `series` over [t0, t1).
pub fn peak_to_peak(series: &[(f64, f64)], t0: f64, t1: f64) -> f64 {
    let (lo, hi) = series
        .iter()
        .filter(|(t, _)| *t >= t0 && *t < t1)
        .fold((f64::MAX, f64::MIN), |(lo, hi), (_, f)| {
            (lo.min(*f), hi.max(*f))
        });
    if hi >= lo {
        hi - lo
    } else {
        0.0
    }
}

/// Contact-force oscillation above which a hold against the wall counts as
/// unstable (N peak to peak over the scenario's measuring window; the
/// undelayed hold peaks at 4.7 N and holds still).
pub const OSCILLATION_LIMIT: f64 = 8.0;

/// Energy the channel may create before a run counts as unstable (J).
pub const CREATED_LIMIT: f64 = 0.01;

/// The wall scenario (or another) with the shipped pair, the given delay in
/// both directions and both sites' passivity mode.
pub fn delay_run(
    name: &str,
    mode: teleop_link::passivity::PassivityMode,
    delay: DelaySettings,
) -> DelayRun {
    let mut setup = Setup::default_pair();
    setup.delay = delay;
    setup.operator.passivity.mode = mode;
    setup.remote.passivity.mode = mode;
    let mut r = coupled_delay_run(CoupledRun::new(setup, scenario(name)).expect("shipped setup"));
    r.scenario = name.to_string();
    r.jitter_ms = delay.jitter_ms;
    r.loss = delay.loss;
    r
}

/// The wall scenario with `setup`'s pair (its delay ignored), the wall's
/// stiffness `wall` (N/m), both sites' passivity mode, and each
/// direction's delay on its own: `up` ticks before the remote reads a command, `down` before the
/// operator reads a state. The round trip at use is `1 + up + down` ticks:
/// one tick is the loop's own (a command sent at tick k is answered for
/// tick k + 1), as with the remote's tick locked to the commands' phase; a
/// free-running remote adds a tick half the time (docs/MEASUREMENTS.md).
pub fn loop_run(
    mut setup: Setup,
    mode: teleop_link::passivity::PassivityMode,
    wall: f64,
    up: u32,
    down: u32,
) -> DelayRun {
    setup.operator.passivity.mode = mode;
    setup.remote.passivity.mode = mode;
    let period = setup.operator.period.0;
    let mut sc = scenario("wall");
    sc.walls[0].stiffness = wall;
    let mut run = CoupledRun::new(setup, sc).expect("shipped setup");
    // A tick less a microsecond: the delay line compares times in floating point.
    let ticks = |n: u32| (n as f64 * period * 1e3 - 1e-3).max(0.0);
    run.to_remote.line.settings.delay_ms = ticks(up);
    run.to_operator.line.settings.delay_ms = ticks(down);
    let mut r = coupled_delay_run(run);
    r.scenario = format!("wall {wall} N/m");
    r.round_trip_ms = (1 + up + down) as f64 * period * 1e3;
    r
}

/// Runs `run` to its end and judges its hold against the wall, as a
/// [`DelayRun`] (its scenario's name left empty): [`delay_run`] on a run
/// built by hand (another plant).
pub fn coupled_delay_run(run: CoupledRun) -> DelayRun {
    let delay = run.to_remote.line.settings;
    let mode = run.operator.config.passivity.mode;
    let sc = &run.scenario;
    let [w0, w1] = sc
        .measure_window
        .unwrap_or([sc.duration - 0.5, sc.duration]);
    let s = run.run();
    // The hold: the scenario's measuring window (late) and 0.8 s before it (early).
    let late = peak_to_peak(&s.contact_series, w0, w1);
    let early = peak_to_peak(&s.contact_series, w0 - 0.8, w1 - 0.8);
    DelayRun {
        scenario: String::new(),
        round_trip_ms: 2.0 * delay.delay_ms,
        jitter_ms: delay.jitter_ms,
        loss: delay.loss,
        passivity: mode.name(),
        contact_peak: s.contact_peak,
        late_oscillation: late,
        early_oscillation: early,
        created: s.channel_created,
        created_max: s.channel_created_max,
        dissipated_master: s.passivity_master.dissipated,
        master_gain_max: s.passivity_master.gain_max,
        master_books: s.passivity_master,
        slave_books: s.passivity_slave,
        slave_gain_max: s.passivity_slave.gain_max,
        tracking_rms: s.tracking_rms,
        stable: late < OSCILLATION_LIMIT
            && s.channel_created_max <= CREATED_LIMIT
            && s.contact_peak.is_finite(),
        contact_series: s.contact_series,
    }
}

/// The round-trip delay (s) above which the plain probe method is expected
/// to go unstable against the wall scenario's wall (Colgate–Brown: a
/// sampled and delayed spring K felt at the handle needs damping
/// b > K (T/2 + d)), returned with the bound the operator's arm damping
/// would give if it acted on the handle directly. K = σ s (K_ps ∥ K_wall);
/// b = the handle's damping D_h + K_vm: the operator's arm damping B_a acts
/// on the hand, which holds the handle through the grip spring, and at the
/// bounce frequency (≈ 5 Hz) that spring passes little of it — the sweep
/// agrees with the handle-only bound, not with the one that counts B_a.
pub fn colgate_brown_round_trip() -> (f64, f64) {
    let setup = Setup::default_pair();
    let sc = scenario("wall");
    let k_wall = sc.walls[0].stiffness;
    let slave = remote_site::arm_setup::SlaveSetup::resolve(
        &setup.slave,
        &setup.remote,
        Some(&setup.slave_q0),
    )
    .expect("the shipped slave");
    let k_ps = slave.gains.impedance.stiffness[0];
    let k_eff = k_ps * k_wall / (k_ps + k_wall);
    let m = &setup.operator.mapping;
    let k = m.force_scale * m.scale() * k_eff;
    let k_vm =
        setup.operator.master.alpha * m.scale() * m.scale() * slave.gains.impedance.damping[0];
    let b = setup.operator.master.handle_damping[0] + k_vm;
    let half = setup.operator.period.0 / 2.0;
    (b / k - half, (b + sc.hand.arm_damping) / k - half)
}
