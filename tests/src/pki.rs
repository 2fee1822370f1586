//! Certificates made at test time: a folder with a CA and certificates it
//! signed, removed when dropped.

use std::path::PathBuf;

use teleop_link::security::{certs, SecuritySettings};

/// A folder of certificates (`ca.pem`, and `<who>.pem`/`<who>-key.pem`
/// per certificate; another CA's in a subfolder of its own).
#[derive(Debug)]
pub struct Pki {
    pub dir: PathBuf,
}

impl Pki {
    /// An empty folder for `tag` under the temporary directory.
    fn folder(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("teleop-pki-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// `remote-site certs`' setup: a CA named `ca_name` and, for each
    /// `(file stem, common name)` of `sites`, a certificate for `hosts`.
    pub fn new(tag: &str, ca_name: &str, sites: &[(&str, &str)], hosts: &[&str]) -> Pki {
        let dir = Self::folder(tag);
        let hosts: Vec<String> = hosts.iter().map(|h| h.to_string()).collect();
        certs::first_setup(&dir, ca_name, sites, &hosts).unwrap();
        Pki { dir }
    }

    /// One CA and a certificate for each `(name, valid)` (localhost and
    /// 127.0.0.1): valid for a year, or expired yesterday.
    pub fn issued(tag: &str, leaves: &[(&str, bool)]) -> Pki {
        let dir = Self::folder(tag);
        std::fs::create_dir_all(&dir).unwrap();
        let ca = certs::Authority::new(&format!("{tag} CA")).unwrap();
        certs::write(&dir.join("ca.pem"), &ca.cert_pem, false).unwrap();
        let now = time::OffsetDateTime::now_utc();
        for (who, valid) in leaves {
            let (from, to) = if *valid {
                (
                    now - time::Duration::days(1),
                    now + time::Duration::days(365),
                )
            } else {
                (
                    now - time::Duration::days(30),
                    now - time::Duration::days(1),
                )
            };
            let leaf = ca
                .issue_valid(who, &["localhost".into(), "127.0.0.1".into()], from, to)
                .unwrap();
            certs::write(&dir.join(format!("{who}.pem")), &leaf.cert_pem, false).unwrap();
            certs::write(&dir.join(format!("{who}-key.pem")), &leaf.key_pem, true).unwrap();
        }
        Pki { dir }
    }

    /// Mutual-TLS settings of `who`, a stem in the folder (`operator`) or
    /// in a subfolder (`other/operator`, with that subfolder's CA).
    pub fn tls(&self, who: &str) -> SecuritySettings {
        let ca = match who.rsplit_once('/') {
            Some((sub, _)) => self.dir.join(sub).join("ca.pem"),
            None => self.dir.join("ca.pem"),
        };
        SecuritySettings {
            tls_ca: Some(ca),
            tls_cert: Some(self.dir.join(format!("{who}.pem"))),
            tls_key: Some(self.dir.join(format!("{who}-key.pem"))),
            ..Default::default()
        }
    }

    pub fn path(&self, f: &str) -> PathBuf {
        self.dir.join(f)
    }
}

impl Drop for Pki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
