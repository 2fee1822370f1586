//! The command-line groups both site programs flatten (zenoh's `CommonArgs`
//! pattern): each flag is declared once, here.

use std::path::{Path, PathBuf};

use teleop_link::security::SecuritySettings;

/// The security options of both programs (`--tls-ca` …); each overrides the
/// configuration file's `[security]` field of the same name.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct SecurityArgs {
    /// CA certificate (PEM) that signed both sites' certificates: turns on mutual TLS
    /// (needs --tls-cert and --tls-key, and tls/ endpoints) [config's security.tls_ca].
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// This site's certificate (PEM) [config's security.tls_cert].
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// This site's private key (PEM) [config's security.tls_key].
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// Log in to the peer as this user (password from --password-file or $TELEOP_PASSWORD).
    #[arg(long, value_name = "NAME")]
    pub user: Option<String>,
    /// File whose first line is this site's password.
    #[arg(long, value_name = "FILE")]
    pub password_file: Option<PathBuf>,
    /// `user:password` lines this site accepts: peers must log in.
    #[arg(long, value_name = "FILE")]
    pub credentials: Option<PathBuf>,
    /// The one identity (certificate common name / user name) allowed to publish to this
    /// site: turns on Zenoh access control [config's security.peer_identity].
    #[arg(long, value_name = "NAME")]
    pub peer_identity: Option<String>,
    /// With --peer-identity: give other authenticated peers nothing, not even a view.
    #[arg(long)]
    pub no_observers: bool,
    /// Allow an endpoint other machines can reach without mutual TLS and a peer
    /// identity (a warning at start and in the summary).
    #[arg(long)]
    pub insecure: bool,
}

impl SecurityArgs {
    /// [`SecurityArgs::over`] the settings of the configuration file `path`,
    /// checked: an error names the field and where it may have come from.
    pub fn over_file(
        &self,
        file: &SecuritySettings,
        path: &Path,
    ) -> anyhow::Result<SecuritySettings> {
        let s = self.over(file);
        s.validate("security")
            .map_err(|e| anyhow::anyhow!("{e} (from --tls-*/--user/… or {})", path.display()))?;
        Ok(s)
    }

    /// The file's settings with these options laid over them.
    pub fn over(&self, file: &SecuritySettings) -> SecuritySettings {
        let mut s = file.clone();
        let pick = |cli: &Option<PathBuf>, f: &mut Option<PathBuf>| {
            if cli.is_some() {
                f.clone_from(cli);
            }
        };
        pick(&self.tls_ca, &mut s.tls_ca);
        pick(&self.tls_cert, &mut s.tls_cert);
        pick(&self.tls_key, &mut s.tls_key);
        pick(&self.password_file, &mut s.password_file);
        pick(&self.credentials, &mut s.credentials_file);
        if self.user.is_some() {
            s.user.clone_from(&self.user);
        }
        if self.peer_identity.is_some() {
            s.peer_identity.clone_from(&self.peer_identity);
        }
        if self.no_observers {
            s.observers = false;
        }
        s.insecure = self.insecure;
        s
    }
}
