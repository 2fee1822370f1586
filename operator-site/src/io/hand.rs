//! A person in the loop at the operator site (`operator-site run --hand`):
//! an input device moves the simulated hand's intent (sim::HandInput), so a
//! person drives the simulated master and feels, through the numbers and in
//! Rerun, what the slave touches.
//!
//! - `ros2-twist`: a `geometry_msgs/msg/Twist` stream on `<namespace>/cmd_vel`
//!   (what `teleop_twist_keyboard` and `joy`'s `teleop_twist_joy` publish),
//!   in rmw_zenoh's format on this site's session: the intent moves at
//!   `--twist-scale` × the linear velocity; silence for 0.5 s stops it; a
//!   non-finite or absurd Twist is refused and counted.
//! - `keyboard`: keys in this terminal (crossterm): arrows move the intent
//!   along ±x and ±y of the master frame, page up/down along ±z, by
//!   `--key-step` per press; space opens and closes the clutch; q (or
//!   Ctrl-C) ends the run cleanly with its summary. One status line shows
//!   the felt force and the link's state.
//!
//! Either moves a target the hand's intent walks to no faster than
//! `--intent-speed` (`SimMaster::with_input`). A Cartesian haptic device is
//! not a hand but the master itself: `--driver haptic-ros2` ([`crate::io::haptic`]).
//!
//! Neither waits in the tick: the device's own thread (Zenoh's callback, the
//! terminal reader) leaves its latest state behind a mutex the tick only
//! `try_lock`s.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use teleop_link::ros2 as wire;
use teleop_sim::{HandCommand, HandInput};
use zenoh::Wait;

/// `--hand`: what moves the simulated master's hand.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Hand {
    /// The scenario's simulated hand alone.
    #[default]
    Sim,
    /// A ROS 2 Twist stream on `<namespace>/cmd_vel` moves the hand's intent.
    Ros2Twist,
    /// Keys in this terminal move the hand's intent.
    Keyboard,
}

/// A Twist older than this stops the intent (as cmd_vel consumers do).
pub const TWIST_TIMEOUT: Duration = Duration::from_millis(500);

/// The fastest a Twist may ask for before it is refused (m/s, rad/s): no
/// teleop_twist_* node sends more; a larger number is a bug or an attack.
pub const MAX_TWIST: f64 = 10.0;

/// `--hand ros2-twist`. A Twist with a non-finite or absurd number
/// (beyond [`MAX_TWIST`]) is refused and counted, never fatal; the hand's
/// intent itself moves no faster than the simulated master allows
/// (`SimMaster::with_input`).
#[derive(Debug)]
pub struct TwistInput {
    latest: Arc<Mutex<Option<(wire::Twist, Instant)>>>,
    refused: Arc<std::sync::atomic::AtomicU64>,
    scale: f64,
    velocity: Vector3<f64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

/// Whether a Twist is one to follow: finite, within [`MAX_TWIST`].
pub fn plausible(t: &wire::Twist) -> bool {
    let v = [
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    ];
    v.iter().all(|x| x.is_finite() && x.abs() <= MAX_TWIST)
}

impl TwistInput {
    /// Subscribes to `<namespace>/cmd_vel` in `settings.domain` and declares
    /// the subscription's liveliness token (node `teleop_operator`).
    pub fn start(
        session: &zenoh::Session,
        settings: &teleop_site::ros2::Ros2Settings,
        scale: f64,
    ) -> anyhow::Result<Self> {
        let topic = wire::qualified(&settings.namespace, "cmd_vel");
        let key = wire::topic_key(settings.domain, &topic, &wire::TWIST);
        let latest: Arc<Mutex<Option<(wire::Twist, Instant)>>> = Default::default();
        let refused: Arc<std::sync::atomic::AtomicU64> = Default::default();
        let (slot, no) = (latest.clone(), refused.clone());
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(
                move |s| match wire::decode::<wire::Twist>(&s.payload().to_bytes()) {
                    Ok(t) if plausible(&t) => {
                        if let Ok(mut g) = slot.lock() {
                            *g = Some((t, Instant::now()));
                        }
                    }
                    _ => {
                        no.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                },
            )
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribing to `{key}`: {e}"))?;
        let node = teleop_site::ros2::node_of(session, settings, "teleop_operator");
        let lv = node.endpoint_token(100, wire::Role::Subscriber, &topic, &wire::TWIST);
        let mut tokens = vec![teleop_site::ros2::declare_token(session, lv)?];
        if !settings.enabled {
            // Without the site's own ROS 2 publishing, the node's token is ours to declare.
            tokens.push(teleop_site::ros2::declare_token(
                session,
                node.node_token(),
            )?);
        }
        tracing::info!(
            "operator site: the hand follows {topic} (geometry_msgs/msg/Twist) × {scale}"
        );
        Ok(Self {
            latest,
            refused,
            scale,
            velocity: Vector3::zeros(),
            _subscriber: subscriber,
            _tokens: tokens,
        })
    }

    /// A counter of the Twists refused so far (shared with the subscriber).
    pub fn refused(&self) -> Arc<std::sync::atomic::AtomicU64> {
        self.refused.clone()
    }
}

impl HandInput for TwistInput {
    fn poll(&mut self, _dt: f64) -> HandCommand {
        if let Ok(g) = self.latest.try_lock() {
            self.velocity = match *g {
                Some((t, at)) if at.elapsed() < TWIST_TIMEOUT => {
                    Vector3::new(t.linear.x, t.linear.y, t.linear.z) * self.scale
                }
                _ => Vector3::zeros(),
            };
        }
        HandCommand {
            intent_velocity: self.velocity,
            ..Default::default()
        }
    }
}

/// What the status line shows, left by the control loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DeviceStatus {
    pub t: f64,
    pub felt_n: f64,
    pub linked: bool,
    pub engaged: bool,
    pub clutch_open: bool,
}

#[derive(Debug, Default)]
struct Keys {
    step: Vector3<f64>,
    clutch_open: bool,
    intent: Vector3<f64>,
}

/// `--hand keyboard`: the tick's end.
#[derive(Debug)]
pub struct KeyboardInput {
    keys: Arc<Mutex<Keys>>,
    clutch_open: bool,
}

impl HandInput for KeyboardInput {
    fn poll(&mut self, _dt: f64) -> HandCommand {
        let mut step = Vector3::zeros();
        if let Ok(mut k) = self.keys.try_lock() {
            step = std::mem::take(&mut k.step);
            self.clutch_open = k.clutch_open;
        }
        HandCommand {
            intent_step: step,
            clutch_open: self.clutch_open,
            ..Default::default()
        }
    }
}

/// `--hand keyboard`: the terminal's end, a thread reading keys and
/// drawing the status line. Dropping it restores the terminal.
#[derive(Debug)]
pub struct KeyboardUi {
    status: Arc<Mutex<DeviceStatus>>,
    quit: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl KeyboardUi {
    /// Puts the terminal in raw mode and starts the reader; `step` is the intent's move per key (m).
    pub fn start(step: f64) -> anyhow::Result<(KeyboardInput, KeyboardUi)> {
        crossterm::terminal::enable_raw_mode()
            .map_err(|e| anyhow::anyhow!("--hand keyboard needs a terminal: {e}"))?;
        let keys: Arc<Mutex<Keys>> = Default::default();
        let status: Arc<Mutex<DeviceStatus>> = Default::default();
        let quit = Arc::new(AtomicBool::new(false));
        let done = Arc::new(AtomicBool::new(false));
        let (k, s, q, d) = (keys.clone(), status.clone(), quit.clone(), done.clone());
        let thread = std::thread::Builder::new()
            .name("keyboard".into())
            .spawn(move || read_keys(step, &k, &s, &q, &d))?;
        print!("keys: arrows ±x ±y, page up/down ±z, space clutch, q quit\r\n");
        Ok((
            KeyboardInput {
                keys,
                clutch_open: false,
            },
            KeyboardUi {
                status,
                quit,
                done,
                thread: Some(thread),
            },
        ))
    }

    /// Whether the person asked to quit.
    pub fn quit(&self) -> bool {
        self.quit.load(Ordering::Relaxed)
    }

    /// Leaves the loop's state for the status line (never waits).
    pub fn show(&self, s: &DeviceStatus) {
        if let Ok(mut g) = self.status.try_lock() {
            *g = *s;
        }
    }
}

impl Drop for KeyboardUi {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = crossterm::terminal::disable_raw_mode();
        print!("\r\n");
        let _ = std::io::stdout().flush();
    }
}

fn read_keys(
    step: f64,
    keys: &Mutex<Keys>,
    status: &Mutex<DeviceStatus>,
    quit: &AtomicBool,
    done: &AtomicBool,
) {
    use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    while !done.load(Ordering::Relaxed) {
        if event::poll(Duration::from_millis(100)).unwrap_or(false) {
            if let Ok(Event::Key(k)) = event::read() {
                if k.kind == KeyEventKind::Release {
                    continue;
                }
                let d = match k.code {
                    KeyCode::Right => Vector3::x(),
                    KeyCode::Left => -Vector3::x(),
                    KeyCode::Up => Vector3::y(),
                    KeyCode::Down => -Vector3::y(),
                    KeyCode::PageUp => Vector3::z(),
                    KeyCode::PageDown => -Vector3::z(),
                    _ => Vector3::zeros(),
                } * step;
                let mut g = keys.lock().unwrap_or_else(|e| e.into_inner());
                g.step += d;
                g.intent += d;
                match k.code {
                    KeyCode::Char(' ') => g.clutch_open = !g.clutch_open,
                    KeyCode::Char('q') => quit.store(true, Ordering::Relaxed),
                    KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => {
                        quit.store(true, Ordering::Relaxed)
                    }
                    _ => {}
                }
            }
        }
        let s = *status.lock().unwrap_or_else(|e| e.into_inner());
        let i = keys.lock().map(|g| g.intent).unwrap_or_default();
        print!(
            "\r\x1b[2Kt {:6.1} s | felt {:5.2} N | {} | {} | clutch {} | intent {:+.3} {:+.3} {:+.3} m",
            s.t,
            s.felt_n,
            if s.linked { "linked" } else { "no link" },
            if s.engaged { "engaged" } else { "not engaged" },
            if s.clutch_open { "open" } else { "closed" },
            i.x,
            i.y,
            i.z
        );
        let _ = std::io::stdout().flush();
    }
}
