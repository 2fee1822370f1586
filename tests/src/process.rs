//! Starting the site programs from a test: a process that is killed when
//! the test ends however it ends, the demo runner, skips that fail under
//! CI, free loopback endpoints.

use std::path::PathBuf;

use crate::repo;

pub use operator_site::telemetry::RunSummary as OperatorSummary;
pub use remote_site::run::RunSummary as RemoteSummary;

/// What `operator-site demo --summary FILE` writes: both sites' summaries,
/// the remote program's exit code and the energy the channel created.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct DemoSummary {
    pub operator: OperatorSummary,
    /// Empty (`null` in the file) when the remote wrote none.
    #[serde(deserialize_with = "null_as_default")]
    pub remote: RemoteSummary,
    pub remote_exit: Option<i32>,
    /// NaN (`null`) when the remote wrote no summary.
    #[serde(deserialize_with = "teleop_core::serde_nan::or_nan")]
    pub channel_created_j: f64,
    pub verdict: operator_site::demo::Verdict,
}

fn null_as_default<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Default + serde::Deserialize<'de>,
{
    <Option<T> as serde::Deserialize>::deserialize(d).map(Option::unwrap_or_default)
}

/// Reads a summary file as the type its program wrote; panics naming the
/// file and the field that does not fit.
pub fn read_summary<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> T {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("reading the summary {}: {e}", path.display()));
    parse_summary(&text, &path.display().to_string())
}

/// Parses a summary's JSON as `T`; panics naming `origin` and the error.
pub fn parse_summary<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> T {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("the summary {origin}: {e}\n{text}"))
}

/// A program of this workspace built next to the running test
/// (`target/<profile>/deps/<test>` → `target/<profile>/<name>`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let p = dir.join(name);
    assert!(p.is_file(), "{p:?} is built by `cargo test --workspace`");
    p
}

/// Holds the test binary's one lock while a test that starts programs runs:
/// those tests run one at a time, since each starts 1 kHz loops and two
/// cores shared by all of them would make timing assertions measure the
/// machine instead of the code. (Each test binary has its own lock.)
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// What an `operator-site demo` run left: the summary of both sites
/// (`--summary`), and what the program printed.
#[derive(Debug)]
pub struct DemoRun {
    pub summary: DemoSummary,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `operator-site demo ARGS --summary FILE` from the repository and
/// reads the summary back; panics with the program's output when it fails.
pub fn run_demo<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> DemoRun {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let summary = std::env::temp_dir().join(format!("demo-{}-{n}.json", std::process::id()));
    let out = std::process::Command::new(bin("operator-site"))
        .current_dir(repo())
        .arg("demo")
        .args(args)
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let text = std::fs::read_to_string(&summary).unwrap();
    let _ = std::fs::remove_file(&summary);
    DemoRun {
        summary: parse_summary(&text, "of the demo"),
        stdout,
        stderr,
    }
}

/// A site program started by a test. Dropping it kills and reaps the
/// process, so a failing test leaves nothing running.
#[derive(Debug)]
pub struct SiteProcess {
    child: Option<std::process::Child>,
    /// Where the program writes its JSON summary (`--summary`).
    pub summary: PathBuf,
    /// Its standard error, kept for the failure message.
    pub stderr: PathBuf,
    name: String,
}

impl SiteProcess {
    /// Starts `program` (`remote-site` or `operator-site`) with `args`, a
    /// `--summary` file of its own, standard output discarded and standard
    /// error kept; `tag` names the files.
    pub fn start(program: &str, args: &[String], tag: &str) -> Self {
        Self::start_with_env(program, args, tag, &[])
    }

    /// [`SiteProcess::start`] with the environment variables `env` set.
    pub fn start_with_env(program: &str, args: &[String], tag: &str, env: &[(&str, &str)]) -> Self {
        let dir = std::env::temp_dir();
        let stem = format!("{program}-{tag}-{}", std::process::id());
        let summary = dir.join(format!("{stem}.json"));
        let stderr = dir.join(format!("{stem}.err"));
        let _ = std::fs::remove_file(&summary);
        let child = std::process::Command::new(bin(program))
            .current_dir(repo())
            .args(args)
            .arg("--summary")
            .arg(&summary)
            .envs(env.iter().copied())
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&stderr).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("starting {program}: {e}"));
        Self {
            child: Some(child),
            summary,
            stderr,
            name: format!("{program} {}", args.join(" ")),
        }
    }

    /// `remote-site run` listening on `endpoint`, keys under `prefix`, then `extra`.
    pub fn remote(endpoint: &str, prefix: &str, extra: &[&str], tag: &str) -> Self {
        Self::remote_with_env(endpoint, prefix, extra, tag, &[])
    }

    /// [`SiteProcess::remote`] with the environment variables `env` set.
    pub fn remote_with_env(
        endpoint: &str,
        prefix: &str,
        extra: &[&str],
        tag: &str,
        env: &[(&str, &str)],
    ) -> Self {
        let mut a = args(&["run", "--listen", endpoint, "--prefix", prefix]);
        a.extend(args(extra));
        Self::start_with_env("remote-site", &a, tag, env)
    }

    /// `operator-site run` connecting to `remote` and listening on `listen`,
    /// keys under `prefix`, then `extra`.
    pub fn operator(remote: &str, listen: &str, prefix: &str, extra: &[&str], tag: &str) -> Self {
        let mut a = args(&[
            "run",
            "--connect",
            remote,
            "--listen",
            listen,
            "--prefix",
            prefix,
        ]);
        a.extend(args(extra));
        Self::start("operator-site", &a, tag)
    }

    /// Where the program writes its summary (`--summary`).
    pub fn summary_path(&self) -> &std::path::Path {
        &self.summary
    }

    pub fn id(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    /// Waits until the program's standard error has a line containing
    /// `text` (as `… site: running …` once its loop started), at most
    /// `timeout`; whether it came. Polls, so it waits no longer than needed.
    pub fn wait_for(&self, text: &str, timeout: std::time::Duration) -> bool {
        let start = std::time::Instant::now();
        loop {
            if std::fs::read_to_string(&self.stderr).is_ok_and(|e| e.contains(text)) {
                return true;
            }
            if start.elapsed() > timeout {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    /// Waits until its loop runs (`… site: running`); panics with its
    /// standard error after `timeout` (30 s: a loaded machine is slow, not broken).
    pub fn wait_running(&self) {
        assert!(
            self.wait_for(" site: running at ", std::time::Duration::from_secs(30)),
            "{} did not start its loop:\n{}",
            self.name,
            std::fs::read_to_string(&self.stderr).unwrap_or_default()
        );
    }

    /// Sends `signal` (SIGINT, SIGTERM) to the program.
    pub fn signal(&self, signal: nix::sys::signal::Signal) {
        if let Some(c) = &self.child {
            let pid = nix::unistd::Pid::from_raw(c.id() as i32);
            nix::sys::signal::kill(pid, signal).expect("the program is running");
        }
    }

    /// Kills the process now (SIGKILL), as a crash or a pulled plug would.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Waits for a clean exit and returns the operator site's summary.
    pub fn finish_operator(self) -> OperatorSummary {
        self.finish()
    }

    /// Waits for a clean exit and returns the remote site's summary.
    pub fn finish_remote(self) -> RemoteSummary {
        self.finish()
    }

    /// Waits for a clean exit and returns the summary as `T`; panics with
    /// the program's standard error otherwise.
    pub fn finish<T: serde::de::DeserializeOwned>(mut self) -> T {
        let status = self.child.take().expect("running").wait().expect("wait");
        let err = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        assert!(status.success(), "{} exited {status}:\n{err}", self.name);
        let text = std::fs::read_to_string(&self.summary)
            .unwrap_or_else(|e| panic!("{}: no summary ({e}):\n{err}", self.name));
        let _ = std::fs::remove_file(&self.summary);
        let _ = std::fs::remove_file(&self.stderr);
        parse_summary(&text, &self.name)
    }

    /// Waits for the exit and returns its status and standard error.
    pub fn exit(mut self) -> (std::process::ExitStatus, String) {
        let status = self.child.take().expect("running").wait().expect("wait");
        let err = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let _ = std::fs::remove_file(&self.stderr);
        (status, err)
    }
}

impl Drop for SiteProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The command-line flags of security settings `s` (`--tls-ca FILE`, …).
pub fn security_args(s: &teleop_link::security::SecuritySettings) -> Vec<String> {
    let mut a = Vec::new();
    let mut path = |flag: &str, p: &Option<PathBuf>| {
        if let Some(p) = p {
            a.push(flag.to_string());
            a.push(p.display().to_string());
        }
    };
    path("--tls-ca", &s.tls_ca);
    path("--tls-cert", &s.tls_cert);
    path("--tls-key", &s.tls_key);
    path("--password-file", &s.password_file);
    path("--credentials", &s.credentials_file);
    if let Some(u) = &s.user {
        a.extend(["--user".into(), u.clone()]);
    }
    if let Some(id) = &s.peer_identity {
        a.extend(["--peer-identity".into(), id.clone()]);
    }
    a
}

/// Arguments as owned strings.
pub fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// A test that cannot run here (a missing tool or privilege): under
/// `CI=true` that is a failure, elsewhere a printed skip. Returns so the
/// test can `return` after it.
pub fn skip(reason: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{reason}; CI=true requires it (.ci/run installs and starts what the tests need)");
    }
    println!("skipped: {reason}");
}

/// A TCP endpoint on loopback at a port free now (`tcp/127.0.0.1:PORT`).
pub fn loopback_endpoint() -> String {
    format!(
        "tcp/127.0.0.1:{}",
        teleop_link::transport::free_port().unwrap()
    )
}

/// Whether `python3` imports every module in `modules` (`"rosbags, zenoh"`).
pub fn python_has(modules: &str) -> bool {
    std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A Zenoh router in rmw_zenohd's place (eclipse-zenoh's Python binding in
/// router mode, `tests/ros2/ros2_side.py router`) listening on `endpoint`,
/// up when this returns; killed when dropped.
pub fn zenoh_router(endpoint: &str) -> ProcessGroup {
    use std::io::BufRead;
    let mut cmd = std::process::Command::new("python3");
    cmd.current_dir(repo())
        .args(["tests/ros2/ros2_side.py", "router", "--listen", endpoint])
        .args(["--seconds", "120"])
        .stdout(std::process::Stdio::piped());
    let mut group = ProcessGroup::spawn(&mut cmd).expect("python3");
    let child = group.0.as_mut().expect("just spawned");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.as_mut().expect("piped"))
        .read_line(&mut line)
        .expect("the router's first line");
    assert!(
        line.contains("router"),
        "the router did not start: {line:?}"
    );
    group
}

/// The hiroz ROS 2 peer (`tests/hiroz`, its own workspace: `.ci/run`
/// builds it into the same target folder), or None after [`skip`].
pub fn hiroz_peer() -> Option<PathBuf> {
    let exe = std::env::current_exe().unwrap();
    let built = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("teleop-hiroz-peer");
    let p = std::env::var_os("TELEOP_HIROZ_PEER").map_or(built, PathBuf::from);
    if p.is_file() {
        return Some(p);
    }
    skip(&format!(
        "the hiroz peer {} is not built (cargo build --manifest-path tests/hiroz/Cargo.toml)",
        p.display()
    ));
    None
}

/// The hiroz peer's device driver (`teleop-hiroz-peer device ARGS`),
/// returned once it has said its dead-man (its progress passed on to this
/// test's standard error by the returned thread, which ends with it): a
/// site started after this is a late joiner. Its standard output (the
/// JSON report) is piped.
pub fn hiroz_driver(
    peer: &std::path::Path,
    args: &[&dyn AsRef<std::ffi::OsStr>],
) -> (std::process::Child, std::thread::JoinHandle<()>) {
    let mut driver = std::process::Command::new(peer)
        .arg("device")
        .args(args.iter().map(|a| a.as_ref()))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the hiroz peer");
    let err = driver.stderr.take().expect("piped");
    let (said, heard) = std::sync::mpsc::channel();
    let forward = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            eprintln!("{line}");
            if line.contains("enable published") {
                let _ = said.send(());
            }
        }
    });
    heard
        .recv_timeout(std::time::Duration::from_secs(20))
        .expect("the driver's enable");
    (driver, forward)
}

/// A helper program started by a test in its own process group, killed as
/// a group when dropped (panics included). A launcher such as pyenv's
/// `rerun` shim starts the real program as its child: killing the launcher
/// alone leaves the server running.
#[derive(Debug)]
pub struct ProcessGroup(Option<std::process::Child>);

impl ProcessGroup {
    pub fn spawn(cmd: &mut std::process::Command) -> std::io::Result<Self> {
        use std::os::unix::process::CommandExt;
        cmd.process_group(0).spawn().map(|c| Self(Some(c)))
    }

    /// Kills every process of the group at once (SIGKILL) and reaps the leader.
    pub fn kill_now(&mut self) {
        let Some(mut c) = self.0.take() else { return };
        let _ = std::process::Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", c.id())])
            .stderr(std::process::Stdio::null())
            .status();
        let _ = c.kill();
        let _ = c.wait();
    }

    /// Stops every process of the group: SIGINT (a server flushes what it
    /// writes), then SIGKILL for whatever is left after 5 s; reaps the leader.
    pub fn kill(&mut self) {
        let Some(mut c) = self.0.take() else { return };
        let group = format!("-{}", c.id());
        let signal = |s: &str| {
            std::process::Command::new("kill")
                .args([s, "--", &group])
                .stderr(std::process::Stdio::null())
                .status()
                .is_ok_and(|st| st.success())
        };
        signal("-INT");
        let t0 = std::time::Instant::now();
        while signal("-0") && t0.elapsed() < std::time::Duration::from_secs(5) {
            let _ = c.try_wait();
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        signal("-KILL");
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for ProcessGroup {
    fn drop(&mut self) {
        self.kill();
    }
}
