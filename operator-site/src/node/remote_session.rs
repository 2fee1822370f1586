//! The remote session the operator follows, and the handshake for a new one.
//!
//! ```text
//! states of session r  →  r checked (its gains met eq. 3.15)?  yes: followed, named in every command
//!                                                               no:  pending; the slave disengaged
//! pending r            →  <prefix>/info asked off the control thread (info_worker),
//!                          eq. 3.15 checked there → accept_remote: followed after a re-index
//! ```
//! The control thread only takes the answer: fetching, checking and logging
//! happen on the `info` thread, so a new session costs the tick nothing.

use crate::config::{check_coupling, gains_from_alpha, Coupling, OperatorConfig};
use crate::master::coupling::{in_master_axes, CouplingError};
use crate::master::TaskMap;
use crate::node::OperatorNode;

/// The remote session followed, and one waiting to be checked.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RemoteSession {
    /// The session whose gains were checked (eq. 3.15), if known.
    pub checked: Option<u32>,
    /// A session seen in the states whose gains are not checked yet.
    pub pending: Option<u32>,
    /// Remote restarts noticed (a new session after the first).
    pub restarts: u64,
    /// Why the last new session's gains were refused, if they were.
    pub refused: Option<String>,
}

impl RemoteSession {
    /// A state of `session` arrived (`seen_before`: an earlier state did):
    /// true when it is a new session to check (the map must be re-indexed).
    pub fn observe(&mut self, session: u32, seen_before: bool) -> bool {
        if self.checked.is_none() && self.pending.is_none() {
            // No session-start answer was asked for (gains given locally):
            // the first session is the one those gains are for.
            self.checked = Some(session);
            false
        } else if self.checked != Some(session) && self.pending != Some(session) {
            if seen_before {
                self.restarts += 1;
            }
            self.pending = Some(session);
            true
        } else {
            false
        }
    }
}

/// The master's gains against the slave's (task axes) under eq. 3.15: the
/// slave's turned into the master's axes by the map's rotation first
/// ([`in_master_axes`]); derived from `master.alpha` when it is set, else
/// the configured gains checked.
pub fn coupling_for(
    config: &OperatorConfig,
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
) -> Result<Coupling, CouplingError> {
    let s = config.mapping.scale();
    let rotation = TaskMap::new(&config.mapping).rotation;
    let k_s = in_master_axes(&rotation, slave_stiffness)?;
    let d_s = in_master_axes(&rotation, slave_damping)?;
    let (k, d) = if config.master.alpha > 0.0 {
        gains_from_alpha(config.master.alpha, &k_s, &d_s, s)
    } else {
        (config.master.stiffness, config.master.damping)
    };
    check_coupling(&k, &d, &k_s, &d_s, s)
}

/// A new remote session's answer, checked against eq. 3.15 where it was
/// fetched: the coupling to use, or why the session was refused.
#[derive(Clone, Debug)]
pub struct CheckedRemote {
    pub session: u32,
    pub stiffness: [f64; 6],
    pub damping: [f64; 6],
    pub bounds: teleop_link::messages::GainBounds,
    pub coupling: Result<Coupling, String>,
}

impl CheckedRemote {
    /// Checks the slave gains `k`, `d` of `session` for `config`.
    pub fn check(
        config: &OperatorConfig,
        session: u32,
        k: [f64; 6],
        d: [f64; 6],
        bounds: teleop_link::messages::GainBounds,
    ) -> Self {
        Self {
            session,
            stiffness: k,
            damping: d,
            bounds,
            coupling: coupling_for(config, &k, &d).map_err(|e| e.to_string()),
        }
    }
}

impl OperatorNode {
    /// The remote session whose gains were checked at session start (the
    /// `<prefix>/info` answer); states of any other session keep the slave
    /// disengaged until [`OperatorNode::accept_remote`].
    pub fn set_remote_session(&mut self, session: u32) {
        self.remote.checked = Some(session);
    }

    /// A remote session is in the states whose gains have not been checked:
    /// fetch `<prefix>/info`, check it ([`CheckedRemote::check`]) and hand it
    /// to [`OperatorNode::accept_remote`].
    pub fn needs_info(&self) -> Option<u32> {
        self.remote.pending
    }

    /// A new remote session's checked answer: its coupling in force and the
    /// slave followed again once the map is re-indexed; a refusal keeps it
    /// disengaged (kept in `remote.refused`). No allocation or logging here:
    /// the answer was made and said off the control thread.
    pub fn accept_remote(&mut self, answer: CheckedRemote) {
        match answer.coupling {
            Ok(c) => {
                self.set_gain_bounds(&answer.bounds);
                // A new remote starts from its own gains: so does the schedule
                // (the estimate is the operator's and carries on).
                if let Some(old) = self.adaptive.take() {
                    self.adaptive =
                        self.adaptive_for(&answer.stiffness, &answer.damping)
                            .map(|mut fresh| {
                                fresh.estimator = old.estimator;
                                fresh.scheduler.epoch = old.scheduler.epoch;
                                fresh
                            });
                }
                self.master.stiffness = c.stiffness;
                self.master.damping = c.damping;
                self.coupling = c;
                self.remote.refused = None;
                if self.remote.pending == Some(answer.session) {
                    self.remote.pending = None;
                }
                self.remote.checked = Some(answer.session);
                self.reindex();
            }
            Err(why) => self.remote.refused = Some(why),
        }
    }

    /// The same for gains known here (a `--remote-config` file, the harness).
    pub fn confirm_remote(
        &mut self,
        session: u32,
        slave_stiffness: &[f64; 6],
        slave_damping: &[f64; 6],
    ) -> Result<(), String> {
        let answer = CheckedRemote::check(
            &self.config,
            session,
            *slave_stiffness,
            *slave_damping,
            self.gain_bounds,
        );
        let result = answer.coupling.as_ref().map(|_| ()).map_err(Clone::clone);
        self.accept_remote(answer);
        result
    }
}

/// Fetches and checks `<prefix>/info` off the control thread: the loop hands
/// a session over and later takes the checked answer with `try_recv` (it
/// never waits); the outcome is logged here, not on the control thread.
#[cfg(feature = "site")]
pub fn info_worker(
    session: teleop_link::transport::Session,
    key: String,
    timeout: std::time::Duration,
    config: OperatorConfig,
) -> (
    std::sync::mpsc::Sender<u32>,
    std::sync::mpsc::Receiver<CheckedRemote>,
) {
    use teleop_link::transport;
    use teleop_link::wire::decode_info;
    let (ask, asked) = std::sync::mpsc::channel::<u32>();
    let (reply, replies) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("info".into())
        .spawn(move || {
            while let Ok(want) = asked.recv() {
                tracing::info!("operator site: new remote session {want:08x}; asking its gains");
                // Answers of an older session are skipped: ask until the wanted one replies.
                let start = std::time::Instant::now();
                let answer = loop {
                    match transport::fetch(&session, &key, timeout, decode_info) {
                        Ok(i) if i.session == want => break Ok(i),
                        Ok(_) if start.elapsed() < timeout => {
                            std::thread::sleep(std::time::Duration::from_millis(50))
                        }
                        Ok(i) => {
                            break Err(format!(
                                "`{key}` answered for session {:08x}, not {want:08x}",
                                i.session
                            ))
                        }
                        Err(e) => break Err(e.to_string()),
                    }
                };
                let checked = match answer {
                    Ok(i) => {
                        let c = CheckedRemote::check(
                            &config,
                            i.session,
                            i.stiffness.into(),
                            i.damping.into(),
                            i.gain_bounds,
                        );
                        match &c.coupling {
                            Ok(_) => tracing::info!(
                                "operator site: remote session {:08x} checked (eq. 3.15); re-indexing",
                                i.session
                            ),
                            Err(e) => tracing::warn!(
                                "operator site: remote session {:08x} refused, the slave stays disengaged: {e}",
                                i.session
                            ),
                        }
                        c
                    }
                    Err(e) => {
                        tracing::warn!("operator site: {e}");
                        CheckedRemote {
                            session: want,
                            stiffness: [0.0; 6],
                            damping: [0.0; 6],
                            bounds: Default::default(),
                            coupling: Err(e),
                        }
                    }
                };
                if reply.send(checked).is_err() {
                    return;
                }
            }
        })
        .expect("spawn the info thread");
    (ask, replies)
}
