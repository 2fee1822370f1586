//! PATCHED (teleop): admission of TLS links by the client certificate's
//! common name, so that a peer identity always finds a session free.
//!
//! Zenoh caps a runtime's sessions (`transport/unicast/max_sessions`) and
//! refuses any session beyond the cap, whoever asks. Eight idle sessions
//! from other certificates then lock the one peer the site exists for out.
//! A listener whose endpoint configuration names an identity to reserve for
//! (`teleop_reserve=NAME;teleop_max_others=N`) admits links from that
//! identity always, and at most N at a time from every other certificate
//! (observers, routers), refusing the rest right after the TLS handshake,
//! before they reach Zenoh's session table. Without those keys nothing changes.

use std::sync::{
    atomic::{AtomicUsize, Ordering},
    Arc,
};

/// The endpoint configuration key naming the identity to reserve a session for.
pub const RESERVE_KEY: &str = "teleop_reserve";
/// The endpoint configuration key bounding links from other identities.
pub const MAX_OTHERS_KEY: &str = "teleop_max_others";

/// A listener's admission rule (see the module doc).
#[derive(Clone, Debug)]
pub(crate) struct Admission {
    reserved: String,
    max_others: usize,
    others: Arc<AtomicUsize>,
}

/// A link from another identity than the reserved one, counted while it lives.
#[derive(Debug)]
pub(crate) struct AdmissionGuard(Arc<AtomicUsize>);

impl Drop for AdmissionGuard {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Admission {
    /// The rule an endpoint's configuration asks for, if any.
    pub(crate) fn from_config(config: &zenoh_protocol::core::Config<'_>) -> Option<Self> {
        let reserved = config.get(RESERVE_KEY)?.to_string();
        let max_others = config
            .get(MAX_OTHERS_KEY)
            .and_then(|n| n.parse().ok())
            .unwrap_or(usize::MAX);
        Some(Self {
            reserved,
            max_others,
            others: Arc::new(AtomicUsize::new(0)),
        })
    }

    /// Whether a link from `common_name` may join: `Ok(None)` for the
    /// reserved identity, `Ok(Some(guard))` for another one inside the
    /// bound, `Err(())` beyond it.
    pub(crate) fn admit(&self, common_name: Option<&str>) -> Result<Option<AdmissionGuard>, ()> {
        if common_name == Some(self.reserved.as_str()) {
            return Ok(None);
        }
        let mut now = self.others.load(Ordering::Acquire);
        loop {
            if now >= self.max_others {
                return Err(());
            }
            match self.others.compare_exchange(
                now,
                now + 1,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => return Ok(Some(AdmissionGuard(self.others.clone()))),
                Err(seen) => now = seen,
            }
        }
    }

    /// The identity reserved for.
    pub(crate) fn reserved(&self) -> &str {
        &self.reserved
    }
}
