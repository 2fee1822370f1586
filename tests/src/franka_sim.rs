//! franka-sim (PyPI 1.1.7) as a test's robot: an implementation of the
//! Franka Control Interface (libfranka's protocol v10) over MuJoCo,
//! written apart from this project. Each test starts a server of its own
//! on a free port, with the FR3 model made offline (`tests/franka/fr3_mjcf.py`).
//!
//! Where it is: `TELEOP_FRANKA_SIM` (the bin folder of its venv; `.ci/run`
//! installs it in `~/.cache/franka-sim-venv`, apart from the MuJoCo 3.17
//! the project links: franka-sim pins MuJoCo 3.2 and NumPy 1.26), its
//! model `FR3_MJCF` [`~/.cache/franka-sim-fr3.xml`, made when missing].

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::process::{skip, ProcessGroup};
use crate::repo;

/// A franka-sim server run by a test; dropping it stops it.
#[derive(Debug)]
pub struct FrankaSim {
    group: ProcessGroup,
    pub port: u16,
    pub log: PathBuf,
}

fn home_cache(name: &str) -> PathBuf {
    PathBuf::from(std::env::var("HOME").unwrap_or_else(|_| "/root".into()))
        .join(".cache")
        .join(name)
}

impl FrankaSim {
    /// franka-sim's bin folder, if it is installed.
    pub fn bin() -> Option<PathBuf> {
        let dir = std::env::var_os("TELEOP_FRANKA_SIM")
            .map(PathBuf::from)
            .unwrap_or_else(|| home_cache("franka-sim-venv/bin"));
        dir.join("run-franka-sim-server").exists().then_some(dir)
    }

    /// Starts a server (`--no-gripper --port P`, then `extra`) and waits
    /// until it listens; None (after [`skip`], which fails under `CI=true`)
    /// when franka-sim is not installed.
    pub fn start(tag: &str, extra: &[&str]) -> Option<Self> {
        let Some(bin) = Self::bin() else {
            skip("franka-sim is not installed (TELEOP_FRANKA_SIM, or ~/.cache/franka-sim-venv: .ci/run installs it)");
            return None;
        };
        let mjcf = std::env::var_os("FR3_MJCF")
            .map(PathBuf::from)
            .unwrap_or_else(|| home_cache("franka-sim-fr3.xml"));
        // (Made again when it predates the motors' inertia: fr3_mjcf.py.)
        let current = std::fs::read_to_string(&mjcf).is_ok_and(|t| t.contains("armature"));
        if !current {
            let out = std::process::Command::new(bin.join("python"))
                .arg(repo().join("tests/franka/fr3_mjcf.py"))
                .arg(&mjcf)
                .output()
                .expect("franka-sim's python");
            assert!(
                out.status.success(),
                "making the FR3 model {}: {}",
                mjcf.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let port = teleop_link::transport::free_port().expect("a free port");
        let log = std::env::temp_dir().join(format!(
            "franka-sim-{tag}-{}-{port}.log",
            std::process::id()
        ));
        let file = std::fs::File::create(&log).expect("franka-sim's log");
        let group = ProcessGroup::spawn(
            std::process::Command::new(bin.join("run-franka-sim-server"))
                .args(["--no-gripper", "--port", &port.to_string()])
                .args(extra)
                .env("FR3_MJCF", &mjcf)
                .env("PYTHONUNBUFFERED", "1")
                .stdout(file.try_clone().expect("log"))
                .stderr(file),
        )
        .expect("starting franka-sim");
        let sim = Self { group, port, log };
        let t0 = Instant::now();
        while !sim
            .log_text()
            .contains("Server ready for new client connection")
        {
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "franka-sim did not start within 60 s:\n{}",
                sim.log_text()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        Some(sim)
    }

    /// The robot's address for `--robot`.
    pub fn address(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The lowest real-time factor franka-sim logged ("simulation running
    /// at 0.83x real time"); None when it logged none (it logs below 1).
    pub fn realtime_factor(&self) -> Option<f64> {
        self.log_text()
            .lines()
            .filter_map(|l| {
                let rest = l.split("simulation running at ").nth(1)?;
                rest.split('x').next()?.trim().parse::<f64>().ok()
            })
            .reduce(f64::min)
    }

    /// Kills the server at once (SIGKILL), as a robot that disappears.
    pub fn kill_now(&mut self) {
        self.group.kill_now();
    }
}
