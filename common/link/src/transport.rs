//! Zenoh sessions and links between the sites (feature `zenoh`).
//!
//! - Peers: the remote site listens, the operator site connects; multicast
//!   scouting is off unless asked for; TLS, login and access control come
//!   from [`crate::security`]; any other setting (routers…) from a Zenoh
//!   JSON5 file passed through.
//! - Publishers are declared once, `express`, `Priority::RealTime`,
//!   `CongestionControl::Drop` (with a 100 µs wait before dropping), over
//!   Zenoh's low-latency unicast transport (QoS off; a JSON5 file that sets
//!   `lowlatency` or `qos` keeps its own choice).
//! - Sending never allocates or waits in the control loop: [`Sender::send`]
//!   copies the message into a lock-free queue and wakes the sender's own
//!   thread, which makes Zenoh's `put` (eight allocations a message with a
//!   subscriber connected, and Zenoh's locks) away from the loop.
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
pub use zenoh::Session;

use crate::site_clock::SiteClock;
pub use crate::stream_filter::Arrival;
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
    /// A Zenoh client of the routers in `connect` instead of a peer (it
    /// listens nowhere; the router relays and enforces its own policy).
    pub client: bool,
}

fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).expect("strings serialise")
}

/// Why a session, a sender, a receiver or a query could not be had.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("reading the Zenoh config {path}: {message}")]
    ConfigFile { path: String, message: String },
    #[error("Zenoh config `{key}` = {value}: {message}")]
    ConfigKey {
        key: String,
        value: String,
        message: String,
    },
    #[error(transparent)]
    Security(#[from] crate::security::SecurityError),
    #[error("security: {0}")]
    AccessControl(String),
    #[error("`{key}` answered, but the reply was refused ({reason})")]
    Refused {
        key: String,
        reason: crate::wire::Reject,
    },
    #[error("no answer on `{key}` within {seconds} s: is the other site running and reachable?")]
    NoAnswer { key: String, seconds: f64 },
    #[error("no answer on `{key}` within {seconds} s: the TLS link to the other site fails:\n  {}", findings.join("\n  "))]
    TlsRefused {
        key: String,
        seconds: f64,
        findings: Vec<String>,
    },
    #[error("Zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
    #[error("starting a sender's thread: {0}")]
    Thread(String),
}

/// Opens a peer session.
pub fn open(settings: &SessionSettings) -> Result<zenoh::Session, TransportError> {
    let mut c = match &settings.config_file {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| TransportError::ConfigFile {
            path: p.display().to_string(),
            message: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    // A file that chooses the unicast transport keeps its choice.
    let file_chooses_transport = settings.config_file.as_ref().is_some_and(|p| {
        std::fs::read_to_string(p).is_ok_and(|t| t.contains("lowlatency") || t.contains("qos"))
    });
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| TransportError::ConfigKey {
                key: key.into(),
                value: value.clone(),
                message: e.to_string(),
            })
    };
    if settings.client && !settings.listen.is_empty() {
        return Err(TransportError::ConfigKey {
            key: "listen/endpoints".into(),
            value: json_list(&settings.listen),
            message: "a Zenoh client listens nowhere: connect it to a router".into(),
        });
    }
    let mode = if settings.client { "client" } else { "peer" };
    set(&mut c, "mode", format!("\"{mode}\""))?;
    set(
        &mut c,
        "scouting/multicast/enabled",
        settings.multicast.to_string(),
    )?;
    // Zenoh's peer default listens on every interface (`tcp/[::]:0`): with
    // no --listen and no file, this site listens nowhere. Under mutual TLS
    // with a peer identity, each listener keeps a session for that identity
    // (the patched TLS link's admission: other certificates get at most
    // MAX_SESSIONS − 1, so idle observers cannot lock the peer out).
    if !settings.client && (!settings.listen.is_empty() || settings.config_file.is_none()) {
        let listen: Vec<String> = match (&settings.security.peer_identity, settings.security.tls())
        {
            (Some(id), true) => settings
                .listen
                .iter()
                .map(|e| reserved_endpoint(e, id))
                .collect(),
            _ => settings.listen.clone(),
        };
        set(&mut c, "listen/endpoints", json_list(&listen))?;
    }
    if !settings.connect.is_empty() {
        set(&mut c, "connect/endpoints", json_list(&settings.connect))?;
    }
    set(
        &mut c,
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
        "100".into(),
    )?;
    // Zenoh's low-latency unicast transport (it needs QoS off): measured the
    // fastest of Zenoh's options on TCP, UDP and mTLS (docs/MEASUREMENTS.md,
    // "The transport"). Both ends must ask for it, or the link falls back
    // to the standard transport.
    if !file_chooses_transport {
        set(&mut c, "transport/unicast/lowlatency", "true".into())?;
        set(&mut c, "transport/unicast/qos/enabled", "false".into())?;
    }
    // Input limits: the sites exchange messages of at most 224 bytes, so a
    // reassembled message may be 64 KiB (Zenoh's default is 1 GiB), and a
    // site has one peer plus a few observers (Zenoh's default: 1 000 sessions).
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        MAX_MESSAGE_SIZE.to_string(),
    )?;
    set(
        &mut c,
        "transport/unicast/max_sessions",
        MAX_SESSIONS.to_string(),
    )?;
    let sec = &settings.security;
    sec.validate("security")?;
    if sec.peer_identity.is_some() && settings.prefix.is_empty() {
        return Err(TransportError::AccessControl(
            "access control needs the cell's key prefix".into(),
        ));
    }
    for (key, value) in sec
        .zenoh_entries(&settings.prefix)
        .map_err(TransportError::AccessControl)?
    {
        set(&mut c, &key, value)?;
    }
    // Every endpoint the session will use, the JSON5 file's included.
    let mut endpoints = endpoints_of(&c, "listen/endpoints", mode)?;
    endpoints.extend(endpoints_of(&c, "connect/endpoints", mode)?);
    sec.check_endpoints(&endpoints)?;
    sec.check_exposure(&endpoints)?;
    zenoh::open(c).wait().map_err(TransportError::Zenoh)
}

/// Largest message a site accepts after reassembly (bytes).
pub const MAX_MESSAGE_SIZE: usize = 65_536;
/// Most sessions a site accepts: its peer, a few observers, routers (a ROS 2
/// graph reaches a site through one router, docs/ROS2.md). Under mutual
/// TLS with a peer identity one of them is kept for the peer.
pub const MAX_SESSIONS: usize = 16;

/// A `tls/` listen endpoint with the admission rule that keeps a session
/// for `identity` (`#teleop_reserve=…;teleop_max_others=…`, added to any
/// configuration the endpoint already has).
pub fn reserved_endpoint(endpoint: &str, identity: &str) -> String {
    let rule = format!(
        "{}={identity};{}={}",
        zenoh_link_tls::RESERVE_KEY,
        zenoh_link_tls::MAX_OTHERS_KEY,
        MAX_SESSIONS - 1
    );
    if !endpoint.starts_with("tls/") {
        return endpoint.to_string();
    }
    match endpoint.split_once('#') {
        Some((locator, config)) if !config.is_empty() => format!("{locator}#{config};{rule}"),
        Some((locator, _)) => format!("{locator}#{rule}"),
        None => format!("{endpoint}#{rule}"),
    }
}

/// The endpoints under `key` of a merged configuration: a list, or a
/// per-mode object whose `mode` list applies (`peer` or `client`).
fn endpoints_of(c: &zenoh::Config, key: &str, mode: &str) -> Result<Vec<String>, TransportError> {
    let bad = |value: &str, message: String| TransportError::ConfigKey {
        key: key.into(),
        value: value.into(),
        message,
    };
    let text = c.get_json(key).map_err(|e| bad("?", e.to_string()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(&text, e.to_string()))?;
    let list = match &v {
        serde_json::Value::Object(m) => m.get(mode).cloned().unwrap_or_default(),
        other => other.clone(),
    };
    Ok(list
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|e| e.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default())
}

/// A real-time publisher of fixed-size messages.
pub struct Sender {
    queue: Arc<SendQueue>,
    worker: Option<std::thread::JoinHandle<()>>,
}

/// What the control thread and a sender's thread share.
struct SendQueue {
    /// The newest messages, oldest first; a full queue gives up its oldest.
    slots: crossbeam_queue::ArrayQueue<SendSlot>,
    /// Messages given up to make room (the thread fell behind).
    displaced: std::sync::atomic::AtomicU64,
    stop: std::sync::atomic::AtomicBool,
}

impl SendQueue {
    /// The sender's thread: puts each queued message in order, parks when
    /// the queue is empty, and returns once stopped with the queue drained
    /// (a site's last message, a disengage or a hold, still goes out).
    fn serve(&self, mut put: impl FnMut(&[u8])) {
        loop {
            while let Some(slot) = self.slots.pop() {
                put(&slot.bytes[..slot.len]);
            }
            if self.stop.load(std::sync::atomic::Ordering::Acquire) && self.slots.is_empty() {
                return;
            }
            std::thread::park();
        }
    }
}

/// One message, inline (no allocation to queue it).
#[derive(Clone, Copy)]
struct SendSlot {
    len: usize,
    bytes: [u8; MAX_PAYLOAD],
}

/// Messages a sender holds for its thread: four ticks' worth. Each is a
/// whole state, so when the thread falls further behind the oldest go.
const SEND_QUEUE: usize = 4;

impl std::fmt::Debug for Sender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Sender")
    }
}

impl Sender {
    /// Declares the publisher and starts its thread, named `send` and the
    /// key's last part (`send master`: Linux keeps 15 bytes of a thread's
    /// name); time-shared: made before a site's control thread turns
    /// real-time, it does not inherit the control thread's policy.
    pub fn new(session: &zenoh::Session, key: &str) -> Result<Self, TransportError> {
        let publisher = session
            .declare_publisher(key.to_string())
            .express(true)
            .priority(Priority::RealTime)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(TransportError::Zenoh)?;
        let queue = Arc::new(SendQueue {
            slots: crossbeam_queue::ArrayQueue::new(SEND_QUEUE),
            displaced: Default::default(),
            stop: Default::default(),
        });
        let q = queue.clone();
        let worker = std::thread::Builder::new()
            .name(format!("send {}", key.rsplit('/').next().unwrap_or(key)))
            .spawn(move || {
                q.serve(|bytes| {
                    let _ = publisher.put(bytes).wait();
                })
            })
            .map_err(|e| TransportError::Thread(e.to_string()))?;
        Ok(Self {
            queue,
            worker: Some(worker),
        })
    }

    /// Queues `bytes` for the sender's thread and wakes it: no allocation,
    /// no lock, no wait. False for a message longer than [`MAX_PAYLOAD`]
    /// (not sent); a full queue gives up its oldest message to take this
    /// one (see [`Sender::displaced`]).
    pub fn send(&self, bytes: &[u8]) -> bool {
        if bytes.len() > MAX_PAYLOAD {
            return false;
        }
        let mut slot = SendSlot {
            len: bytes.len(),
            bytes: [0; MAX_PAYLOAD],
        };
        slot.bytes[..bytes.len()].copy_from_slice(bytes);
        if self.queue.slots.force_push(slot).is_some() {
            self.queue
                .displaced
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        if let Some(w) = &self.worker {
            w.thread().unpark();
        }
        true
    }

    /// Messages given up because the sender's thread fell four behind.
    pub fn displaced(&self) -> u64 {
        self.queue
            .displaced
            .load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Drop for Sender {
    /// Sends what is queued, then ends the thread.
    fn drop(&mut self) {
        self.queue
            .stop
            .store(true, std::sync::atomic::Ordering::Release);
        if let Some(w) = self.worker.take() {
            w.thread().unpark();
            let _ = w.join();
        }
    }
}

/// How one receive path treats what arrives.
#[derive(Clone, Copy, Debug)]
pub struct ReceivePath {
    /// Delay, jitter and loss inserted (tests, demonstrations).
    pub delay: DelaySettings,
    /// The stream filter's `max_age` before jitter (s) [0.05].
    pub max_age: f64,
    /// The site's clock: arrivals are read on it.
    pub clock: SiteClock,
    /// From this run time on (s), everything received is dropped (`--cut-after`).
    pub cut_after: Option<f64>,
}

impl ReceivePath {
    pub fn new(delay: DelaySettings, clock: SiteClock) -> Self {
        Self {
            delay,
            max_age: 0.05,
            clock,
            cut_after: None,
        }
    }
}

/// Payloads longer than this are refused before they are copied (bytes).
pub const MAX_PAYLOAD: usize = 1024;

/// The receive side of one stream: checks in Zenoh's callback, a one-slot mailbox for the loop.
#[derive(Debug)]
pub struct MailboxState<T> {
    pub filter: StreamFilter,
    /// Decoded messages with their sender session, sequence number and send time, in the inserted delay.
    pub delay: DelayLine<(T, u32, u64, f64)>,
    /// The newest accepted message not yet taken.
    pub latest: Option<Arrival<T>>,
    /// Malformed samples (undecodable), counted with the filter's counts.
    pub counts: RejectCounts,
    /// Samples dropped by `--cut-after`.
    pub cut: u64,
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

type Decoder<T> = dyn Fn(&[u8]) -> Result<(T, u32, u64, f64), crate::wire::Reject> + Send + Sync;

impl<T: Copy + Send + 'static> Receiver<T> {
    pub fn new(
        session: &zenoh::Session,
        key: &str,
        path: ReceivePath,
        decode: impl Fn(&[u8]) -> Result<(T, u32, u64, f64), crate::wire::Reject>
            + Send
            + Sync
            + 'static,
    ) -> Result<Self, TransportError> {
        Self::with_wake(session, key, path, Box::new(decode), None)
    }

    /// As [`Receiver::new`], and `wake` is unparked whenever a message is
    /// accepted into the mailbox: for a thread that answers each message as
    /// it comes (the round-trip bench) instead of polling at a fixed rate.
    pub fn with_wake(
        session: &zenoh::Session,
        key: &str,
        path: ReceivePath,
        decode: Box<Decoder<T>>,
        wake: Option<std::thread::Thread>,
    ) -> Result<Self, TransportError> {
        let mailbox = Arc::new(Mutex::new(MailboxState {
            filter: StreamFilter::new(path.max_age + 2e-3 * path.delay.jitter_ms),
            delay: DelayLine::new(path.delay, 4096),
            latest: None,
            counts: RejectCounts::default(),
            cut: 0,
        }));
        let m = mailbox.clone();
        let clock = path.clock;
        let cut_after = path.cut_after;
        let key_name = key.to_string();
        let subscriber = session
            .declare_subscriber(key.to_string())
            .callback(move |sample| {
                if cut_after.is_some_and(|c| clock.run_time() >= c) {
                    if let Ok(mut state) = m.lock() {
                        state.cut += 1;
                    }
                    return;
                }
                let now = clock.now();
                // Length first: an oversized payload is never copied.
                let payload = sample.payload();
                let decoded = if payload.len() > MAX_PAYLOAD {
                    Err(crate::wire::Reject::Length)
                } else {
                    // Decode outside the lock: the control loop's try_lock rarely finds it held.
                    decode(&payload.to_bytes())
                };
                // At `debug`, what the filter did is said after the lock is let go.
                let mut notes = tracing::enabled!(tracing::Level::DEBUG).then(Vec::new);
                {
                    let Ok(mut state) = m.lock() else { return };
                    match decoded {
                        Ok(msg) => state.delay.push(now, msg),
                        Err(r) => {
                            state.counts.count(r);
                            if let Some(n) = &mut notes {
                                n.push(format!("refused a message: {r}"));
                            }
                        }
                    }
                    deliver_noting(&mut state, now, notes.as_mut());
                    if state.latest.is_some() {
                        if let Some(t) = &wake {
                            t.unpark();
                        }
                    }
                }
                for n in notes.iter().flatten() {
                    tracing::debug!("`{key_name}`: {n}");
                }
            })
            .wait()
            .map_err(TransportError::Zenoh)?;
        Ok(Self {
            mailbox,
            _subscriber: subscriber,
        })
    }

    /// Takes the newest accepted message due by `now` (site clock), without
    /// blocking (None if the mailbox is busy this instant or empty).
    pub fn take(&self, now: f64) -> Option<Arrival<T>> {
        let mut state = self.mailbox.try_lock().ok()?;
        deliver(&mut state, now);
        state.latest.take()
    }

    /// As [`Receiver::take`], but waits for the mailbox if Zenoh's callback
    /// holds it: for an event-driven reader woken by `with_wake`, never for
    /// the control loop.
    pub fn take_waiting(&self, now: f64) -> Option<Arrival<T>> {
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

    /// The end-of-run view of the stream: counts, clock estimate, restarts, cut samples.
    pub fn report(&self) -> StreamReport {
        let s = self.mailbox.lock().expect("mailbox");
        StreamReport {
            counts: sum_counts(&s),
            clock: s.filter.clock(),
            restarts: s.filter.restarts,
            cut: s.cut,
        }
    }
}

/// What a receive path saw over a run (for summaries).
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StreamReport {
    pub counts: RejectCounts,
    pub clock: crate::stream_filter::ClockEstimate,
    pub restarts: u64,
    /// Samples dropped by `--cut-after`.
    pub cut: u64,
}

fn sum_counts<T>(s: &MailboxState<T>) -> RejectCounts {
    let mut c = s.filter.counts;
    c.add_decoder(&s.counts);
    c
}

fn deliver<T: Copy>(state: &mut MailboxState<T>, now: f64) {
    deliver_noting(state, now, None);
}

/// [`deliver`], noting in `notes` (when given: Zenoh's thread at `debug`,
/// never the control loop) each refusal and each sender session followed.
fn deliver_noting<T: Copy>(
    state: &mut MailboxState<T>,
    now: f64,
    mut notes: Option<&mut Vec<String>>,
) {
    let MailboxState {
        filter,
        delay,
        latest,
        ..
    } = state;
    // A message is read at its arrival: the callback's time, or with an
    // inserted delay the time the delay line delivered it (not when the loop
    // next looked), so the remote's phase lock sees arrivals as a link with
    // that delay would give them.
    delay.drain_due(now, |at, (msg, session, seq, sent)| {
        let followed = filter.followed();
        match filter.check(session, seq, sent, at) {
            Ok(age) => {
                *latest = Some(Arrival { msg, at, age });
                if let (Some(n), true) = (notes.as_deref_mut(), followed != Some(session)) {
                    n.push(match followed {
                        None => format!("following sender session {session:08x}"),
                        Some(old) => format!(
                            "following sender session {session:08x} (session {old:08x} went silent: a restarted site)"
                        ),
                    });
                }
            }
            Err(r) => {
                if let Some(n) = notes.as_deref_mut() {
                    n.push(format!("refused a message of session {session:08x}, seq {seq}: {r}"));
                }
            }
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
) -> Result<zenoh::query::Queryable<()>, TransportError> {
    let reply_key = key.to_string();
    session
        .declare_queryable(key.to_string())
        .complete(true)
        .callback(move |query| {
            let _ = query.reply(reply_key.clone(), payload.clone()).wait();
        })
        .wait()
        .map_err(TransportError::Zenoh)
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
) -> Result<T, TransportError> {
    let start = std::time::Instant::now();
    let mut refused = None;
    while start.elapsed() < timeout {
        let replies = session
            .get(key.to_string())
            .timeout(std::time::Duration::from_millis(500))
            .wait()
            .map_err(TransportError::Zenoh)?;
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
    Err(match refused {
        Some(reason) => TransportError::Refused {
            key: key.into(),
            reason,
        },
        None => TransportError::NoAnswer {
            key: key.into(),
            seconds: timeout.as_secs_f64(),
        },
    })
}

/// `e`, or for an answer that did not come over `tls/` endpoints, what a
/// TLS handshake to each says ([`crate::tls_check::explain_silence`]).
pub fn explain(e: TransportError, settings: &SessionSettings) -> TransportError {
    match e {
        TransportError::NoAnswer { key, seconds } => {
            let findings = crate::tls_check::explain_silence(&settings.security, &settings.connect);
            if findings.is_empty() {
                TransportError::NoAnswer { key, seconds }
            } else {
                TransportError::TlsRefused {
                    key,
                    seconds,
                    findings,
                }
            }
        }
        other => other,
    }
}

/// A liveliness token marking this site's presence under `key`.
pub fn declare_presence(
    session: &zenoh::Session,
    key: &str,
) -> Result<zenoh::liveliness::LivelinessToken, TransportError> {
    session
        .liveliness()
        .declare_token(key.to_string())
        .wait()
        .map_err(TransportError::Zenoh)
}

/// The presence key of one site's session: `<prefix>/presence/<site>/<session, 8 hex digits>`.
pub fn presence_key(prefix: &str, site: &str, session: u32) -> String {
    format!("{prefix}/presence/{site}/{session:08x}")
}

/// The sessions of `site` present under `prefix` now (their liveliness
/// tokens), asked with a liveliness query that waits at most `timeout`.
pub fn present(
    session: &zenoh::Session,
    prefix: &str,
    site: &str,
    timeout: std::time::Duration,
) -> Result<Vec<u32>, TransportError> {
    let replies = session
        .liveliness()
        .get(format!("{prefix}/presence/{site}/*"))
        .timeout(timeout)
        .wait()
        .map_err(TransportError::Zenoh)?;
    let mut out = Vec::new();
    while let Ok(r) = replies.recv() {
        if let Ok(sample) = r.result() {
            if let Some(s) = session_of_presence(sample.key_expr().as_str()) {
                if !out.contains(&s) {
                    out.push(s);
                }
            }
        }
    }
    Ok(out)
}

fn session_of_presence(key: &str) -> Option<u32> {
    u32::from_str_radix(key.rsplit('/').next()?, 16).ok()
}

/// Watches `site`'s presence under `prefix` for the run: how many of its
/// sessions are present, updated by Zenoh's thread (the loop only reads an
/// atomic), and each arrival of another session than the first logged.
pub struct PresenceWatch {
    present: Arc<std::sync::atomic::AtomicUsize>,
    /// Sessions seen other than the first (a second site on the prefix).
    pub others_seen: Arc<std::sync::atomic::AtomicU64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl std::fmt::Debug for PresenceWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PresenceWatch")
    }
}

impl PresenceWatch {
    /// `expected`: the session this site follows.
    pub fn start(
        session: &zenoh::Session,
        prefix: &str,
        site: &'static str,
        expected: Option<u32>,
    ) -> Result<Self, TransportError> {
        use std::sync::atomic::Ordering;
        let present: Arc<std::sync::atomic::AtomicUsize> = Default::default();
        let others_seen: Arc<std::sync::atomic::AtomicU64> = Default::default();
        let live: Arc<Mutex<Vec<u32>>> = Default::default();
        let (p, o) = (present.clone(), others_seen.clone());
        let subscriber = session
            .liveliness()
            .declare_subscriber(format!("{prefix}/presence/{site}/*"))
            .history(true)
            .callback(move |sample| {
                let Some(s) = session_of_presence(sample.key_expr().as_str()) else {
                    return;
                };
                let mut live = live.lock().unwrap_or_else(|e| e.into_inner());
                match sample.kind() {
                    zenoh::sample::SampleKind::Put => {
                        if !live.contains(&s) {
                            live.push(s);
                            if expected.is_some_and(|e| e != s) {
                                o.fetch_add(1, Ordering::Relaxed);
                                tracing::warn!(
                                    "another {site} site (session {s:08x}) is on this prefix; its commands are refused and it is never driven: give each cell its own --prefix"
                                );
                            }
                        }
                    }
                    zenoh::sample::SampleKind::Delete => live.retain(|x| *x != s),
                }
                p.store(live.len(), Ordering::Relaxed);
            })
            .wait()
            .map_err(TransportError::Zenoh)?;
        Ok(Self {
            present,
            others_seen,
            _subscriber: subscriber,
        })
    }

    /// How many of the site's sessions are present now.
    pub fn present(&self) -> usize {
        self.present.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Sessions seen other than the expected one, over the run.
    pub fn others(&self) -> u64 {
        self.others_seen.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// A free TCP port on loopback (bind, read, release), for tests and the demo.
pub fn free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_client_that_is_asked_to_listen_is_refused_naming_the_key() {
        let e = open(&SessionSettings {
            client: true,
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..Default::default()
        })
        .unwrap_err();
        assert!(
            matches!(&e, TransportError::ConfigKey { key, .. } if key == "listen/endpoints"),
            "{e}"
        );
        assert!(e.to_string().contains("listens nowhere"), "{e}");
    }

    /// Stopped with messages still queued (a sender dropped right after its
    /// last sends), the thread puts every one, in order, before it returns.
    #[test]
    fn a_stopped_sender_thread_drains_its_queue_first() {
        let q = SendQueue {
            slots: crossbeam_queue::ArrayQueue::new(SEND_QUEUE),
            displaced: Default::default(),
            stop: Default::default(),
        };
        for k in 1..=3u8 {
            let mut slot = SendSlot {
                len: 1,
                bytes: [0; MAX_PAYLOAD],
            };
            slot.bytes[0] = k;
            assert!(q.slots.push(slot).is_ok());
        }
        q.stop.store(true, std::sync::atomic::Ordering::Release);
        let mut sent = Vec::new();
        q.serve(|b| sent.push(b.to_vec()));
        assert_eq!(sent, vec![vec![1], vec![2], vec![3]]);
    }
}
