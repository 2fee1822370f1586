//! TLS failures said at both sites, with the fix: a name mismatch (the
//! README's certificates, made for `remote.lab.example`, dialled at
//! 127.0.0.1), a certificate of another CA, an expired certificate. The
//! sites run as processes over real TLS on loopback, with certificates
//! made at test time; the other side of the expired-certificate case is
//! OpenSSL (Python's `ssl`), since neither site starts with one.

use std::path::Path;
use std::time::Duration;

use teleop_link::security::SecuritySettings;
use teleop_link::tls_check;
use teleop_link::transport::free_port;
use teleop_tests::pki::Pki;
use teleop_tests::{security_args, SiteProcess};

/// A CA and `remote` and `operator` certificates for `hosts`.
fn sites_pki(tag: &str, hosts: &[&str]) -> Pki {
    Pki::new(
        tag,
        &format!("{tag} CA"),
        &[("remote", "remote"), ("operator", "operator")],
        hosts,
    )
}

/// Yesterday's date (UTC), as the messages write it: the expired certificates' end.
fn yesterday() -> String {
    (time::OffsetDateTime::now_utc() - time::Duration::days(1))
        .date()
        .to_string()
}

fn prefix(tag: &str) -> String {
    format!("teleop/tls-{}-{tag}", std::process::id())
}

/// A remote site listening on `tls/127.0.0.1:PORT` with `remote`'s
/// settings, running; and its endpoint.
fn remote(tag: &str, remote: &SecuritySettings) -> (SiteProcess, String) {
    let endpoint = format!("tls/127.0.0.1:{}", free_port().unwrap());
    let mut extra = security_args(remote);
    extra.extend(["--duration".into(), "30".into()]);
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    let r = SiteProcess::remote(&endpoint, &prefix(tag), &extra, &format!("{tag}-r"));
    r.wait_running();
    (r, endpoint)
}

/// An operator site dialling `endpoint` with `operator`'s settings; its
/// exit status (it must fail) and standard error.
fn operator_fails(tag: &str, endpoint: &str, operator: &SecuritySettings) -> String {
    let mut extra = security_args(operator);
    extra.extend(
        ["--info-timeout", "3", "--duration", "3"]
            .iter()
            .map(|s| s.to_string()),
    );
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    let listen = format!("tls/127.0.0.1:{}", free_port().unwrap());
    let o = SiteProcess::operator(endpoint, &listen, &prefix(tag), &extra, &format!("{tag}-o"));
    let (status, err) = o.exit();
    assert!(
        !status.success(),
        "the operator ran without its remote:\n{err}"
    );
    err
}

/// The remote's standard error once it has a line with `text` (at most 20 s).
fn remote_says(r: &SiteProcess, text: &str) -> String {
    let came = r.wait_for(text, Duration::from_secs(20));
    let err = std::fs::read_to_string(&r.stderr).unwrap_or_default();
    assert!(came, "the remote site never said `{text}`:\n{err}");
    err
}

#[test]
fn a_name_mismatch_is_named_at_both_sites() {
    // The README's rehearsal: certificates for remote.lab.example, dialled at 127.0.0.1.
    let pki = sites_pki("name", &["remote.lab.example"]);
    let (r, endpoint) = remote("name", &pki.tls("remote"));
    let err = operator_fails("name", &endpoint, &pki.tls("operator"));
    println!("operator:\n{err}");
    assert!(
        err.contains("not for `127.0.0.1`")
            && err.contains("name mismatch")
            && err.contains("remote.lab.example")
            && err.contains("--host 127.0.0.1"),
        "the operator names the mismatch, the names the certificate has and the fix:\n{err}"
    );
    assert!(!err.contains("is the other site running"), "{err}");
    let rerr = remote_says(&r, "refused a TLS link from 127.0.0.1");
    println!("remote:\n{rerr}");
    assert!(
        rerr.contains("refused this site's certificate") && rerr.contains("name mismatch"),
        "{rerr}"
    );
    assert!(!rerr.contains("open file limit"), "{rerr}");
}

#[test]
fn a_certificate_of_another_ca_is_named_at_both_sites() {
    let ours = sites_pki("ca-ours", &["localhost", "127.0.0.1"]);
    let theirs = sites_pki("ca-theirs", &["localhost", "127.0.0.1"]);
    let (r, endpoint) = remote("ca", &ours.tls("remote"));
    let err = operator_fails("ca", &endpoint, &theirs.tls("operator"));
    println!("operator:\n{err}");
    assert!(
        err.contains("not signed by this site's tls_ca")
            && err.contains("unknown CA")
            && err.contains(&theirs.path("ca.pem").display().to_string()),
        "{err}"
    );
    let rerr = remote_says(&r, "refused a TLS link from 127.0.0.1");
    println!("remote:\n{rerr}");
    assert!(rerr.contains("unknown CA"), "{rerr}");
}

#[test]
fn an_expired_certificate_is_refused_at_start_at_both_sites() {
    let pki = Pki::issued("expired-own", &[("remote", false), ("operator", false)]);
    for (program, who) in [("remote-site", "remote"), ("operator-site", "operator")] {
        let mut a = vec!["run".to_string(), "--duration".into(), "1".into()];
        a.extend(security_args(&pki.tls(who)));
        let (status, err) = SiteProcess::start(program, &a, &format!("expired-{who}")).exit();
        assert!(
            !status.success(),
            "{program} started with an expired certificate"
        );
        let yesterday = yesterday();
        assert!(
            err.contains("security.tls_cert")
                && err.contains(&pki.path(&format!("{who}.pem")).display().to_string())
                && err.contains(&format!("expired on {yesterday}"))
                && err.contains("remote-site certs"),
            "{program}:\n{err}"
        );
    }
}

#[test]
fn a_peers_expired_certificate_is_named_by_the_remote() {
    // A dialling peer whose certificate expired (as the operator's would have
    // mid-run): the remote names it; the peer hears that it was refused.
    let pki = Pki::issued("peer-expired", &[("remote", true), ("stale", false)]);
    let (r, endpoint) = remote("peer-expired", &pki.tls("remote"));
    let stale = pki.tls("stale");
    let said = tls_check::probe(&stale, &endpoint, Duration::from_secs(5));
    println!("peer: {said}");
    assert!(
        said.contains("this site's certificate has expired"),
        "{said}"
    );
    let rerr = remote_says(&r, "refused a TLS link from 127.0.0.1");
    println!("remote:\n{rerr}");
    let expired_on = yesterday();
    assert!(
        rerr.contains(&format!("its certificate expired on {expired_on}")),
        "{rerr}"
    );
}

/// A TLS listener of OpenSSL's (Python's `ssl`) with `cert`/`key`, asking
/// for a client certificate of `ca`, on 127.0.0.1: its port. It accepts
/// handshakes until killed.
fn openssl_listener(ca: &Path, cert: &Path, key: &Path) -> (teleop_tests::ProcessGroup, u16) {
    let port = free_port().unwrap();
    let script = format!(
        r#"
import socket, ssl
ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
ctx.load_cert_chain({cert:?}, {key:?})
ctx.load_verify_locations({ca:?})
ctx.verify_mode = ssl.CERT_REQUIRED
s = socket.create_server(("127.0.0.1", {port}))
print("listening", flush=True)
while True:
    c, _ = s.accept()
    try:
        t = ctx.wrap_socket(c, server_side=True)
        t.close()
    except Exception as e:
        print("handshake:", e, flush=True)
"#,
        cert = cert.display().to_string(),
        key = key.display().to_string(),
        ca = ca.display().to_string(),
    );
    let g = teleop_tests::ProcessGroup::spawn(
        std::process::Command::new("python3")
            .args(["-c", &script])
            .stdout(std::process::Stdio::null()),
    )
    .expect("python3");
    // Listening once a TCP connection is taken.
    let start = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the listener did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    (g, port)
}

#[test]
fn the_operator_names_a_remotes_expired_certificate() {
    let pki = Pki::issued("remote-expired", &[("remote", false), ("operator", true)]);
    let (_listener, port) = openssl_listener(
        &pki.path("ca.pem"),
        &pki.path("remote.pem"),
        &pki.path("remote-key.pem"),
    );
    let operator = pki.tls("operator");
    let err = operator_fails(
        "remote-expired",
        &format!("tls/127.0.0.1:{port}"),
        &operator,
    );
    println!("operator:\n{err}");
    let expired_on = yesterday();
    assert!(
        err.contains(&format!(
            "the other site's certificate expired on {expired_on}"
        )) && err.contains("remote-site certs"),
        "{err}"
    );
}
