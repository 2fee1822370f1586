//! PATCHED (teleop): a failed TLS handshake at a listener said in words.
//!
//! Upstream logs every failed accept as "… Hint: increase the system open
//! file limit.", which for a handshake a peer's certificate made fail
//! (another CA, expired, a name the peer did not expect) sends the operator
//! the wrong way. Here the handshake's own error is read and named, with the
//! fix (once in 30 s for a peer that keeps retrying); other accept errors
//! keep upstream's hint.

use std::net::SocketAddr;

use rustls::{AlertDescription, CertificateError};

/// What went wrong with the handshake from `peer`, and what to do.
pub(crate) fn handshake_failed(error: &std::io::Error, peer: SocketAddr) -> String {
    let tls = error
        .get_ref()
        .and_then(|e| e.downcast_ref::<rustls::Error>());
    let what = match tls {
        Some(rustls::Error::InvalidCertificate(c)) => match c {
            CertificateError::UnknownIssuer | CertificateError::BadSignature => {
                "its certificate is not signed by this site's tls_ca (unknown CA): give both \
                 sites certificates from one authority (`remote-site certs` makes them together)"
                    .to_string()
            }
            CertificateError::ExpiredContext { not_after, .. } => format!(
                "its certificate expired on {}: make new certificates (`remote-site certs`)",
                date(not_after.as_secs())
            ),
            CertificateError::Expired => {
                "its certificate has expired: make new certificates (`remote-site certs`)".into()
            }
            CertificateError::NotValidYetContext { not_before, .. } => format!(
                "its certificate is valid only from {}: check both machines' clocks",
                date(not_before.as_secs())
            ),
            CertificateError::NotValidYet => {
                "its certificate is not valid yet: check both machines' clocks".into()
            }
            other => format!("its certificate was refused ({other:?})"),
        },
        Some(rustls::Error::NoCertificatesPresented) => {
            "it showed no certificate: give it --tls-ca, --tls-cert and --tls-key".into()
        }
        Some(rustls::Error::AlertReceived(alert)) => match alert {
            AlertDescription::BadCertificate | AlertDescription::CertificateUnknown => format!(
                "it refused this site's certificate ({alert:?}). If it dialled an address this \
                 certificate does not name (a name mismatch), it must dial one of the names in \
                 tls_cert, or the certificate be made for that address too \
                 (`remote-site certs --host ADDRESS`)"
            ),
            AlertDescription::UnknownCA => "it refused this site's certificate: not signed by \
                 its tls_ca (unknown CA); give both sites certificates from one authority"
                .into(),
            AlertDescription::CertificateExpired => {
                "it says this site's certificate has expired: make new certificates \
                 (`remote-site certs`)"
                    .into()
            }
            other => format!("it ended the handshake ({other:?})"),
        },
        Some(other) => format!("{other}"),
        None => format!("{error}"),
    };
    format!("refused a TLS link from {}: {what}", peer.ip())
}

/// Whether to log `line` now: the same line at most once in 30 s (a peer
/// retries its link every second or so, for as long as it runs).
pub(crate) fn fresh(line: &str) -> bool {
    use std::sync::Mutex;
    use std::time::{Duration, Instant};
    static LAST: Mutex<Option<(String, Instant)>> = Mutex::new(None);
    let mut last = LAST.lock().unwrap_or_else(|e| e.into_inner());
    match &*last {
        Some((l, at)) if l == line && at.elapsed() < Duration::from_secs(30) => false,
        _ => {
            *last = Some((line.to_string(), Instant::now()));
            true
        }
    }
}

fn date(unix_seconds: u64) -> String {
    i64::try_from(unix_seconds)
        .ok()
        .and_then(|s| time::OffsetDateTime::from_unix_timestamp(s).ok())
        .map_or_else(|| format!("unix time {unix_seconds}"), |t| t.date().to_string())
}
