//! Mutual-TLS problems said in words, with the fix (feature `zenoh`).
//!
//! Zenoh's TLS link reports a refused handshake as a link that never came
//! up: the dialling site hears no answer, the listening one logs a hint
//! about open files. Here:
//!
//! - [`check_own`], at start (from [`crate::security::SecuritySettings::validate`]):
//!   this site's certificate and CA are in their validity period, and the
//!   certificate is signed by the CA.
//! - [`probe`], when the other site does not answer: a TLS handshake of its
//!   own to a `tls/` endpoint this site dials, with this site's CA and
//!   certificate, naming what is wrong: the other site's certificate is not
//!   for the name dialled, is from another CA, has expired; or the other
//!   site refused this one's.
//!
//! The listening site names a handshake it refused in the patched TLS link
//! (`common/patches/zenoh-link-tls/src/diagnosis.rs`).

use std::net::{TcpStream, ToSocketAddrs};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, ServerName, UnixTime};
use rustls::{AlertDescription, CertificateError};

use crate::security::SecuritySettings;

/// A certificate read from a PEM file: its DER and what the messages quote.
struct Read {
    der: CertificateDer<'static>,
    not_before: i64,
    not_after: i64,
}

fn read_cert(p: &Path) -> Result<Read, String> {
    let bytes = std::fs::read(p).map_err(|e| format!("cannot read: {e}"))?;
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes)
        .map_err(|e| format!("is not a PEM certificate: {e}"))?;
    let x = pem
        .parse_x509()
        .map_err(|e| format!("is not an X.509 certificate: {e}"))?;
    let v = x.validity();
    Ok(Read {
        der: CertificateDer::from(pem.contents.clone()),
        not_before: v.not_before.timestamp(),
        not_after: v.not_after.timestamp(),
    })
}

/// A date for messages (UTC, `2026-12-23`).
pub fn date(unix_seconds: i64) -> String {
    time::OffsetDateTime::from_unix_timestamp(unix_seconds).map_or_else(
        |_| format!("unix time {unix_seconds}"),
        |t| t.date().to_string(),
    )
}

fn seconds(t: SystemTime) -> i64 {
    t.duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64)
}

/// Checks this site's certificate `cert` against its CA `ca` at `now`:
/// both in their validity period, `cert` signed by `ca`. The error names
/// the field (`tls_ca` or `tls_cert`) and says what is wrong and the fix.
pub fn check_own(ca: &Path, cert: &Path, now: SystemTime) -> Result<(), (&'static str, String)> {
    let now_s = seconds(now);
    let authority = read_cert(ca).map_err(|e| ("tls_ca", e))?;
    let leaf = read_cert(cert).map_err(|e| ("tls_cert", e))?;
    for (field, c) in [("tls_ca", &authority), ("tls_cert", &leaf)] {
        if now_s > c.not_after {
            return Err((
                field,
                format!(
                    "expired on {} (today is {}): make new certificates (`remote-site certs`)",
                    date(c.not_after),
                    date(now_s)
                ),
            ));
        }
        if now_s < c.not_before {
            return Err((
                field,
                format!(
                    "is valid only from {} (today is {}): is this machine's clock right?",
                    date(c.not_before),
                    date(now_s)
                ),
            ));
        }
    }
    let anchor = webpki::anchor_from_trusted_cert(&authority.der)
        .map_err(|e| ("tls_ca", format!("cannot serve as a root certificate: {e}")))?;
    let ee = webpki::EndEntityCert::try_from(&leaf.der)
        .map_err(|e| ("tls_cert", format!("cannot be read as a certificate: {e}")))?;
    let at = UnixTime::since_unix_epoch(Duration::from_secs(now_s.max(0) as u64));
    let verify = |usage| {
        ee.verify_for_usage(
            webpki::ALL_VERIFICATION_ALGS,
            std::slice::from_ref(&anchor),
            &[],
            at,
            usage,
            None,
            None,
        )
        .map(|_| ())
    };
    // Each site listens or dials: either use will do.
    match verify(webpki::KeyUsage::server_auth())
        .or_else(|_| verify(webpki::KeyUsage::client_auth()))
    {
        Ok(()) => Ok(()),
        Err(webpki::Error::UnknownIssuer | webpki::Error::InvalidSignatureForPublicKey) => Err((
            "tls_cert",
            format!(
                "is not signed by tls_ca ({}): both sites' certificates come from one \
                 authority (`remote-site certs` makes them together)",
                ca.display()
            ),
        )),
        Err(e) => Err(("tls_cert", format!("does not verify against tls_ca: {e:?}"))),
    }
}

/// The host and port of a `tls/HOST:PORT[#…|?…]` endpoint.
pub fn endpoint_host_port(endpoint: &str) -> Option<(String, u16)> {
    let addr = endpoint.strip_prefix("tls/")?.split(['#', '?']).next()?;
    let (host, port) = match addr.strip_prefix('[') {
        Some(v6) => {
            let (h, rest) = v6.split_once(']')?;
            (h, rest.strip_prefix(':')?)
        }
        None => addr.rsplit_once(':')?,
    };
    Some((host.to_string(), port.parse().ok()?))
}

/// What a TLS handshake with the other site at `endpoint` says, as this
/// site would make it (its CA and certificate from `s`): a sentence naming
/// the problem and the fix, or that TLS works and the problem is elsewhere.
pub fn probe(s: &SecuritySettings, endpoint: &str, timeout: Duration) -> String {
    match handshake(s, endpoint, timeout) {
        Ok(()) => "TLS works both ways (each site took the other's certificate): the other \
                   site's Zenoh session does not answer on this prefix; check both sites' \
                   --prefix and --peer-identity"
            .into(),
        Err(why) => why,
    }
}

fn handshake(s: &SecuritySettings, endpoint: &str, timeout: Duration) -> Result<(), String> {
    let (Some(ca), Some(cert), Some(key)) = (&s.tls_ca, &s.tls_cert, &s.tls_key) else {
        return Err("this site has no TLS settings".into());
    };
    let (host, port) = endpoint_host_port(endpoint)
        .ok_or_else(|| format!("`{endpoint}` is not a tls/HOST:PORT endpoint"))?;
    let mut roots = rustls::RootCertStore::empty();
    roots
        .add(
            read_cert(ca)
                .map_err(|e| format!("tls_ca {}: {e}", ca.display()))?
                .der,
        )
        .map_err(|e| format!("tls_ca {}: {e}", ca.display()))?;
    let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .and_then(|it| it.collect())
        .map_err(|e| format!("tls_cert {}: {e}", cert.display()))?;
    let private =
        PrivateKeyDer::from_pem_file(key).map_err(|e| format!("tls_key {}: {e}", key.display()))?;
    // ring, the provider Zenoh's TLS link is built with, so the probe offers
    // what the link offers (deprecated in rustls 0.23.48 for want of
    // post-quantum key exchange, which the link does not offer either).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| e.to_string())?
        .with_root_certificates(roots)
        .with_client_auth_cert(chain, private)
        .map_err(|e| format!("tls_cert/tls_key: {e}"))?;
    let name = ServerName::try_from(host.clone())
        .map_err(|e| format!("`{host}` is not a host name or address: {e}"))?;
    let addr = (host.as_str(), port)
        .to_socket_addrs()
        .map_err(|e| format!("`{host}` does not resolve ({e}): check the name or /etc/hosts"))?
        .next()
        .ok_or_else(|| format!("`{host}` resolves to no address"))?;
    let mut tcp = TcpStream::connect_timeout(&addr, timeout).map_err(|e| match e.kind() {
        std::io::ErrorKind::ConnectionRefused => format!(
            "nothing listens on {addr}: is the other site running with --listen tls/…:{port}?"
        ),
        std::io::ErrorKind::TimedOut => format!(
            "no TCP answer from {addr} within {:.0} s: a firewall, or the wrong address",
            timeout.as_secs_f64()
        ),
        _ => format!("connecting to {addr}: {e}"),
    })?;
    tcp.set_read_timeout(Some(timeout)).ok();
    tcp.set_write_timeout(Some(timeout)).ok();
    let mut conn =
        rustls::ClientConnection::new(Arc::new(config), name).map_err(|e| format!("TLS: {e}"))?;
    let words =
        |e: std::io::Error| match e.get_ref().and_then(|i| i.downcast_ref::<rustls::Error>()) {
            Some(t) => explain(t, &host, port, ca),
            None if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) =>
            {
                format!(
                "{addr} accepts TCP but its TLS handshake did not finish within {:.0} s: is it a \
                 tls/ listener?",
                timeout.as_secs_f64()
            )
            }
            None => format!("the TLS handshake with {addr} failed: {e}"),
        };
    while conn.is_handshaking() {
        conn.complete_io(&mut tcp).map_err(words)?;
    }
    // With TLS 1.3 the listener checks this site's certificate after the
    // handshake ends here: its refusal arrives as an alert on the first read.
    tcp.set_read_timeout(Some(Duration::from_millis(500))).ok();
    if let Err(e) = conn.complete_io(&mut tcp) {
        if !matches!(
            e.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ) {
            return Err(words(e));
        }
    }
    conn.send_close_notify();
    let _ = conn.complete_io(&mut tcp);
    Ok(())
}

/// A handshake error from the dialling site's side, in words.
fn explain(e: &rustls::Error, host: &str, port: u16, ca: &Path) -> String {
    let one_ca =
        "give both sites certificates from one authority (`remote-site certs` makes them together)";
    match e {
        rustls::Error::InvalidCertificate(c) => match c {
            CertificateError::NotValidForNameContext { presented, .. } => format!(
                "the other site's certificate is not for `{host}` (name mismatch; it names {}): \
                 dial one of those names (tls/NAME:{port}, with an /etc/hosts line if DNS does \
                 not know it), or make its certificate for `{host}` too (`remote-site certs --host {host}`)",
                presented
                    .iter()
                    .map(|n| plain_name(n))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            CertificateError::NotValidForName => format!(
                "the other site's certificate is not for `{host}` (name mismatch): dial a name it \
                 names, or make it for `{host}` too (`remote-site certs --host {host}`)"
            ),
            CertificateError::UnknownIssuer | CertificateError::BadSignature => format!(
                "the other site's certificate is not signed by this site's tls_ca ({}) (unknown CA): {one_ca}",
                ca.display()
            ),
            CertificateError::ExpiredContext { not_after, .. } => format!(
                "the other site's certificate expired on {}: make new certificates (`remote-site certs`)",
                date(not_after.as_secs() as i64)
            ),
            CertificateError::Expired => {
                "the other site's certificate has expired: make new certificates (`remote-site certs`)".into()
            }
            CertificateError::NotValidYetContext { not_before, .. } => format!(
                "the other site's certificate is valid only from {}: check both machines' clocks",
                date(not_before.as_secs() as i64)
            ),
            CertificateError::NotValidYet => {
                "the other site's certificate is not valid yet: check both machines' clocks".into()
            }
            other => format!("the other site's certificate was refused ({other:?})"),
        },
        rustls::Error::AlertReceived(alert) => match alert {
            AlertDescription::UnknownCA => format!(
                "the other site refused this site's certificate: not signed by its tls_ca (unknown CA): {one_ca}"
            ),
            AlertDescription::CertificateExpired => {
                "the other site says this site's certificate has expired: make new certificates (`remote-site certs`)".into()
            }
            AlertDescription::BadCertificate | AlertDescription::CertificateUnknown => format!(
                "the other site refused this site's certificate ({alert:?}): {one_ca}"
            ),
            AlertDescription::CertificateRequired => {
                "the other site wants a certificate this site did not show".into()
            }
            other => format!("the other site ended the handshake ({other:?})"),
        },
        other => format!("the TLS handshake failed: {other}"),
    }
}

/// A certificate name as rustls presents it (`DnsName("host")`,
/// `IpAddress(V4(…))`) as a person writes it.
fn plain_name(presented: &str) -> String {
    match presented.split_once('(') {
        Some((kind, rest)) if kind.chars().all(char::is_alphanumeric) => rest
            .strip_suffix(')')
            .unwrap_or(rest)
            .trim_matches('"')
            .to_string(),
        _ => presented.to_string(),
    }
}

/// For each `tls/` endpoint among `connect`, what a handshake says (one
/// line each, `endpoint: sentence`), for an error that the other site did
/// not answer.
pub fn explain_silence(s: &SecuritySettings, connect: &[String]) -> Vec<String> {
    if !s.tls() {
        return Vec::new();
    }
    connect
        .iter()
        .filter(|e| e.starts_with("tls/"))
        .map(|e| format!("{e}: {}", probe(s, e, Duration::from_secs(3))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_split_into_host_and_port() {
        assert_eq!(
            endpoint_host_port("tls/remote.lab.example:7447"),
            Some(("remote.lab.example".into(), 7447))
        );
        assert_eq!(
            endpoint_host_port("tls/127.0.0.1:7447#teleop_reserve=op"),
            Some(("127.0.0.1".into(), 7447))
        );
        assert_eq!(
            endpoint_host_port("tls/[::1]:7447"),
            Some(("::1".into(), 7447))
        );
        assert_eq!(endpoint_host_port("tcp/127.0.0.1:7447"), None);
        assert_eq!(endpoint_host_port("tls/host"), None);
    }

    #[test]
    fn presented_names_read_as_written() {
        assert_eq!(
            plain_name("DnsName(\"remote.lab.example\")"),
            "remote.lab.example"
        );
        assert_eq!(plain_name("remote.lab.example"), "remote.lab.example");
    }

    #[test]
    fn dates_read_as_dates() {
        assert_eq!(date(0), "1970-01-01");
        assert_eq!(date(1_798_070_400), "2026-12-24");
    }
}
