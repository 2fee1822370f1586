//! The run's status while it runs, on standard error: on a terminal one
//! line rewritten twice a second, otherwise a line every few seconds (a
//! log). The control loop leaves a [`Status`] with `try_lock` at 10 Hz
//! (never waits, never allocates); a thread of its own prints it, so the
//! tick never writes to a terminal. Off under `--hand keyboard`, whose
//! status line owns the terminal.
//!
//! ```text
//! operator site: t 3.0 of 12.0 s | linked, engaged | tracking 4.2 mm | felt 1.20 N | holding 0 ticks | refused 0
//! ```

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the line shows, left by the control loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Status {
    /// Run time (s).
    pub t: f64,
    /// The run's length (s), when it has one.
    pub duration: Option<f64>,
    /// A slave state arrived within the last 0.1 s.
    pub linked: bool,
    /// The slave follows (the clutch engaged, the session checked).
    pub engaged: bool,
    /// Slave tool − its target (mm), the newest the operator knows.
    pub tracking_mm: f64,
    /// |F| the operator feels (N).
    pub felt_n: f64,
    /// Ticks the slave was told to hold so far.
    pub holding_ticks: u64,
    /// Messages of the remote refused so far.
    pub refused: u64,
}

impl Status {
    /// The line, without a newline.
    pub fn line(&self) -> String {
        let t = match self.duration {
            Some(d) => format!("t {:.1} of {d:.1} s", self.t),
            None => format!("t {:.1} s", self.t),
        };
        format!(
            "operator site: {t} | {}, {} | tracking {} | felt {:.2} N | holding {} ticks | refused {}",
            if self.linked { "linked" } else { "no link" },
            if self.engaged { "engaged" } else { "not engaged" },
            if self.tracking_mm.is_finite() {
                format!("{:.1} mm", self.tracking_mm)
            } else {
                "-".into()
            },
            self.felt_n,
            self.holding_ticks,
            self.refused
        )
    }
}

/// The printing thread and the slot the loop writes.
#[derive(Debug)]
pub struct Progress {
    status: Arc<Mutex<Option<Status>>>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Seconds between lines that are not on a terminal.
pub const LOG_EVERY_S: f64 = 2.0;

impl Progress {
    /// Starts the printer (`on`: false prints nothing).
    pub fn start(on: bool) -> std::io::Result<Self> {
        let status: Arc<Mutex<Option<Status>>> = Default::default();
        let done = Arc::new(AtomicBool::new(false));
        let thread = if on {
            let (s, d) = (status.clone(), done.clone());
            Some(
                std::thread::Builder::new()
                    .name("progress".into())
                    .spawn(move || print_loop(&s, &d))?,
            )
        } else {
            None
        };
        Ok(Self {
            status,
            done,
            thread,
        })
    }

    /// Leaves the loop's state for the printer (never waits).
    pub fn show(&self, s: Status) {
        if self.thread.is_some() {
            if let Ok(mut g) = self.status.try_lock() {
                *g = Some(s);
            }
        }
    }

    /// Stops the printer; on a terminal the line is left as it was last drawn.
    pub fn finish(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.stop();
    }
}

fn print_loop(status: &Mutex<Option<Status>>, done: &AtomicBool) {
    let tty = std::io::stderr().is_terminal();
    let every = if tty { 0.5 } else { LOG_EVERY_S };
    let mut drawn = false;
    let mut waited = 0.0;
    while !done.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
        waited += 0.1;
        if waited + 1e-9 < every {
            continue;
        }
        waited = 0.0;
        let Some(s) = *status.lock().unwrap_or_else(|e| e.into_inner()) else {
            continue;
        };
        let mut err = std::io::stderr().lock();
        if tty {
            let _ = write!(err, "\r\x1b[2K{}", s.line());
            drawn = true;
        } else {
            let _ = writeln!(err, "{}", s.line());
        }
        let _ = err.flush();
    }
    if drawn {
        let _ = writeln!(std::io::stderr());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_says_each_field() {
        let s = Status {
            t: 3.04,
            duration: Some(12.0),
            linked: true,
            engaged: true,
            tracking_mm: 4.25,
            felt_n: 1.2,
            holding_ticks: 7,
            refused: 2,
        };
        assert_eq!(
            s.line(),
            "operator site: t 3.0 of 12.0 s | linked, engaged | tracking 4.2 mm | felt 1.20 N | holding 7 ticks | refused 2"
        );
        let idle = Status {
            tracking_mm: f64::NAN,
            ..Status::default()
        };
        assert!(idle.line().contains("no link, not engaged | tracking -"));
    }
}
