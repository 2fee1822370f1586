//! Diagnostics of the site programs through `tracing`, which Zenoh logs
//! through too: `RUST_LOG` filters (default: this stack's `info`, Zenoh's
//! `warn`), and the format is short: `remote-site: control thread fifo 80`.

use tracing_subscriber::EnvFilter;

/// The filter used when `RUST_LOG` is not set.
pub const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh_transport=warn,zenoh_link_tls=warn";

/// Installs the subscriber once, writing to standard error (the summary goes
/// to standard output). `program` is not printed by tracing itself; events
/// carry the target of the crate that logs them.
pub fn init() {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .without_time()
        .with_target(true)
        .with_level(false)
        .compact()
        .try_init()
        .ok();
}
