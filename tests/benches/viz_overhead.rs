//! What Rerun logging costs the control tick: the remote node's tick
//! (impedance, every redundancy objective) alone, and the same tick plus
//! filling a viewer sample and handing it to the logging thread, which
//! writes an .rrd file meanwhile. Usage:
//! `cargo bench -p teleop-tests --bench viz_overhead` (target: median and
//! p99 within 5 %).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Vector3};
use remote_site::lockstep::{default_slave, every_objective, slave_home};
use remote_site::node::RemoteNode;
use remote_site::RemoteConfig;
use teleop_common::arm_io::WristWrench;
use teleop_common::messages::MasterCommand;
use teleop_common::viz::{Sample, Sink, SiteScene, Viz, VizSettings};
use teleop_common::{Twist, Wrench};

struct Rig {
    node: RemoteNode,
    cmd: MasterCommand,
    q: DVector<f64>,
    qd: DVector<f64>,
    wrench: WristWrench,
    k: u64,
}

impl Rig {
    fn new() -> Self {
        let model = default_slave();
        let q = slave_home();
        let config = RemoteConfig {
            redundancy: every_objective(),
            ..Default::default()
        };
        let mut node = RemoteNode::new(model, config, &q).unwrap();
        let s = node.step(0.0, &q, &DVector::zeros(7), None);
        Self {
            node,
            cmd: MasterCommand {
                seq: 0,
                time: 0.0,
                pose: s.pose,
                twist: Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros()),
                elbow: None,
                engaged: true,
                enabled: true,
                session: 1,
                energy_in: 0.0,
                passivity: false,
            },
            qd: DVector::from_element(7, 0.02),
            q,
            wrench: WristWrench {
                wrench_in_sensor: Wrench::new(Vector3::new(1.0, -2.0, 3.0), Vector3::zeros()),
            },
            k: 0,
        }
    }

    fn tick(&mut self, viz: Option<(&Viz, &mut Sample)>) {
        self.k += 1;
        let now = self.k as f64 * 0.001;
        self.cmd.seq = self.k;
        self.cmd.time = now;
        self.node.receive(&self.cmd, now);
        let s = self.node.step(now, &self.q, &self.qd, Some(&self.wrench));
        if let Some((viz, sample)) = viz.filter(|(v, _)| v.wants(now)) {
            // What the remote site's loop does with logging on.
            sample.sim_time = now;
            sample.base = Some([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
            for i in 0..7 {
                sample.q[i] = self.q[i];
            }
            sample.target = Some(teleop_common::viz::pose7(&s.pose));
            sample.arrows[0].vector = (s.wrench.force * 0.01).into();
            sample.arrows[0].shown = true;
            let e = &self.node.controller.status.pose_error;
            for i in 0..13 {
                sample.scalars[i] = e[i % 6];
            }
            viz.offer(sample);
        }
        std::hint::black_box(&s);
    }
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * p) as usize).min(v.len() - 1)]
}

fn bench(c: &mut Criterion) {
    let file = std::env::temp_dir().join(format!("viz-overhead-{}.rrd", std::process::id()));
    let model = default_slave();
    let viz = Viz::start(
        &VizSettings {
            sink: Sink::Save(file.clone()),
            ..Default::default()
        },
        SiteScene {
            site: "remote".into(),
            arm: "slave".into(),
            model,
            base_scale: 1.0,
            rgba: [230, 230, 235, 255],
            scalar_names: (0..13).map(|_| "value").collect(),
            arrow_names: vec!["contact_force"],
            boxes: Vec::new(),
            elbow_frame: None,
        },
    )
    .unwrap();
    let mut sample = Sample::default();
    let mut rig = Rig::new();
    let mut g = c.benchmark_group("remote_tick");
    g.bench_function("without_logging", |b| b.iter(|| rig.tick(None)));
    g.bench_function("with_logging", |b| {
        b.iter(|| rig.tick(Some((&viz, &mut sample))))
    });
    g.finish();

    // Per-tick times, logging off and on in alternating blocks of 1 000 ticks
    // paced at 1 kHz (as in a run: the logger works between ticks).
    let (mut off, mut on) = (Vec::new(), Vec::new());
    for block in 0..20 {
        for _ in 0..1000 {
            let t = Instant::now();
            if block % 2 == 0 {
                rig.tick(None);
                off.push(t.elapsed().as_secs_f64() * 1e6);
            } else {
                rig.tick(Some((&viz, &mut sample)));
                on.push(t.elapsed().as_secs_f64() * 1e6);
            }
            let spent = t.elapsed();
            if spent < Duration::from_millis(1) {
                std::thread::sleep(Duration::from_millis(1) - spent);
            }
        }
    }
    let (off50, off99) = (percentile(&mut off, 0.5), percentile(&mut off, 0.99));
    let (on50, on99) = (percentile(&mut on, 0.5), percentile(&mut on, 0.99));
    println!("remote tick at 1 kHz, 10 000 ticks each:");
    println!("  logging off   p50 {off50:6.2} µs   p99 {off99:6.2} µs");
    println!("  logging on    p50 {on50:6.2} µs   p99 {on99:6.2} µs");
    println!(
        "  change        p50 {:+.1} %   p99 {:+.1} %   (target within 5 %); dropped {}",
        100.0 * (on50 / off50 - 1.0),
        100.0 * (on99 / off99 - 1.0),
        viz.dropped()
    );
    let frames = viz.finish().unwrap();
    println!("  {frames} frames posed into {file:?}");
    let _ = std::fs::remove_file(file);
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench
}
criterion_main!(group);
