//! Real-time scheduling of a site's control thread.
//!
//! A 1 kHz control loop on a time-shared Linux thread waits behind every
//! other runnable thread of the machine, its own process's included (with
//! Rerun logging on, the tick's median rose 17 % time-shared and 4.6 %
//! under FIFO in one measurement, `tests/examples/tick_interference.rs`).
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
        let mode = match self.realtime {
            RealtimeMode::Off => "off",
            RealtimeMode::Auto => "auto",
            RealtimeMode::Require => "require",
        };
        [
            "--realtime".into(),
            mode.into(),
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
        other => format!("{other:?}"),
    })
}

/// The calling thread's policy and priority as the kernel reports them
/// (`/proc/thread-self/stat`, fields 40–41), for tests and summaries:
/// `(policy, rt_priority)` with policy 0 = normal, 1 = FIFO, 2 = RR, 5 = idle.
pub fn current() -> Option<(u32, u32)> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // The command name (field 2) may hold spaces; fields restart after ')'.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3, so field n is fields[n - 3].
    let rt_priority = fields.get(40 - 3)?.parse().ok()?;
    let policy = fields.get(41 - 3)?.parse().ok()?;
    Some((policy, rt_priority))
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
            // Not allowed here: time-shared, and the reason is given.
            Scheduling::Normal(why) => {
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
    fn labels() {
        assert_eq!(Scheduling::Fifo(80).label(), "fifo 80");
        assert_eq!(Scheduling::Normal(None).label(), "normal");
        assert!(Scheduling::Normal(Some("Operation not permitted".into()))
            .label()
            .contains("refused: Operation not permitted"));
    }
}
