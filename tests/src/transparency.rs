//! What the operator feels, measured (Lawrence 1993): the simulated hand
//! drives the handle with a multisine from 0.1 to 20 Hz while pressing
//! on the environment; at each line the impedance felt at the handle,
//! Z_t = F_h/v_h, and the slave's Z_e = F_e/v_e at the tool, both in the
//! task frame's units, each with its coherence over the periods (H1
//! estimator: Z = Σ F V* / Σ |V|², γ² = |Σ F V*|² / (Σ |F|² Σ |V|²)). Lock-step
//! harness, shipped pair, the wall scenario's geometry; the side effects of
//! the same run beside it (the contact force's chatter, its peak at first
//! contact, the energy the channel created).

use num_complex::Complex64;
use serde::Serialize;
use teleop_link::passivity::{channel_created, PassivityMode};
use teleop_sim::scenario::{Multisine, Waypoint};

use crate::harness::{CoupledRun, Setup};
use crate::scenario;

/// The multisine's base frequency (Hz): one period is 10 s.
pub const F0: f64 = 0.1;
/// Its lines, as multiples of F0: 0.1 to 20 Hz, about three per decade and a half.
pub const HARMONICS: [u32; 12] = [1, 2, 3, 5, 8, 13, 20, 30, 50, 80, 130, 200];
/// The lowest line's amplitude (m of hand intent, master frame); line k's
/// is this × (1/k)^½.
pub const AMPLITUDE: f64 = 0.0006;
/// When the multisine starts (s): the hand has pressed into the wall by then.
pub const START: f64 = 2.0;
/// The hand's press (m of intent past its start along +x, master frame).
pub const PRESS: f64 = 0.04;

/// One line of the estimate.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Line {
    pub hz: f64,
    /// Z_t (N·s/m, task units): magnitude and phase (deg).
    pub z_t: [f64; 2],
    pub coherence_t: f64,
    /// Z_e at the slave's tool.
    pub z_e: [f64; 2],
    pub coherence_e: f64,
}

/// One measurement: a channel, a round trip, a wall.
#[derive(Clone, Debug, Serialize)]
pub struct TransparencyRun {
    pub channel: &'static str,
    pub round_trip_ms: f64,
    /// The wall's stiffness (N/m; 0: free space).
    pub wall: f64,
    pub lines: Vec<Line>,
    /// The contact force's high-frequency content: its RMS about its own
    /// 50 ms moving average while the multisine runs (N).
    pub chatter_n: f64,
    /// The contact force's peak before the multisine (first contact, N).
    pub first_contact_peak_n: f64,
    /// The contact force's peak over the run (N).
    pub contact_peak_n: f64,
    /// The most energy the channel created at any time (J).
    pub created_max_j: f64,
    /// The wave channel's impedance b on the measured axis (N·s/m, task
    /// units; what `--passivity wave` would use, whatever the channel).
    pub wave_impedance: f64,
}

/// The excitation: `HARMONICS` × F0, Schroeder phases (a low crest factor).
pub fn excitation() -> Multisine {
    let n = HARMONICS.len() as f64;
    Multisine {
        start: START,
        axis: [1.0, 0.0, 0.0],
        lines: HARMONICS
            .iter()
            .enumerate()
            .map(|(i, h)| {
                let k = (i + 1) as f64;
                let phase = -std::f64::consts::PI * k * (k - 1.0) / n; // Schroeder
                [*h as f64 * F0, AMPLITUDE / (*h as f64).sqrt(), phase]
            })
            .collect(),
    }
}

/// Per period and line, the Fourier coefficient of a signal sampled every
/// `dt` over whole periods of 1/F0.
fn coefficients(x: &[f64], dt: f64, periods: usize) -> Vec<Vec<Complex64>> {
    let n = (1.0 / (F0 * dt)).round() as usize;
    (0..periods)
        .map(|p| {
            let seg = &x[p * n..(p + 1) * n];
            HARMONICS
                .iter()
                .map(|h| {
                    let w = 2.0 * std::f64::consts::PI * *h as f64 / n as f64;
                    seg.iter()
                        .enumerate()
                        .map(|(i, v)| Complex64::from_polar(*v, -w * i as f64))
                        .sum::<Complex64>()
                })
                .collect()
        })
        .collect()
}

/// H1 estimate F/V and coherence at each line from per-period coefficients.
fn estimate(f: &[Vec<Complex64>], v: &[Vec<Complex64>], scale: f64) -> Vec<(Complex64, f64)> {
    (0..HARMONICS.len())
        .map(|k| {
            let (mut fv, mut vv, mut ff) = (Complex64::new(0.0, 0.0), 0.0, 0.0);
            for p in 0..f.len() {
                fv += f[p][k] * v[p][k].conj();
                vv += v[p][k].norm_sqr();
                ff += f[p][k].norm_sqr();
            }
            let z = fv / vv * scale;
            let coherence = fv.norm_sqr() / (vv * ff).max(1e-300);
            (z, coherence)
        })
        .collect()
}

/// The wave channel's side effect, position drift: a free-motion excursion
/// (the `free_motion` scenario: 4 cm out, 3 cm across, back by 3 s), then
/// rest to 8 s; the master-to-slave position error at the end (m), with
/// `delay_ms` inserted (to the remote, to the operator) and, when given,
/// the slave's `[passivity] drift_rate`.
pub fn drift_at_rest(mode: PassivityMode, delay_ms: (f64, f64), drift_rate: Option<f64>) -> f64 {
    let mut setup = Setup::default_pair();
    setup.operator.passivity.mode = mode;
    setup.remote.passivity.mode = mode;
    if let Some(rate) = drift_rate {
        setup.remote.passivity.drift_rate = rate;
    }
    let mut sc = scenario("free_motion");
    sc.duration = 8.0;
    let mut run = CoupledRun::new(setup, sc).expect("shipped setup");
    run.to_remote.line.settings.delay_ms = delay_ms.0;
    run.to_operator.line.settings.delay_ms = delay_ms.1;
    while run.time() < 8.0 {
        run.step();
    }
    let (c, s) = (run.last_command.unwrap(), run.last_state.unwrap());
    (c.pose.translation.vector - s.pose.translation.vector).norm()
}

/// Measures one channel (`mode`), round trip (`up` + `down` ticks of
/// inserted delay, plus the loop's own tick, as [`crate::loop_run`]) and
/// wall (N/m; 0: free space), over `periods` periods after one to settle.
pub fn measure(
    mode: PassivityMode,
    wall: f64,
    up: u32,
    down: u32,
    periods: usize,
) -> TransparencyRun {
    let mut setup = Setup::default_pair();
    setup.operator.passivity.mode = mode;
    setup.remote.passivity.mode = mode;
    let period = setup.operator.period.0;
    let mut sc = scenario("wall");
    sc.intent = vec![
        Waypoint {
            t: 0.0,
            offset: [0.0; 3],
        },
        Waypoint {
            t: 1.5,
            offset: [PRESS, 0.0, 0.0],
        },
    ];
    sc.events.clear();
    sc.measure_window = None;
    match wall > 0.0 {
        true => sc.walls[0].stiffness = wall,
        false => sc.walls.clear(),
    }
    sc.multisine = Some(excitation());
    let t0 = START + 1.0 / F0; // one period to settle
    sc.duration = t0 + periods as f64 / F0 + 0.01;
    let mut run = CoupledRun::new(setup, sc).expect("shipped setup");
    let ticks = |n: u32| (n as f64 * period * 1e3 - 1e-3).max(0.0);
    run.to_remote.line.settings.delay_ms = ticks(up);
    run.to_operator.line.settings.delay_ms = ticks(down);
    let (s, sigma) = (
        run.operator.map.position_scale,
        run.operator.map.force_scale,
    );
    let b = teleop_link::wave::impedance(&run.operator.master.damping, s, sigma)[0];
    let samples = (periods as f64 / (F0 * period)).round() as usize;
    let (mut f_h, mut v_h, mut f_e, mut v_e) = (vec![], vec![], vec![], vec![]);
    let (mut first_peak, mut peak, mut created_max) = (0.0f64, 0.0f64, f64::MIN);
    while f_h.len() < samples {
        run.step();
        let t = run.time();
        let contact = run.last_state.map_or(0.0, |st| st.wrench.force.x);
        peak = peak.max(contact.abs());
        if t < START {
            first_peak = first_peak.max(contact.abs());
        }
        created_max = created_max.max(channel_created(
            &run.operator.master.passivity,
            &run.remote.passivity,
        ));
        if t >= t0 - 0.5 * period {
            // The hand's force on the handle and the handle's velocity
            // (master frame, +x); the slave's contact force and tool
            // velocity (task frame, +x).
            f_h.push(run.sim_master().arm.external_wrench.force.x);
            v_h.push(run.operator.master.status.handle_twist.linear.x);
            f_e.push(-contact); // the force the tool puts on the wall
            v_e.push(run.last_state.map_or(0.0, |st| st.twist.linear.x));
        }
    }
    // Task units: F_task = F_master / σ, v_task = s v_master.
    let t = estimate(
        &coefficients(&f_h, period, periods),
        &coefficients(&v_h, period, periods),
        1.0 / (sigma * s),
    );
    let e = estimate(
        &coefficients(&f_e, period, periods),
        &coefficients(&v_e, period, periods),
        1.0,
    );
    let polar = |z: Complex64| [z.norm(), z.arg().to_degrees()];
    let lines = HARMONICS
        .iter()
        .zip(t.iter().zip(&e))
        .map(|(h, ((zt, ct), (ze, ce)))| Line {
            hz: *h as f64 * F0,
            z_t: polar(*zt),
            coherence_t: *ct,
            z_e: polar(*ze),
            coherence_e: *ce,
        })
        .collect();
    // Chatter: the contact force about its 50 ms moving average.
    let w = (0.05 / period) as usize;
    let mut sum2 = 0.0;
    let mut count = 0usize;
    for i in w..f_e.len() {
        let mean = f_e[i - w..i].iter().sum::<f64>() / w as f64;
        sum2 += (f_e[i] - mean).powi(2);
        count += 1;
    }
    TransparencyRun {
        channel: mode.name(),
        round_trip_ms: (1 + up + down) as f64 * period * 1e3,
        wall,
        lines,
        chatter_n: (sum2 / count.max(1) as f64).sqrt(),
        first_contact_peak_n: first_peak,
        contact_peak_n: peak,
        created_max_j: created_max.max(0.0),
        wave_impedance: b,
    }
}
