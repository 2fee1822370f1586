//! Pictures of the joint analysis (PNG, plotters): the magnitude-versus-phase
//! plot of G₃ and −1/N_B for several α (the report's lost Fig. 6.5), the
//! K_tor sweep, and time traces with and without the compensator.

use std::path::Path;

use num_complex::Complex64;
use plotters::prelude::*;

use super::analysis::{SweepRow, DT};
use super::describing::backlash_closed_form;
use super::limit_cycle::g3;
use super::model::JointParams;
use super::simulate::{run, LeadLag};

/// Registers a sans-serif font for plotters (DejaVu Sans from the system).
pub fn font() -> Result<(), String> {
    static ONCE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let candidates = [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
        ];
        let bytes = candidates
            .iter()
            .find_map(|p| std::fs::read(p).ok())
            .ok_or("no DejaVuSans.ttf found (apt-get install fonts-dejavu-core)")?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "invalid font".to_string())
    })
    .clone()
}

fn db(z: Complex64) -> f64 {
    20.0 * z.norm().max(1e-12).log10()
}

fn phase_deg(z: Complex64) -> f64 {
    let d = z.arg().to_degrees();
    if d > 0.0 {
        d - 360.0
    } else {
        d
    }
}

/// Fig. 6.5: G₃(jω) over `band` for several α, and −1/N_B(α).
pub fn nichols(
    p: &JointParams,
    band: (f64, f64),
    compensator: Option<&LeadLag>,
    path: &Path,
) -> Result<(), String> {
    font()?;
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{}: G3 (K_tor = {}) and -1/N_B, magnitude vs phase",
                p.name, p.ktor
            ),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(-360.0..0.0, -60.0..40.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("phase (deg)")
        .y_desc("magnitude (dB)")
        .draw()
        .map_err(|e| e.to_string())?;
    let c = compensator.copied();
    let cf = c.map(|c| move |s: Complex64| (s * c.zero + 1.0) / (s * c.pole + 1.0));
    let cref: Option<&dyn Fn(Complex64) -> Complex64> =
        cf.as_ref().map(|f| f as &dyn Fn(Complex64) -> Complex64);
    let colors = [RED, BLUE, GREEN, MAGENTA, CYAN];
    for (k, alpha) in [0.2, 0.5, 0.8, 1.2, 1.6].iter().enumerate() {
        let pts: Vec<(f64, f64)> = (0..200)
            .map(|i| {
                let w = (band.0.ln() + (band.1.ln() - band.0.ln()) * i as f64 / 199.0).exp();
                let z = g3(p, *alpha, w, cref);
                (phase_deg(z), db(z))
            })
            .collect();
        let color = colors[k % colors.len()];
        // Break the curve where the phase wraps, so no line crosses the chart.
        let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for w in pts.windows(2) {
            segments.last_mut().expect("non-empty").push(w[0]);
            if (w[1].0 - w[0].0).abs() > 90.0 {
                segments.push(Vec::new());
            }
        }
        for (i, seg) in segments.into_iter().enumerate() {
            let series = chart
                .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                .map_err(|e| e.to_string())?;
            if i == 0 {
                series
                    .label(format!("G3, alpha = {alpha}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            }
        }
    }
    let nb: Vec<(f64, f64)> = (1..200)
        .map(|i| {
            let alpha = 1.995 * i as f64 / 200.0;
            let z = -1.0 / backlash_closed_form(alpha);
            (phase_deg(z), db(z))
        })
        .collect();
    chart
        .draw_series(LineSeries::new(nb, BLACK.stroke_width(3)))
        .map_err(|e| e.to_string())?
        .label("-1/N_B (alpha from 0 to 2)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

/// The K_tor sweep: predicted and simulated limit-cycle amplitudes.
pub fn sweep(rows: &[SweepRow], path: &Path) -> Result<(), String> {
    font()?;
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let kmax = rows.iter().map(|r| r.ktor).fold(0.1, f64::max);
    let amax = rows
        .iter()
        .flat_map(|r| {
            [
                r.predicted.map(|c| c.gear_angle_amplitude),
                r.simulated.map(|s| s.0),
            ]
        })
        .flatten()
        .fold(1e-6, f64::max)
        * 1.2e3;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "limit cycle against torque-feedback gain",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..kmax * 1.05, 0.0..amax)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("K_tor (A/(N m))")
        .y_desc("amplitude of theta_m/n (mrad)")
        .draw()
        .map_err(|e| e.to_string())?;
    let pred: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| r.predicted.map(|c| (r.ktor, c.gear_angle_amplitude * 1e3)))
        .collect();
    let sim: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.ktor, r.simulated.map_or(0.0, |s| s.0 * 1e3)))
        .collect();
    chart
        .draw_series(pred.iter().map(|p| Circle::new(*p, 6, BLUE.filled())))
        .map_err(|e| e.to_string())?
        .label("predicted (describing functions)")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLUE.filled()));
    chart
        .draw_series(sim.iter().map(|p| Cross::new(*p, 7, RED.stroke_width(2))))
        .map_err(|e| e.to_string())?
        .label("simulated (0: at rest)")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, RED));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

/// θ_m/n over 1.5 s from a start at `start` rad, without and with the compensator.
pub fn traces(
    p: &JointParams,
    start: f64,
    compensator: Option<&LeadLag>,
    path: &Path,
) -> Result<(), String> {
    font()?;
    let trace = |c: Option<&LeadLag>| {
        let mut out = Vec::new();
        let s0 = super::analysis::cycle_start(p, start);
        run(
            p,
            s0,
            c,
            |_| (0.0, 0.0),
            1.5,
            DT,
            |t, s, _| {
                if ((t / DT).round() as usize).is_multiple_of(20) {
                    out.push((t, s.motor_angle / p.gear_ratio * 1e3));
                }
            },
        );
        out
    };
    let plain = trace(None);
    let comp = compensator.map(|c| trace(Some(c)));
    let amax = plain
        .iter()
        .chain(comp.iter().flatten())
        .map(|x| x.1.abs())
        .fold(1e-3, f64::max)
        * 1.1;
    let root = BitMapBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("theta_m/n at K_tor = {}", p.ktor),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.5, -amax..amax)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("mrad")
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(plain, RED))
        .map_err(|e| e.to_string())?
        .label("uncompensated")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    if let Some(c) = comp {
        chart
            .draw_series(LineSeries::new(c, BLUE))
            .map_err(|e| e.to_string())?
            .label("with the compensator")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}
