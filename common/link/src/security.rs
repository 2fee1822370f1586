//! Securing the link between the sites: Zenoh's TLS with mutual
//! authentication, user/password authentication, and an access-control
//! policy that lets one configured peer identity publish to this site.
//!
//! The same `[security]` section (and the same command-line options) serves
//! both sites; what differs is the one identity each trusts to publish to it:
//! the remote site accepts commands (`<prefix>/master`) only from the
//! operator, the operator site accepts slave states (`<prefix>/slave`, the
//! forces it puts on the operator's hand) only from the remote site.
//!
//! # What each setting does
//!
//! - `tls_ca`, `tls_cert`, `tls_key`: every link is TLS 1.3 and both ends
//!   show a certificate signed by the CA (Zenoh's `enable_mtls`). A peer
//!   without a certificate, or with one from another CA, fails the handshake
//!   and never joins the session. The connecting side also checks that the
//!   listener's certificate names the host it dialled. Every endpoint must then
//!   be a `tls/` one, so no clear-text listener is left open beside it.
//! - `user`, `password_file`: this site logs in to its peers with a user
//!   name and password (Zenoh's `usrpwd`, a challenge–response: the password
//!   is not sent). `credentials_file`: the `user:password` lines this site
//!   accepts; a peer that cannot prove one of them is refused. Without TLS the
//!   link itself is not encrypted.
//! - `peer_identity`: Zenoh's access control on this site's session, default
//!   deny. The identity (certificate common name with TLS, user name with a
//!   credentials file, both when both are on) may do everything under the
//!   prefix; with `observers` anyone else who got in may subscribe and query
//!   (watch both arms) but not publish, declare a queryable or a liveliness
//!   token; without `observers` they get nothing at all. Refusals happen in
//!   Zenoh's ingress filter, before any of this program's code sees the
//!   message; the sites' own single-operator check (the session identity in
//!   each command, [`crate::wire::StreamFilter`]) stays behind it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// `[security]` of either site's configuration file; everything off by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SecuritySettings {
    /// CA certificate (PEM) that signed both sites' certificates; with
    /// `tls_cert` and `tls_key` it turns on TLS with mutual authentication [none].
    pub tls_ca: Option<PathBuf>,
    /// This site's certificate (PEM), signed by `tls_ca` [none].
    pub tls_cert: Option<PathBuf>,
    /// This site's private key (PEM) [none].
    pub tls_key: Option<PathBuf>,
    /// User name this site logs in with [none].
    pub user: Option<String>,
    /// File holding this site's password (first line) [none; or the
    /// environment variable `TELEOP_PASSWORD`].
    pub password_file: Option<PathBuf>,
    /// `user:password` lines this site accepts from its peers [none: no login asked].
    pub credentials_file: Option<PathBuf>,
    /// The one identity allowed to publish to this site (certificate common
    /// name and/or user name): the operator's on the remote site, the remote
    /// site's on the operator site [none: no access control].
    pub peer_identity: Option<String>,
    /// With `peer_identity`: let other authenticated peers watch (subscribe
    /// and query, never publish) [true].
    pub observers: bool,
    /// Run on a non-loopback endpoint without mutual TLS and a peer identity
    /// (`--insecure` only: never from a file, so it is asked for each run).
    #[serde(skip)]
    pub insecure: bool,
    /// Keys outside the prefix the site itself uses (ROS 2 topics, a haptic
    /// device's topics), and who may use them: added to the policy by the
    /// program, never from a file.
    #[serde(skip)]
    pub grants: Vec<Grant>,
}

/// Key expressions outside the cell's prefix, in the access-control policy.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Grant {
    /// What the keys are, for the policy's rule id (`device`, `ros2`).
    pub name: String,
    /// Who: one identity (certificate common name / user name) that may do
    /// everything on `keys`, both ways (a device's driver); None: anyone
    /// who got in may watch them (subscribe, query; this site publishes).
    pub identity: Option<String>,
    pub keys: Vec<String>,
}

impl Default for SecuritySettings {
    fn default() -> Self {
        SecuritySettings {
            tls_ca: None,
            tls_cert: None,
            tls_key: None,
            user: None,
            password_file: None,
            credentials_file: None,
            peer_identity: None,
            observers: true,
            insecure: false,
            grants: Vec::new(),
        }
    }
}

/// A security setting that cannot be used: the field, its value and what is allowed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SecurityError {
    pub field: String,
    pub value: String,
    pub allowed: String,
}

impl std::fmt::Display for SecurityError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}` = {}: {}", self.field, self.value, self.allowed)
    }
}

impl std::error::Error for SecurityError {}

/// The environment variable read for the password when no `password_file` is set.
pub const PASSWORD_ENV: &str = "TELEOP_PASSWORD";

impl SecuritySettings {
    /// TLS is on (all three files set).
    pub fn tls(&self) -> bool {
        self.tls_ca.is_some()
    }

    /// Checks the settings and the files they name; `section` prefixes the
    /// field names in errors (`security`).
    pub fn validate(&self, section: &str) -> Result<(), SecurityError> {
        let err = |field: &str, value: String, allowed: &str| SecurityError {
            field: format!("{section}.{field}"),
            value,
            allowed: allowed.into(),
        };
        let tls = [
            ("tls_ca", &self.tls_ca),
            ("tls_cert", &self.tls_cert),
            ("tls_key", &self.tls_key),
        ];
        let set = tls.iter().filter(|(_, p)| p.is_some()).count();
        if set != 0 && set != 3 {
            let (missing, _) = tls.iter().find(|(_, p)| p.is_none()).unwrap();
            return Err(err(
                missing,
                "unset".into(),
                "tls_ca, tls_cert and tls_key go together (all three or none)",
            ));
        }
        for (field, path) in tls {
            if let Some(p) = path {
                let text = read_file(p).map_err(|e| err(field, show(p), &e))?;
                let want = if field == "tls_key" {
                    "PRIVATE KEY-----"
                } else {
                    "-----BEGIN CERTIFICATE-----"
                };
                if !text.contains(want) {
                    return Err(err(
                        field,
                        show(p),
                        &format!("must be a PEM file containing `{want}`"),
                    ));
                }
            }
        }
        #[cfg(feature = "zenoh")]
        if let (Some(ca), Some(cert)) = (&self.tls_ca, &self.tls_cert) {
            crate::tls_check::check_own(ca, cert, std::time::SystemTime::now()).map_err(
                |(field, why)| {
                    let p = if field == "tls_ca" { ca } else { cert };
                    err(field, show(p), &why)
                },
            )?;
        }
        match (&self.user, &self.password_file) {
            (Some(u), _) if u.trim().is_empty() || u.contains(':') => {
                return Err(err(
                    "user",
                    format!("`{u}`"),
                    "must be non-empty without ':'",
                ))
            }
            (None, Some(p)) => {
                return Err(err("password_file", show(p), "needs `user` as well"));
            }
            (Some(_), _) => {
                self.password()
                    .map_err(|e| err("password_file", self.password_source(), &e))?;
            }
            (None, None) => {}
        }
        if let Some(p) = &self.credentials_file {
            let text = read_file(p).map_err(|e| err("credentials_file", show(p), &e))?;
            let mut users = 0;
            for (i, line) in text.lines().enumerate() {
                if line.trim().is_empty() || line.trim_start().starts_with('#') {
                    continue;
                }
                match line.split_once(':') {
                    Some((u, pw)) if !u.is_empty() && !pw.is_empty() => users += 1,
                    _ => {
                        return Err(err(
                            "credentials_file",
                            format!("{} line {}", show(p), i + 1),
                            "each line must be `user:password`",
                        ))
                    }
                }
            }
            if users == 0 {
                return Err(err(
                    "credentials_file",
                    show(p),
                    "must hold at least one `user:password` line",
                ));
            }
        }
        if let Some(id) = &self.peer_identity {
            if id.trim().is_empty() {
                return Err(err("peer_identity", format!("`{id}`"), "must be non-empty"));
            }
            if id.contains([';', '=', '#', '?']) {
                return Err(err(
                    "peer_identity",
                    format!("`{id}`"),
                    "must not contain ; = # or ? (it goes into the listener's endpoint)",
                ));
            }
            if !self.tls() && self.credentials_file.is_none() {
                return Err(err(
                    "peer_identity",
                    format!("`{id}`"),
                    "access control needs an authenticated identity: set tls_ca/tls_cert/tls_key or credentials_file",
                ));
            }
        }
        Ok(())
    }

    fn password_source(&self) -> String {
        match &self.password_file {
            Some(p) => show(p),
            None => format!("${PASSWORD_ENV}"),
        }
    }

    /// This site's password: the first line of `password_file`, else `$TELEOP_PASSWORD`.
    pub fn password(&self) -> Result<String, String> {
        let pw = match &self.password_file {
            Some(p) => read_file(p)?.lines().next().unwrap_or("").to_string(),
            None => std::env::var(PASSWORD_ENV).map_err(|_| {
                format!(
                    "no password: set `password_file` or the environment variable {PASSWORD_ENV}"
                )
            })?,
        };
        if pw.is_empty() {
            return Err("the password is empty".into());
        }
        Ok(pw)
    }

    /// Checks that every endpoint can be used with these settings: with TLS on,
    /// each must be a `tls/` endpoint (a `tcp/` one beside it would be a clear-text door).
    pub fn check_endpoints<'a>(
        &self,
        endpoints: impl IntoIterator<Item = &'a String>,
    ) -> Result<(), SecurityError> {
        if !self.tls() {
            return Ok(());
        }
        for e in endpoints {
            if !e.starts_with("tls/") {
                return Err(SecurityError {
                    field: "endpoint".into(),
                    value: e.clone(),
                    allowed: "with TLS configured every --listen/--connect endpoint must be tls/HOST:PORT".into(),
                });
            }
        }
        Ok(())
    }

    /// Whether these settings may use `endpoints`: an endpoint another
    /// machine can reach (anything but loopback and Unix sockets) needs mutual
    /// TLS and a peer identity, unless `insecure` was asked for.
    pub fn check_exposure<'a>(
        &self,
        endpoints: impl IntoIterator<Item = &'a String>,
    ) -> Result<(), SecurityError> {
        if self.insecure || (self.tls() && self.peer_identity.is_some()) {
            return Ok(());
        }
        for e in endpoints {
            if !is_local_endpoint(e) {
                return Err(SecurityError {
                    field: "endpoint".into(),
                    value: e.clone(),
                    allowed: "another machine can reach it, so mutual TLS and a peer identity \
                        are required: `remote-site certs --out certs --host THIS_HOST` makes \
                        the files and prints both sites' options (--tls-ca/--tls-cert/--tls-key, \
                        tls/ endpoints, --peer-identity; docs/TWO_MACHINES.md). \
                        Or pass --insecure to run without them on a network you trust"
                        .into(),
                });
            }
        }
        Ok(())
    }

    /// The Zenoh configuration these settings stand for, as (key, JSON5 value)
    /// pairs for `zenoh::Config::insert_json5`; `prefix` is the key space the
    /// access-control policy covers.
    pub fn zenoh_entries(&self, prefix: &str) -> Result<Vec<(String, String)>, String> {
        let mut out = Vec::new();
        let path = |p: &Path| -> Result<String, String> {
            let abs = std::fs::canonicalize(p).map_err(|e| format!("{}: {e}", show(p)))?;
            Ok(json_string(&abs.to_string_lossy()))
        };
        if let (Some(ca), Some(cert), Some(key)) = (&self.tls_ca, &self.tls_cert, &self.tls_key) {
            let tls = [
                ("root_ca_certificate", path(ca)?),
                ("listen_certificate", path(cert)?),
                ("listen_private_key", path(key)?),
                ("connect_certificate", path(cert)?),
                ("connect_private_key", path(key)?),
                ("enable_mtls", "true".into()),
                ("verify_name_on_connect", "true".into()),
            ];
            for (k, v) in tls {
                out.push((format!("transport/link/tls/{k}"), v));
            }
        }
        if let Some(user) = &self.user {
            out.push(("transport/auth/usrpwd/user".into(), json_string(user)));
            out.push((
                "transport/auth/usrpwd/password".into(),
                json_string(&self.password()?),
            ));
        }
        if let Some(c) = &self.credentials_file {
            out.push(("transport/auth/usrpwd/dictionary_file".into(), path(c)?));
        }
        if let Some(id) = &self.peer_identity {
            out.push(("access_control".into(), self.access_control(prefix, id)));
        }
        Ok(out)
    }

    /// The access-control policy (Zenoh's `access_control` section, JSON5):
    /// default deny; `id` may do everything under `prefix`; anyone else, with
    /// `observers`, may subscribe and query and receive what this site
    /// publishes. Each of [`SecuritySettings::grants`] adds its keys: to one
    /// identity, everything on them (a device's driver); to anyone, with
    /// `observers`, watching them (the site's ROS 2 topics).
    pub fn access_control(&self, prefix: &str, id: &str) -> String {
        let all = r#"["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]"#;
        let watch = r#"["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]"#;
        let list = |keys: &[String]| {
            let items: Vec<String> = keys.iter().map(|k| json_string(k)).collect();
            format!("[{}]", items.join(", "))
        };
        let keys = list(&[format!("{prefix}/**")]);
        let subject_of = |sid: &str, who: &str| {
            let mut subject = format!(r#"{{ "id": {}"#, json_string(sid));
            if self.tls() {
                subject += &format!(r#", "cert_common_names": [{}]"#, json_string(who));
            }
            if self.credentials_file.is_some() {
                subject += &format!(r#", "usernames": [{}]"#, json_string(who));
            }
            subject + " }"
        };
        let mut rules = vec![
            format!(
                r#"{{ "id": "peer", "permission": "allow", "flows": ["ingress", "egress"], "messages": {all}, "key_exprs": {keys} }}"#
            ),
            format!(
                r#"{{ "id": "watch_in", "permission": "allow", "flows": ["ingress"], "messages": {watch}, "key_exprs": {keys} }}"#
            ),
            format!(
                r#"{{ "id": "watch_out", "permission": "allow", "flows": ["egress"], "messages": {all}, "key_exprs": {keys} }}"#
            ),
        ];
        let mut subjects = vec![subject_of("peer", id), r#"{ "id": "anyone" }"#.to_string()];
        let mut policies = vec![r#"{ "rules": ["peer"], "subjects": ["peer"] }"#.to_string()];
        let mut watched = vec!["\"watch_in\"".to_string(), "\"watch_out\"".to_string()];
        for (i, g) in self.grants.iter().enumerate() {
            let k = list(&g.keys);
            match &g.identity {
                Some(who) => {
                    let (rule, sid) =
                        (format!("{}_{i}", g.name), format!("{}_{i}_subject", g.name));
                    rules.push(format!(r#"{{ "id": {}, "permission": "allow", "flows": ["ingress", "egress"], "messages": {all}, "key_exprs": {k} }}"#, json_string(&rule)));
                    subjects.push(subject_of(&sid, who));
                    policies.push(format!(
                        r#"{{ "rules": [{}], "subjects": [{}] }}"#,
                        json_string(&rule),
                        json_string(&sid)
                    ));
                }
                None => {
                    let (rin, rout) = (format!("{}_{i}_in", g.name), format!("{}_{i}_out", g.name));
                    rules.push(format!(r#"{{ "id": {}, "permission": "allow", "flows": ["ingress"], "messages": {watch}, "key_exprs": {k} }}"#, json_string(&rin)));
                    rules.push(format!(r#"{{ "id": {}, "permission": "allow", "flows": ["egress"], "messages": {all}, "key_exprs": {k} }}"#, json_string(&rout)));
                    watched.push(json_string(&rin));
                    watched.push(json_string(&rout));
                }
            }
        }
        if self.observers {
            policies.push(format!(
                r#"{{ "rules": [{}], "subjects": ["anyone"] }}"#,
                watched.join(", ")
            ));
        }
        format!(
            "{{\n  \"enabled\": true,\n  \"default_permission\": \"deny\",\n  \"rules\": [\n    {}\n  ],\n  \"subjects\": [ {} ],\n  \"policies\": [ {} ]\n}}",
            rules.join(",\n    "),
            subjects.join(", "),
            policies.join(", ")
        )
    }

    /// One line for the start-up banner: what is on.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.tls() {
            parts.push("mutual TLS".to_string());
        }
        if let Some(u) = &self.user {
            parts.push(format!("login as `{u}`"));
        }
        if self.credentials_file.is_some() {
            parts.push("peers must log in".into());
        }
        match &self.peer_identity {
            Some(id) => parts.push(format!(
                "only `{id}` may publish here{}",
                if self.observers {
                    ", others may watch"
                } else {
                    ", nobody else may do anything"
                }
            )),
            None => parts.push("no access control".into()),
        }
        if !self.tls() {
            parts.push("link not encrypted".into());
        }
        if self.insecure {
            parts.push(
                "INSECURE (--insecure): anyone who reaches this port can command or \
                impersonate the peer"
                    .into(),
            );
        }
        parts.join("; ")
    }
}

/// Checks a cell's key prefix: non-empty key chunks without Zenoh's
/// wildcard or reserved characters (a wildcard would widen the access-control
/// policy to other cells).
pub fn validate_prefix(prefix: &str) -> Result<(), crate::Invalid> {
    let bad = |why: &str| {
        Err(crate::Invalid::new(
            "--prefix",
            format!("`{prefix}`"),
            format!("{why} (e.g. teleop/cell1: words joined by /)"),
        ))
    };
    if prefix.is_empty() {
        return bad("must not be empty");
    }
    if prefix.split('/').any(str::is_empty) {
        return bad("has an empty part (a leading, trailing or double /)");
    }
    if let Some(c) = prefix
        .chars()
        .find(|c| matches!(c, '*' | '$' | '?' | '#' | ' '))
    {
        return bad(&format!("must not contain '{c}'"));
    }
    Ok(())
}

/// Whether only this machine can reach `endpoint`: loopback addresses,
/// `localhost` and Unix sockets.
pub fn is_local_endpoint(endpoint: &str) -> bool {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return false;
    };
    if proto.starts_with("unixsock") {
        return true;
    }
    let addr = rest.split(['#', '?']).next().unwrap_or("");
    let host = match addr.strip_prefix('[') {
        Some(v6) => v6.split(']').next().unwrap_or(""),
        None => addr.rsplit_once(':').map_or(addr, |(h, _)| h),
    };
    if host.eq_ignore_ascii_case("localhost") {
        return true;
    }
    host.parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.is_loopback())
}

/// Resolves the settings' relative paths against `dir` (a configuration file's folder).
pub fn resolve_paths(s: &mut SecuritySettings, dir: &Path) {
    for p in [
        &mut s.tls_ca,
        &mut s.tls_cert,
        &mut s.tls_key,
        &mut s.password_file,
        &mut s.credentials_file,
    ]
    .into_iter()
    .flatten()
    {
        if p.is_relative() {
            *p = dir.join(&*p);
        }
    }
}

fn show(p: &Path) -> String {
    p.display().to_string()
}

fn read_file(p: &Path) -> Result<String, String> {
    std::fs::read_to_string(p).map_err(|e| format!("cannot read: {e}"))
}

fn json_string(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// Certificates for a first setup and for tests (feature `transport`): a CA
/// and leaf certificates it signs, each usable as TLS server and client.
#[cfg(feature = "zenoh")]
pub mod certs {
    use std::path::Path;

    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
        KeyPair, KeyUsagePurpose,
    };

    /// A certificate authority: its certificate (PEM) and signing key.
    pub struct Authority {
        pub cert_pem: String,
        pub key_pem: String,
        issuer: Issuer<'static, KeyPair>,
    }

    impl std::fmt::Debug for Authority {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("Authority").finish_non_exhaustive()
        }
    }

    /// A leaf certificate and its private key (PEM).
    #[derive(Clone, Debug)]
    pub struct Leaf {
        pub cert_pem: String,
        pub key_pem: String,
    }

    impl Authority {
        /// A new self-signed CA named `name`, valid from yesterday for ten years.
        pub fn new(name: &str) -> Result<Self, rcgen::Error> {
            let mut params = CertificateParams::new(Vec::<String>::new())?;
            params.distinguished_name.push(DnType::CommonName, name);
            params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
            params.key_usages = vec![
                KeyUsagePurpose::KeyCertSign,
                KeyUsagePurpose::CrlSign,
                KeyUsagePurpose::DigitalSignature,
            ];
            let now = time::OffsetDateTime::now_utc();
            params.not_before = now - time::Duration::days(1);
            params.not_after = now + time::Duration::days(10 * 365);
            let key = KeyPair::generate()?;
            let cert = params.self_signed(&key)?;
            let key_pem = key.serialize_pem();
            Ok(Authority {
                cert_pem: cert.pem(),
                key_pem,
                issuer: Issuer::new(params, key),
            })
        }

        /// A certificate for `common_name` (the identity access control sees),
        /// valid for the host names and addresses in `hosts`, from yesterday
        /// for five years.
        pub fn issue(&self, common_name: &str, hosts: &[String]) -> Result<Leaf, rcgen::Error> {
            let now = time::OffsetDateTime::now_utc();
            self.issue_valid(
                common_name,
                hosts,
                now - time::Duration::days(1),
                now + time::Duration::days(5 * 365),
            )
        }

        /// [`Authority::issue`] valid from `not_before` to `not_after`.
        pub fn issue_valid(
            &self,
            common_name: &str,
            hosts: &[String],
            not_before: time::OffsetDateTime,
            not_after: time::OffsetDateTime,
        ) -> Result<Leaf, rcgen::Error> {
            let mut params = CertificateParams::new(hosts.to_vec())?;
            params
                .distinguished_name
                .push(DnType::CommonName, common_name);
            params.key_usages = vec![
                KeyUsagePurpose::DigitalSignature,
                KeyUsagePurpose::KeyEncipherment,
            ];
            params.extended_key_usages = vec![
                ExtendedKeyUsagePurpose::ServerAuth,
                ExtendedKeyUsagePurpose::ClientAuth,
            ];
            params.not_before = not_before;
            params.not_after = not_after;
            let key = KeyPair::generate()?;
            let cert = params.signed_by(&key, &self.issuer)?;
            Ok(Leaf {
                cert_pem: cert.pem(),
                key_pem: key.serialize_pem(),
            })
        }
    }

    /// Writes `text` to `path`; private keys (`private`) readable by the owner only.
    pub fn write(path: &Path, text: &str, private: bool) -> std::io::Result<()> {
        std::fs::write(path, text)?;
        #[cfg(unix)]
        if private {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))?;
        }
        #[cfg(not(unix))]
        let _ = private;
        Ok(())
    }

    /// What [`first_setup`] wrote.
    #[derive(Clone, Debug)]
    pub struct Written {
        pub files: Vec<std::path::PathBuf>,
    }

    /// Creates `dir` with a CA (`ca.pem`, `ca-key.pem`) and, for each
    /// `(file stem, common name)`, `<stem>.pem` and `<stem>-key.pem` valid for `hosts`.
    /// Refuses to overwrite an existing CA (a new one would orphan every
    /// certificate it signed).
    pub fn first_setup(
        dir: &Path,
        ca_name: &str,
        sites: &[(&str, &str)],
        hosts: &[String],
    ) -> Result<Written, CertError> {
        let io = |path: &Path| {
            let path = path.display().to_string();
            move |source| CertError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let ca_path = dir.join("ca.pem");
        if ca_path.exists() {
            return Err(CertError::CaExists(ca_path.display().to_string()));
        }
        let ca = Authority::new(ca_name)?;
        let mut files = vec![ca_path.clone(), dir.join("ca-key.pem")];
        write(&ca_path, &ca.cert_pem, false).map_err(io(&ca_path))?;
        write(&files[1], &ca.key_pem, true).map_err(io(&files[1]))?;
        for (stem, cn) in sites {
            let leaf = ca.issue(cn, hosts)?;
            let cert = dir.join(format!("{stem}.pem"));
            let key = dir.join(format!("{stem}-key.pem"));
            write(&cert, &leaf.cert_pem, false).map_err(io(&cert))?;
            write(&key, &leaf.key_pem, true).map_err(io(&key))?;
            files.push(cert);
            files.push(key);
        }
        Ok(Written { files })
    }

    /// Why the certificates could not be made.
    #[derive(Debug, thiserror::Error)]
    pub enum CertError {
        #[error("{0}: a CA is already there; remove the folder or pick another --out")]
        CaExists(String),
        #[error("{path}: {source}")]
        Io {
            path: String,
            source: std::io::Error,
        },
        #[error("making a certificate: {0}")]
        Certificate(#[from] rcgen::Error),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_and_unix_sockets_count_as_local() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.3.4.5:1",
            "tls/localhost:7447",
            "tcp/[::1]:7447",
            "unixsock-stream//tmp/x.sock",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(is_local_endpoint(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/10.0.0.2:7447",
            "tls/remote.lab.example:7447",
            "udp/192.168.1.4:7447",
            "garbage",
        ] {
            assert!(!is_local_endpoint(e), "{e}");
        }
    }

    #[test]
    fn an_exposed_endpoint_needs_tls_and_a_peer_or_insecure() {
        let open = ["tcp/0.0.0.0:7447".to_string()];
        let plain = SecuritySettings::default();
        let e = plain.check_exposure(&open).unwrap_err();
        assert!(e.to_string().contains("--insecure"), "{e}");
        assert!(plain
            .check_exposure(&["tcp/127.0.0.1:7447".to_string()])
            .is_ok());
        let insecure = SecuritySettings {
            insecure: true,
            ..Default::default()
        };
        assert!(insecure.check_exposure(&open).is_ok());
        let tls_only = SecuritySettings {
            tls_ca: Some("ca.pem".into()),
            tls_cert: Some("c.pem".into()),
            tls_key: Some("k.pem".into()),
            ..Default::default()
        };
        assert!(
            tls_only.check_exposure(&open).is_err(),
            "TLS alone is not enough"
        );
        let full = SecuritySettings {
            peer_identity: Some("operator".into()),
            ..tls_only
        };
        assert!(full.check_exposure(&open).is_ok());
    }

    #[test]
    fn partial_tls_names_the_missing_file() {
        let s = SecuritySettings {
            tls_ca: Some("x.pem".into()),
            ..Default::default()
        };
        let e = s.validate("security").unwrap_err();
        assert_eq!(e.field, "security.tls_cert");
    }

    #[test]
    fn access_control_without_an_authenticated_identity_is_refused() {
        let s = SecuritySettings {
            peer_identity: Some("operator".into()),
            ..Default::default()
        };
        let e = s.validate("security").unwrap_err();
        assert_eq!(e.field, "security.peer_identity");
        assert!(e.allowed.contains("authenticated"), "{e}");
    }

    #[test]
    fn the_policy_is_valid_json_and_denies_by_default() {
        let s = SecuritySettings {
            tls_ca: Some("ca.pem".into()),
            tls_cert: Some("c.pem".into()),
            tls_key: Some("k.pem".into()),
            credentials_file: Some("cred".into()),
            peer_identity: Some("op\"erator".into()),
            ..Default::default()
        };
        let v: serde_json::Value =
            serde_json::from_str(&s.access_control("teleop/cell1", "op\"erator")).unwrap();
        assert_eq!(v["default_permission"], "deny");
        assert_eq!(v["subjects"][0]["cert_common_names"][0], "op\"erator");
        assert_eq!(v["subjects"][0]["usernames"][0], "op\"erator");
        assert_eq!(v["policies"].as_array().unwrap().len(), 2);
        let watch_in = &v["rules"][1]["messages"];
        for m in ["put", "delete", "declare_queryable", "liveliness_token"] {
            assert!(
                !watch_in.as_array().unwrap().iter().any(|x| x == m),
                "observers may not send {m}"
            );
        }
        let closed = SecuritySettings {
            observers: false,
            ..s
        };
        let v: serde_json::Value = serde_json::from_str(&closed.access_control("p", "x")).unwrap();
        assert_eq!(v["policies"].as_array().unwrap().len(), 1);
    }

    #[test]
    fn tls_refuses_clear_text_endpoints() {
        let s = SecuritySettings {
            tls_ca: Some("ca.pem".into()),
            tls_cert: Some("c.pem".into()),
            tls_key: Some("k.pem".into()),
            ..Default::default()
        };
        let ok = ["tls/localhost:7447".to_string()];
        assert!(s.check_endpoints(&ok).is_ok());
        let bad = ["tcp/0.0.0.0:7447".to_string()];
        assert_eq!(s.check_endpoints(&bad).unwrap_err().value, bad[0]);
    }
}
