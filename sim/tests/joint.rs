//! The single-joint model of report §6: linear closed forms against the time
//! simulation, Routh–Hurwitz against eigenvalues, describing functions
//! against their closed forms.

use nalgebra::Matrix4;
use rand::{Rng, SeedableRng};
use teleop_sim::joint::describing::*;
use teleop_sim::joint::linear::*;
use teleop_sim::joint::model::{Backlash, Friction, Saturation, Sensor};
use teleop_sim::joint::simulate::{run, JointState};
use teleop_sim::joint::JointParams;

fn example() -> JointParams {
    JointParams::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/joints/geared_joint.toml"
    )))
    .unwrap()
}

#[test]
fn backdrive_velocity_matches_the_closed_forms() {
    for sensor in [Sensor::JointTorque, Sensor::Wrist] {
        for ktor in [0.0, 0.05, 0.2, 1.0] {
            let mut p = example().linear();
            p.kp = 0.0;
            p.kv = 0.0;
            p.ktor = ktor;
            p.sensor = sensor;
            let expected = backdrive_velocity(&p);
            let end = run(
                &p,
                JointState::default(),
                None,
                |_| (0.0, 1.0),
                20.0,
                1e-5,
                |_, _, _| {},
            );
            let rel = (end.load_speed - expected).abs() / expected.abs();
            println!(
                "{sensor:?} K_tor {ktor}: simulated {:.5} rad/s, closed form {expected:.5}",
                end.load_speed
            );
            assert!(
                rel < 1e-3,
                "{sensor:?} {ktor}: {} vs {expected}",
                end.load_speed
            );
        }
    }
}

/// det(sI − A) by Faddeev–LeVerrier, highest power first, monic.
fn char_poly(a: &Matrix4<f64>) -> [f64; 5] {
    let mut c = [0.0; 5];
    c[0] = 1.0;
    let mut m = Matrix4::zeros();
    for k in 1..=4 {
        m = a * m + Matrix4::identity() * c[k - 1];
        c[k] = -(a * m).trace() / k as f64;
    }
    c
}

#[test]
fn characteristic_polynomial_matches_the_state_matrix() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    for _ in 0..200 {
        let mut p = example().linear();
        p.kp = rng.random_range(0.0..200.0);
        p.kv = rng.random_range(0.0..0.2);
        p.ktor = rng.random_range(0.0..2.0);
        p.sensor = if rng.random_bool(0.5) {
            Sensor::JointTorque
        } else {
            Sensor::Wrist
        };
        let (a, _) = state_space(&p);
        let closed = characteristic_polynomial(&p);
        let numeric = char_poly(&a);
        for k in 0..5 {
            let c = closed[k] / closed[0];
            assert!(
                (c - numeric[k]).abs() <= 1e-9 * (1.0 + c.abs()),
                "coefficient {k}: {c} vs {}",
                numeric[k]
            );
        }
    }
}

#[test]
fn routh_hurwitz_agrees_with_the_eigenvalues() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(8);
    let (mut stable, mut unstable) = (0, 0);
    for k in 0..400 {
        let mut p = example().linear();
        p.kp = rng.random_range(0.0..400.0);
        p.kv = rng.random_range(0.0..0.3);
        p.ktor = rng.random_range(0.0..3.0);
        p.sensor = if k % 2 == 0 {
            Sensor::JointTorque
        } else {
            Sensor::Wrist
        };
        let flip = k >= 200;
        if flip {
            // One gain with its sign flipped.
            match k % 3 {
                0 => p.kp = -p.kp - 1.0,
                1 => p.kv = -p.kv - 0.05,
                _ => p.ktor = -p.ktor - 0.5,
            }
        }
        let (a, _) = state_space(&p);
        let eig = a.complex_eigenvalues();
        let by_eig = eig.iter().all(|e| e.re < 0.0);
        let by_routh = routh_hurwitz_stable(&characteristic_polynomial(&p));
        assert_eq!(
            by_eig, by_routh,
            "gains {} {} {}: eigenvalues {eig}",
            p.kp, p.kv, p.ktor
        );
        if !flip {
            assert!(
                by_routh,
                "positive gains are always stable (report §6.1.2.1)"
            );
        }
        if by_routh {
            stable += 1
        } else {
            unstable += 1
        }
    }
    assert!(
        unstable > 20 && stable > 200,
        "{stable} stable, {unstable} unstable"
    );
}

#[test]
fn describing_functions_match_their_closed_forms() {
    // Saturation (6.34).
    let s = Saturation {
        enabled: true,
        t_max: 0.5,
    };
    for a in [0.3, 0.5, 0.6, 1.0, 3.0, 20.0] {
        let n = saturation_df(a, &s);
        assert!(
            (n.re - saturation_closed_form(a, 0.5)).abs() < 1e-4 && n.im.abs() < 1e-9,
            "A {a}: {n}"
        );
    }
    // Backlash (6.24–6.25), α = b/A.
    let b = Backlash {
        enabled: true,
        width: 0.001,
    };
    for alpha in [0.05, 0.3, 0.8, 1.2, 1.7, 1.95] {
        let n = backlash_df(0.001 / alpha, &b);
        let c = backlash_closed_form(alpha);
        assert!(
            (n - c).norm() < 2e-3,
            "α {alpha}: numerical {n}, closed {c}"
        );
    }
    // Pure Coulomb friction: 4F/(πA).
    let fr = Friction {
        enabled: true,
        coulomb: 0.004,
        stiction: 0.0,
        stribeck_speed: 0.05,
    };
    for a in [0.01, 0.1, 1.0] {
        let n = friction_df(a, &fr);
        let c = 4.0 * 0.004 / (std::f64::consts::PI * a);
        assert!(
            (n.re - c).abs() < 0.01 * c && n.im.abs() < 1e-9,
            "A {a}: {n} vs {c}"
        );
    }
}

mod limit_cycles {
    use super::example;
    use teleop_sim::joint::analysis::*;
    use teleop_sim::joint::describing::gearbox_df;
    use teleop_sim::joint::model::Gearbox;

    const BAND: (f64, f64) = (5.0, 5000.0);

    #[test]
    fn predicted_limit_cycle_matches_the_simulated_one() {
        let p = example(); // K_tor = 1: limit-cycles
        let cycles = check_cycles(&p, BAND, None);
        let stable = cycles
            .iter()
            .find(|c| c.stable)
            .expect("a stable limit cycle");
        let (a, f) = stable.simulated.unwrap();
        let (pa, pf) = (
            stable.predicted.gear_angle_amplitude,
            stable.predicted.frequency_hz,
        );
        println!("predicted {pa:.3e} rad {pf:.2} Hz, simulated {a:.3e} rad {f:.2} Hz");
        // docs/COMPONENTS.md: within 3.1 % in amplitude, 2.6 % in frequency (K_tor ≤ 2).
        assert!(((pa - a) / a).abs() < 0.035 && ((pf - f) / f).abs() < 0.03);
        // The other solution is unstable: the simulation leaves it.
        assert!(cycles.iter().any(|c| !c.stable));
    }

    #[test]
    fn no_limit_cycle_without_torque_feedback() {
        let mut p = example();
        p.ktor = 0.0;
        assert!(check_cycles(&p, BAND, None).iter().all(|c| !c.stable));
        assert!(simulate_limit_cycle(&p, 2.0 * p.backlash.width, None).is_none());
    }

    #[test]
    fn compensator_removes_the_limit_cycle_and_keeps_the_friction_reduction() {
        let mut p = example();
        p.ktor = 2.0;
        let lc = check_cycles(&p, BAND, None)
            .into_iter()
            .find(|c| c.stable)
            .unwrap()
            .predicted;
        let c = design_compensator(&p, &lc, BAND).expect("a compensator");
        let shrunk = c.simulated.map_or(0.0, |(a, _)| a);
        assert!(
            shrunk < 0.5 * lc.gear_angle_amplitude,
            "simulated {:?} vs {}",
            c.simulated,
            lc.gear_angle_amplitude
        );
        assert!(c
            .predicted
            .is_none_or(|l| l.gear_angle_amplitude < 0.5 * lc.gear_angle_amplitude));
        // Backdrivability bought: faster backdrive than the plain joint at K_tor = 0 (no limit cycle there).
        let mut plain = example();
        plain.ktor = 0.0;
        assert!(
            c.backdrive.abs() > 2.0 * simulated_backdrive(&plain, None).abs(),
            "{} vs {}",
            c.backdrive,
            simulated_backdrive(&plain, None)
        );
    }

    #[test]
    fn unmodeled_dynamics_vanish_for_the_linear_joint() {
        let p = example().linear();
        for hz in [1.0, 5.0] {
            let w = 2.0 * std::f64::consts::PI * hz;
            let (e, margin) =
                unmodeled(linear_closed_loop(&p, w), measured_closed_loop(&p, w, 0.02));
            assert!(e.norm() < 0.01, "{hz} Hz: |E| = {}", e.norm());
            assert!(e.norm() < margin);
        }
        // The nonlinear joint has a nonzero E that still passes the robustness test at low frequency.
        let q = example();
        let w = 2.0 * std::f64::consts::PI;
        let (e, margin) = unmodeled(linear_closed_loop(&q, w), measured_closed_loop(&q, w, 0.02));
        assert!(
            e.norm() > 0.02 && e.norm() < margin,
            "|E| {} margin {margin}",
            e.norm()
        );
    }

    #[test]
    fn lossless_gearbox_has_unit_describing_function() {
        let g = Gearbox {
            enabled: true,
            offset: 0.0,
            mu: 0.0,
        };
        let n = gearbox_df(0.3, 0.7, &g);
        assert!((n.re - 1.0).abs() < 1e-9 && n.im.abs() < 1e-9);
        let lossy = Gearbox {
            enabled: true,
            offset: 0.0,
            mu: 0.2,
        };
        let n = gearbox_df(0.3, 0.0, &lossy);
        assert!(n.re > 1.0, "driving losses raise the torque needed: {n}");
    }
}

#[test]
fn joint_analysis_command_writes_json_and_pictures() {
    let out = std::env::temp_dir().join(format!("joint-analysis-{}", std::process::id()));
    let json = out.join("summary.json");
    std::fs::create_dir_all(&out).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_joint-analysis"))
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/joints/geared_joint.toml"
        ))
        .args(["--quick", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for k in [
        "linear",
        "limit_cycles",
        "sweep",
        "compensation",
        "unmodeled",
    ] {
        assert!(!v[k].is_null(), "{k}");
    }
    for png in ["nichols.png", "sweep.png", "traces.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_default();
        assert!(
            bytes.starts_with(b"\x89PNG"),
            "{png} missing (fonts-dejavu-core installed?)"
        );
    }
    let _ = std::fs::remove_dir_all(out);
}

/// Case 2 in contact (T_L = K_E θ_L): K_tor closes a loop through the
/// wrist sensor. Free (K_E = 0) no K_tor destabilises the linear joint
/// (eq. 6.76: it does not enter); against a 5000 N·m/rad environment the
/// eigenvalues cross the axis at a finite K_tor*, and the time simulation
/// agrees on both sides: a contact transient at 0.8 K_tor* dies out, at
/// 1.2 K_tor* it grows.
#[test]
fn case_2_in_contact_has_a_k_tor_stability_limit_that_simulation_confirms() {
    use teleop_sim::joint::simulate::step;
    let mut p = example().linear();
    p.sensor = Sensor::Wrist;
    assert_eq!(
        contact_stability_limit(&p, 0.0, 100.0),
        None,
        "free: stable for every K_tor"
    );
    let k_e = 5000.0;
    let limit = contact_stability_limit(&p, k_e, 100.0).expect("a limit in contact");
    println!("Case 2 against K_E = {k_e} N·m/rad: stable for K_tor < {limit:.4} A/(N·m)");
    // Case 1 against the same environment: the spring only stiffens the load.
    let mut p1 = p.clone();
    p1.sensor = Sensor::JointTorque;
    p1.ktor = 0.2;
    assert!(contact_max_real_part(&p1, k_e) < 0.0);
    for (factor, grows) in [(0.8, false), (1.2, true)] {
        let mut q = p.clone();
        q.ktor = factor * limit;
        let rate = contact_max_real_part(&q, k_e);
        let mut s = JointState {
            load_angle: 1e-4,
            ..Default::default()
        };
        let dt = 1e-6;
        let window = |s: &mut JointState, seconds: f64| {
            let mut peak: f64 = 0.0;
            for _ in 0..(seconds / dt) as usize {
                step(&q, s, None, 0.0, k_e * s.load_angle, dt);
                peak = peak.max(s.load_angle.abs());
            }
            peak
        };
        let first = window(&mut s, 0.05);
        let _ = window(&mut s, 0.1);
        let last = window(&mut s, 0.05);
        println!(
            "K_tor = {factor} K_tor*: largest Re λ {rate:+.3} 1/s; peak |θ_L| {first:.3e} → {last:.3e} rad"
        );
        assert_eq!(rate > 0.0, grows);
        if grows {
            assert!(last > 1.5 * first, "{factor}: {first} → {last}");
        } else {
            assert!(last < 0.67 * first, "{factor}: {first} → {last}");
        }
    }
}

/// The sweep point K_tor = 3, where the predicted amplitude is 22 % above
/// the simulated one, measured: the harmonic balance has exactly the two
/// solutions of the other points (no third branch near the simulated
/// cycle); the simulated cycle is nearly sinusoidal (third harmonic of
/// θ_m/n below 5 % of the fundamental); the saturation's describing function
/// measured in the cycle (fundamental out over fundamental in) is within 3 %
/// of its sinusoidal value in magnitude; the motor torque is saturated over
/// most of the cycle (none of it at K_tor = 2). And the gap closes with the
/// cycle's own complex describing functions: each block's fundamental out
/// over fundamental in, divided by its sinusoidal DF at the same input
/// amplitude, is a factor; the harmonic balance with the four factors
/// predicts the simulated cycle to 3 % in amplitude and 2 % in frequency
/// (as the sinusoidal DFs do at K_tor ≤ 2), and with each factor alone
/// says which block's departure from the sinusoidal hypothesis makes the gap.
#[test]
fn k_tor_3_gap_closes_with_the_cycles_own_describing_functions() {
    use num_complex::Complex64;
    use teleop_sim::joint::analysis::{simulate_limit_cycle, DT};
    use teleop_sim::joint::limit_cycle::{predict, predict_with, DfFactors};
    use teleop_sim::joint::model::{friction, gearbox};
    // The phasor of the DFs' convention: x ≈ Re-part b₁ sin + a₁ cos ↦ b₁ + j a₁.
    let phasor = |xs: &[f64], f: f64, k: f64| {
        let m = xs.len();
        let (mut c, mut s) = (0.0, 0.0);
        for (i, x) in xs.iter().enumerate() {
            let ph = 2.0 * std::f64::consts::PI * k * f * i as f64 * DT;
            c += x * ph.cos();
            s += x * ph.sin();
        }
        Complex64::new(2.0 * s / m as f64, 2.0 * c / m as f64)
    };
    let mut saturated = Vec::new();
    for ktor in [2.0, 3.0] {
        let mut p = example();
        p.ktor = ktor;
        let n = p.gear_ratio;
        let cycles = predict(&p, (5.0, 5000.0), 1e-8, None);
        assert_eq!(cycles.len(), 2, "K_tor {ktor}: {cycles:?}");
        let amp = cycles
            .iter()
            .map(|c| c.gear_angle_amplitude)
            .fold(0.0, f64::max);
        let (sim_amp, f) = simulate_limit_cycle(&p, 1.5 * amp, None).unwrap();
        let start = teleop_sim::joint::analysis::cycle_start(&p, 1.5 * amp);
        // θ_m/n, gear output, θ̇_m, friction, T_s/n, gearbox torque, K_T i, τ_e.
        let mut sig: [Vec<f64>; 8] = Default::default();
        let mut sat = 0usize;
        run(
            &p,
            start,
            None,
            |_| (0.0, 0.0),
            3.0,
            DT,
            |t, s, g| {
                if t >= 1.5 {
                    let ts = g.spring_torque / n;
                    let row = [
                        s.motor_angle / n,
                        s.gear_output,
                        s.motor_speed,
                        friction(s.motor_speed, &p.motor_friction),
                        ts,
                        gearbox(ts, s.motor_speed, &p.gearbox),
                        g.current * p.torque_constant,
                        g.motor_torque,
                    ];
                    for (v, x) in sig.iter_mut().zip(row) {
                        v.push(x);
                    }
                    sat += (g.motor_torque.abs() >= 0.999 * p.saturation.t_max) as usize;
                }
            },
        );
        let m = ((sig[0].len() as f64 * DT * f).floor() / f / DT) as usize;
        let ph: Vec<Complex64> = sig.iter().map(|v| phasor(&v[..m], f, 1.0)).collect();
        let third = phasor(&sig[0][..m], f, 3.0).norm() / ph[0].norm();
        let measured_sat = ph[7] / ph[6];
        let factors = DfFactors {
            saturation: measured_sat / saturation_df(ph[6].norm(), &p.saturation),
            backlash: (ph[1] / ph[0]) / backlash_closed_form(p.backlash.width / ph[0].norm()),
            friction: (ph[3] / ph[2]) / friction_df(ph[2].norm(), &p.motor_friction),
            gearbox: (ph[5] / ph[4]) / gearbox_df(ph[4].norm(), (ph[4] / ph[2]).arg(), &p.gearbox),
        };
        let duty = sat as f64 / sig[0].len() as f64;
        println!(
            "K_tor {ktor}: simulated {sim_amp:.4e} rad, {f:.2} Hz; third harmonic {third:.3}; saturated {:.0} % of the cycle; in-cycle factors: {factors:?}",
            100.0 * duty
        );
        assert!(third < 0.05, "K_tor {ktor}: third harmonic {third}");
        assert!(
            (factors.saturation.norm() - 1.0).abs() < 0.03,
            "{factors:?}"
        );
        saturated.push(duty);
        // The prediction nearest the simulated cycle, with the given factors.
        let nearest = |fs: &DfFactors| {
            predict_with(&p, (5.0, 5000.0), 1e-8, None, fs)
                .into_iter()
                .map(|c| {
                    (
                        c.gear_angle_amplitude / sim_amp - 1.0,
                        c.frequency_hz / f - 1.0,
                    )
                })
                .min_by(|a, b| a.0.abs().total_cmp(&b.0.abs()))
                .expect("a cycle predicted")
        };
        let alone = |pick: &str| {
            let mut fs = DfFactors::default();
            match pick {
                "saturation" => fs.saturation = factors.saturation,
                "backlash" => fs.backlash = factors.backlash,
                "friction" => fs.friction = factors.friction,
                _ => fs.gearbox = factors.gearbox,
            }
            fs
        };
        let sinusoidal = nearest(&DfFactors::default());
        let all = nearest(&factors);
        println!(
            "  sinusoidal DFs: amplitude {:+.1} %, frequency {:+.1} %; the cycle's own: {:+.1} %, {:+.1} %",
            100.0 * sinusoidal.0,
            100.0 * sinusoidal.1,
            100.0 * all.0,
            100.0 * all.1
        );
        for pick in ["saturation", "backlash", "friction", "gearbox"] {
            let e = nearest(&alone(pick));
            println!(
                "  {pick}'s factor alone: amplitude {:+.1} %, frequency {:+.1} %",
                100.0 * e.0,
                100.0 * e.1
            );
        }
        assert!(
            all.0.abs() < 0.03 && all.1.abs() < 0.02,
            "K_tor {ktor}: {all:?}"
        );
    }
    assert!(saturated[0] == 0.0 && saturated[1] > 0.5, "{saturated:?}");
}
