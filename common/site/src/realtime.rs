//! Real-time scheduling of a site's control thread.
//!
//! A 1 kHz control loop on a time-shared Linux thread waits behind every
//! other runnable thread of the machine, its own process's included
//! (measured: docs/DECISIONS.md, "SCHED_FIFO for the control thread").
//! Robot controllers run their loop under `SCHED_FIFO` for that reason, and
//! so do the sites: [`enter`] moves the *calling* thread (the control loop)
//! to `SCHED_FIFO` at the given priority. Call it last, after the Zenoh
//! session, the logger and every other thread have been started: a thread
//! inherits its creator's policy, and those threads must stay time-shared so
//! they can never hold the control loop's core.
//!
//! The loop sleeps between ticks, and Linux keeps 5 % of every second for
//! time-shared threads (`/proc/sys/kernel/sched_rt_runtime_us`), so a
//! runaway loop cannot lock the machine up.

use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityValue, ThreadSchedulePolicy,
};

/// How the control thread asks to be scheduled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RealtimeMode {
    /// Time-shared, like any other thread.
    Off,
    /// `SCHED_FIFO` when the process is allowed to (root or `CAP_SYS_NICE`,
    /// or an `rtprio` limit); otherwise say why and run time-shared.
    #[default]
    Auto,
    /// `SCHED_FIFO` or refuse to start.
    Require,
}

/// `--realtime MODE --realtime-priority P`, the same on both site programs.
#[derive(Clone, Debug, clap::Args)]
#[command(next_help_heading = "Real time")]
pub struct RealtimeArgs {
    /// Scheduling of the control thread: `auto` uses SCHED_FIFO when allowed
    /// (root, CAP_SYS_NICE or an rtprio limit) and says so when not; `require`
    /// refuses to start without it; `off` runs time-shared.
    #[arg(long, value_enum, default_value_t = RealtimeMode::Auto, value_name = "MODE")]
    pub realtime: RealtimeMode,
    /// SCHED_FIFO priority of the control thread (1–98; 99 is left to the
    /// kernel's own threads).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u8).range(1..=98))]
    pub realtime_priority: u8,
}

impl Default for RealtimeArgs {
    fn default() -> Self {
        RealtimeArgs {
            realtime: RealtimeMode::Auto,
            realtime_priority: 80,
        }
    }
}

impl RealtimeArgs {
    /// The same choice as command-line arguments (for a child site).
    pub fn to_args(&self) -> [String; 4] {
        use clap::ValueEnum;
        let mode = self
            .realtime
            .to_possible_value()
            .expect("every mode has a name");
        [
            "--realtime".into(),
            mode.get_name().into(),
            "--realtime-priority".into(),
            self.realtime_priority.to_string(),
        ]
    }
}

/// How the control thread ended up scheduled.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Scheduling {
    /// `SCHED_FIFO` at this priority.
    Fifo(u8),
    /// Time-shared; why, when real-time was asked for and refused.
    Normal(Option<String>),
}

impl Scheduling {
    /// A short label for summaries: `fifo 80`, `normal`, `normal (refused: …)`.
    pub fn label(&self) -> String {
        match self {
            Scheduling::Fifo(p) => format!("fifo {p}"),
            Scheduling::Normal(None) => "normal".into(),
            Scheduling::Normal(Some(why)) => format!("normal (refused: {why})"),
        }
    }
}

/// Schedules the calling thread as `args` asks (see the module docs for
/// when to call it). `Require` fails with the operating system's reason;
/// `Auto` returns it in [`Scheduling::Normal`].
pub fn enter(args: &RealtimeArgs) -> anyhow::Result<Scheduling> {
    if args.realtime == RealtimeMode::Off {
        return Ok(Scheduling::Normal(None));
    }
    let priority = args.realtime_priority.clamp(1, 98);
    match fifo(priority) {
        Ok(()) => Ok(Scheduling::Fifo(priority)),
        Err(why) if args.realtime == RealtimeMode::Require => anyhow::bail!(
            "--realtime require: SCHED_FIFO priority {priority} refused ({why}); run as root, \
             give the program CAP_SYS_NICE, or raise the rtprio limit"
        ),
        Err(why) => Ok(Scheduling::Normal(Some(why))),
    }
}

fn fifo(priority: u8) -> Result<(), String> {
    // ThreadPriorityValue is 0..=99 and maps to the policy's range: for
    // SCHED_FIFO (1..=99) a value p is passed through as priority p.
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| e.to_string())?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| match e {
        thread_priority::Error::OS(code) => std::io::Error::from_raw_os_error(code).to_string(),
        other => other.to_string(),
    })
}

/// Field `n` (numbered from 1, as in proc(5)) of a `/proc/…/stat` line;
/// field 2 is the command name without its parentheses.
pub fn stat_field(stat: &str, n: usize) -> Option<&str> {
    // The command name may hold spaces and parentheses: it ends at the last ')'.
    let (head, rest) = stat.rsplit_once(')')?;
    match n {
        1 => head.split_once(" (").map(|(pid, _)| pid),
        2 => head.split_once('(').map(|(_, name)| name),
        // `rest` starts at field 3.
        _ => rest.split_whitespace().nth(n.checked_sub(3)?),
    }
}

/// A thread's policy and real-time priority from its `stat` line (fields
/// 41 and 40): `(policy, rt_priority)` with policy 0 = normal, 1 = FIFO,
/// 2 = RR, 5 = idle.
pub fn policy_from_stat(stat: &str) -> Option<(u32, u32)> {
    let policy = stat_field(stat, 41)?.parse().ok()?;
    let rt_priority = stat_field(stat, 40)?.parse().ok()?;
    Some((policy, rt_priority))
}

/// The calling thread's policy and priority as the kernel reports them
/// (`/proc/thread-self/stat`), see [`policy_from_stat`].
pub fn current() -> Option<(u32, u32)> {
    policy_from_stat(&std::fs::read_to_string("/proc/thread-self/stat").ok()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_leaves_the_thread_time_shared() {
        let s = std::thread::spawn(|| {
            let s = enter(&RealtimeArgs {
                realtime: RealtimeMode::Off,
                realtime_priority: 80,
            })
            .unwrap();
            (s, current())
        })
        .join()
        .unwrap();
        assert_eq!(s.0, Scheduling::Normal(None));
        assert_eq!(s.1, Some((0, 0)));
    }

    #[test]
    fn auto_gives_fifo_when_allowed_and_the_kernel_agrees() {
        let (s, now) = std::thread::spawn(|| {
            let s = enter(&RealtimeArgs {
                realtime: RealtimeMode::Auto,
                realtime_priority: 42,
            })
            .unwrap();
            (s, current())
        })
        .join()
        .unwrap();
        match s {
            // What we report is what the kernel has.
            Scheduling::Fifo(p) => {
                assert_eq!(p, 42);
                assert_eq!(now, Some((1, 42)));
            }
            // Not allowed here: time-shared, and the reason is given. CI runs
            // as root, where FIFO must be had: there this branch is a failure.
            Scheduling::Normal(why) => {
                assert!(
                    std::env::var("CI").map_or(true, |v| v != "true"),
                    "SCHED_FIFO refused under CI=true: {}",
                    why.as_deref().unwrap_or("no reason given")
                );
                assert!(why.is_some());
                assert_eq!(now, Some((0, 0)));
            }
        }
    }

    #[test]
    fn arguments_parse_back_to_the_same_choice() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            rt: RealtimeArgs,
        }
        use clap::Parser;
        for mode in [RealtimeMode::Off, RealtimeMode::Auto, RealtimeMode::Require] {
            let a = RealtimeArgs {
                realtime: mode,
                realtime_priority: 17,
            };
            let back = Cli::parse_from(std::iter::once("x".to_string()).chain(a.to_args())).rt;
            assert_eq!((back.realtime, back.realtime_priority), (mode, 17));
        }
        let bad = Cli::try_parse_from(["x", "--realtime-priority", "99"]);
        assert!(bad.is_err(), "99 is the kernel's");
        let bad = Cli::try_parse_from(["x", "--realtime", "always"]);
        assert!(bad.is_err());
    }

    #[test]
    fn stat_fields_survive_a_command_name_with_spaces_and_parentheses() {
        // The start of a real stat line, its name changed to "a b) (c".
        let line = "4242 (a b) (c) S 1 4242 4242 0 -1 4194560 120 0 0 0 3 4 0 0 20 0 1 0 \
                    95 5390336 695 18446744073709551615 1 1 0 0 0 0 0 0 0 0 0 0 17 1 80 1 0";
        assert_eq!(stat_field(line, 1), Some("4242"));
        assert_eq!(stat_field(line, 2), Some("a b) (c"));
        assert_eq!(stat_field(line, 3), Some("S"));
        assert_eq!(stat_field(line, 10), Some("120"));
        assert_eq!(stat_field(line, 14), Some("3"));
        assert_eq!(policy_from_stat(line), Some((1, 80)));
        assert_eq!(stat_field(line, 60), None);
    }

    #[test]
    fn labels() {
        assert_eq!(Scheduling::Fifo(80).label(), "fifo 80");
        assert_eq!(Scheduling::Normal(None).label(), "normal");
        assert!(Scheduling::Normal(Some("Operation not permitted".into()))
            .label()
            .contains("refused: Operation not permitted"));
    }
}
