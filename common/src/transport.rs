//! Zenoh sessions and links between the sites (feature `transport`).
//!
//! - Peers: the remote site listens, the operator site connects; multicast
//!   scouting is off unless asked for; TLS, login and access control come
//!   from [`crate::security`]; any other setting (routers…) from a Zenoh
//!   JSON5 file passed through.
//! - Publishers are declared once, `express`, `Priority::RealTime`,
//!   `CongestionControl::Drop` (with a 100 µs wait before dropping).
//! - Receiving never blocks the control loop: a subscriber callback decodes
//!   and checks each sample (wire::StreamFilter) on Zenoh's thread and leaves
//!   the newest accepted message in a one-slot mailbox; the loop takes it with
//!   `try_lock` and skips a tick's read rather than wait. Rejections are
//!   counted there.
//! - Delay, jitter and loss can be inserted in the receive path (delay::DelayLine).

use std::sync::{Arc, Mutex};

use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

use crate::delay::{DelayLine, DelaySettings};
use crate::wire::{RejectCounts, StreamFilter};

/// Where and how to connect.
#[derive(Clone, Debug, Default)]
pub struct SessionSettings {
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `tcp/192.168.1.20:7447`.
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file read first (TLS, routers, access control…).
    pub config_file: Option<std::path::PathBuf>,
    /// Enable multicast scouting (off by default).
    pub multicast: bool,
    /// TLS, login and access control (see [`crate::security`]); all off by default.
    pub security: crate::security::SecuritySettings,
    /// The key prefix of this cell: the space the access-control policy covers.
    pub prefix: String,
}

fn json_list(v: &[String]) -> String {
    let quoted: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// Opens a peer session.
pub fn open(settings: &SessionSettings) -> anyhow::Result<zenoh::Session> {
    let mut c = match &settings.config_file {
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| anyhow::anyhow!("reading the Zenoh config {p:?}: {e}"))?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("Zenoh config `{key}` = {value}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(
        &mut c,
        "scouting/multicast/enabled",
        settings.multicast.to_string(),
    )?;
    if !settings.listen.is_empty() {
        set(&mut c, "listen/endpoints", json_list(&settings.listen))?;
    }
    if !settings.connect.is_empty() {
        set(&mut c, "connect/endpoints", json_list(&settings.connect))?;
    }
    set(
        &mut c,
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
        "100".into(),
    )?;
    let sec = &settings.security;
    sec.validate("security").map_err(anyhow::Error::msg)?;
    sec.check_endpoints(settings.listen.iter().chain(&settings.connect))
        .map_err(anyhow::Error::msg)?;
    if sec.peer_identity.is_some() && settings.prefix.is_empty() {
        anyhow::bail!("access control needs the cell's key prefix");
    }
    for (key, value) in sec
        .zenoh_entries(&settings.prefix)
        .map_err(|e| anyhow::anyhow!("security: {e}"))?
    {
        set(&mut c, &key, value)?;
    }
    zenoh::open(c).wait().map_err(anyhow::Error::from_boxed)
}

/// A real-time publisher of fixed-size messages.
pub struct Sender {
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl std::fmt::Debug for Sender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Sender")
    }
}

impl Sender {
    pub fn new(session: &zenoh::Session, key: &str) -> anyhow::Result<Self> {
        let publisher = session
            .declare_publisher(key.to_string())
            .express(true)
            .priority(Priority::RealTime)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
        Ok(Self { publisher })
    }

    /// Publishes; a full queue drops the message (never blocks for long).
    pub fn send(&self, bytes: &[u8]) -> bool {
        self.publisher.put(bytes.to_vec()).wait().is_ok()
    }
}

/// The receive side of one stream: checks in Zenoh's callback, a one-slot mailbox for the loop.
#[derive(Debug)]
pub struct MailboxState<T> {
    pub filter: StreamFilter,
    /// Decoded messages with their sender session, sequence number and send time, in the inserted delay.
    pub delay: DelayLine<(T, u32, u64, f64)>,
    /// The newest accepted message not yet taken, with its arrival time.
    pub latest: Option<(T, f64)>,
    /// Malformed samples (undecodable), counted with the filter's counts.
    pub counts: RejectCounts,
}

/// A subscriber whose callback decodes with `decode` (returning the message,
/// its sender session, sequence number and send time) into a mailbox.
pub struct Receiver<T> {
    pub mailbox: Arc<Mutex<MailboxState<T>>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl<T> std::fmt::Debug for Receiver<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Receiver")
    }
}

impl<T: Copy + Send + 'static> Receiver<T> {
    /// `clock` returns the receiver's time (s) — the same clock the control loop uses.
    pub fn new(
        session: &zenoh::Session,
        key: &str,
        delay: DelaySettings,
        max_age: f64,
        clock: impl Fn() -> f64 + Send + Sync + 'static,
        decode: impl Fn(&[u8]) -> Result<(T, u32, u64, f64), crate::wire::Reject>
            + Send
            + Sync
            + 'static,
    ) -> anyhow::Result<Self> {
        Self::with_wake(session, key, delay, max_age, clock, decode, None)
    }

    /// As [`Receiver::new`], and `wake` is unparked whenever a message is
    /// accepted into the mailbox: for a thread that answers each message as
    /// it comes (the round-trip bench) instead of polling at a fixed rate.
    pub fn with_wake(
        session: &zenoh::Session,
        key: &str,
        delay: DelaySettings,
        max_age: f64,
        clock: impl Fn() -> f64 + Send + Sync + 'static,
        decode: impl Fn(&[u8]) -> Result<(T, u32, u64, f64), crate::wire::Reject>
            + Send
            + Sync
            + 'static,
        wake: Option<std::thread::Thread>,
    ) -> anyhow::Result<Self> {
        let mailbox = Arc::new(Mutex::new(MailboxState {
            filter: StreamFilter::new(max_age + 2e-3 * delay.jitter_ms),
            delay: DelayLine::new(delay, 4096),
            latest: None,
            counts: RejectCounts::default(),
        }));
        let m = mailbox.clone();
        let subscriber = session
            .declare_subscriber(key.to_string())
            .callback(move |sample| {
                let now = clock();
                // Decode outside the lock: the control loop's try_lock rarely finds it held.
                let decoded = decode(&sample.payload().to_bytes());
                let Ok(mut state) = m.lock() else { return };
                match decoded {
                    Ok(msg) => state.delay.push(now, msg),
                    Err(r) => state.counts.count(r),
                }
                deliver(&mut state, now);
                if state.latest.is_some() {
                    if let Some(t) = &wake {
                        t.unpark();
                    }
                }
            })
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
        Ok(Self {
            mailbox,
            _subscriber: subscriber,
        })
    }

    /// Takes the newest accepted message due by `now`, without blocking
    /// (None if the mailbox is busy this instant or empty).
    pub fn take(&self, now: f64) -> Option<(T, f64)> {
        let mut state = self.mailbox.try_lock().ok()?;
        deliver(&mut state, now);
        state.latest.take()
    }

    /// As [`Receiver::take`], but waits for the mailbox if Zenoh's callback
    /// holds it: for an event-driven reader woken by `with_wake`, never for
    /// the control loop.
    pub fn take_waiting(&self, now: f64) -> Option<(T, f64)> {
        let mut state = self.mailbox.lock().ok()?;
        deliver(&mut state, now);
        state.latest.take()
    }

    /// Counts so far (filter and malformed together).
    pub fn counts(&self) -> RejectCounts {
        let s = self.mailbox.lock().expect("mailbox");
        sum_counts(&s)
    }

    /// As [`Receiver::counts`] without waiting (None if the mailbox is busy): for the control loop.
    pub fn try_counts(&self) -> Option<RejectCounts> {
        self.mailbox.try_lock().ok().map(|s| sum_counts(&s))
    }
}

fn sum_counts<T>(s: &MailboxState<T>) -> RejectCounts {
    let mut c = s.filter.counts;
    c.malformed += s.counts.malformed;
    c.version += s.counts.version;
    c.non_finite += s.counts.non_finite;
    c.absurd += s.counts.absurd;
    c
}

fn deliver<T: Copy>(state: &mut MailboxState<T>, now: f64) {
    let MailboxState {
        filter,
        delay,
        latest,
        ..
    } = state;
    delay.drain_due(now, |(msg, session, seq, sent)| {
        if filter.check(session, seq, sent, now).is_ok() {
            *latest = Some((msg, now));
        }
    });
}

/// Answers every query on `key` with `payload`: the session-start exchange
/// (the remote site serves its [`crate::messages::SlaveInfo`] on
/// `<prefix>/info`). Keep the handle: dropping it undeclares the queryable.
pub fn serve(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    let reply_key = key.to_string();
    session
        .declare_queryable(key.to_string())
        .complete(true)
        .callback(move |query| {
            let _ = query.reply(reply_key.clone(), payload.clone()).wait();
        })
        .wait()
        .map_err(anyhow::Error::from_boxed)
}

/// Asks `key` until a reply that `accept` takes arrives, or `timeout` passes.
/// Queries are repeated: right after `open` the link to the other site, or
/// its queryable's declaration, may not have arrived yet, and a query sent
/// then finishes at once with no reply.
pub fn fetch<T>(
    session: &zenoh::Session,
    key: &str,
    timeout: std::time::Duration,
    accept: impl Fn(&[u8]) -> Result<T, crate::wire::Reject>,
) -> anyhow::Result<T> {
    let start = std::time::Instant::now();
    let mut refused = None;
    while start.elapsed() < timeout {
        let replies = session
            .get(key.to_string())
            .timeout(std::time::Duration::from_millis(500))
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                match accept(&sample.payload().to_bytes()) {
                    Ok(v) => return Ok(v),
                    Err(r) => refused = Some(r),
                }
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    match refused {
        Some(r) => anyhow::bail!("`{key}` answered, but the reply was refused ({r:?})"),
        None => anyhow::bail!(
            "no answer on `{key}` within {timeout:?}: is the other site running and reachable?"
        ),
    }
}

/// A liveliness token marking this site's presence under `key`.
pub fn declare_presence(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(key.to_string())
        .wait()
        .map_err(anyhow::Error::from_boxed)
}

/// A free TCP port on loopback (bind, read, release), for tests and the demo.
pub fn free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// A fixed-rate loop on the wall clock: sleeps to each tick's deadline and
/// counts late ticks (started more than one period after their deadline).
#[derive(Debug)]
pub struct RateLoop {
    epoch: std::time::Instant,
    period: f64,
    tick: u64,
    consecutive: u64,
    pub late_ticks: u64,
    pub max_consecutive_late: u64,
    /// The largest lateness seen (s) and the tick time (s) it happened at.
    pub worst_lateness: f64,
    pub worst_lateness_at: f64,
    /// The same two since [`RateLoop::take_interval`] was last called.
    interval_worst_lateness: f64,
    interval_max_consecutive_late: u64,
}

impl RateLoop {
    pub fn new(epoch: std::time::Instant, period: f64) -> Self {
        Self {
            epoch,
            period,
            tick: 0,
            consecutive: 0,
            late_ticks: 0,
            max_consecutive_late: 0,
            worst_lateness: 0.0,
            worst_lateness_at: 0.0,
            interval_worst_lateness: 0.0,
            interval_max_consecutive_late: 0,
        }
    }

    /// The worst lateness (s) and the longest run of late ticks since the last call; resets both.
    pub fn take_interval(&mut self) -> (f64, u64) {
        let r = (
            self.interval_worst_lateness,
            self.interval_max_consecutive_late,
        );
        self.interval_worst_lateness = 0.0;
        self.interval_max_consecutive_late = self.consecutive;
        r
    }

    /// Waits for the next tick; returns its time since the epoch (s).
    pub fn wait_next(&mut self) -> f64 {
        let deadline =
            self.epoch + std::time::Duration::from_secs_f64(self.tick as f64 * self.period);
        let now = std::time::Instant::now();
        if now < deadline {
            std::thread::sleep(deadline - now);
            self.consecutive = 0;
        } else if now - deadline > std::time::Duration::from_secs_f64(self.period) {
            let late = (now - deadline).as_secs_f64();
            if late > self.worst_lateness {
                self.worst_lateness = late;
                self.worst_lateness_at = self.tick as f64 * self.period;
            }
            self.interval_worst_lateness = self.interval_worst_lateness.max(late);
            self.late_ticks += 1;
            self.consecutive += 1;
            self.max_consecutive_late = self.max_consecutive_late.max(self.consecutive);
            self.interval_max_consecutive_late =
                self.interval_max_consecutive_late.max(self.consecutive);
        } else {
            self.consecutive = 0;
        }
        self.tick += 1;
        self.epoch.elapsed().as_secs_f64()
    }
}
