//! Diagnostics of the site programs through `tracing`, which Zenoh logs
//! through too: `RUST_LOG` filters (default: this stack's `info`, Zenoh's
//! `warn`), and the format is short, one line per event on standard error:
//!
//! ```text
//! remote site: control thread fifo 80
//! warning: remote site: --insecure: no mutual TLS or peer identity on …
//! warning: [zenoh_transport::unicast] … (another crate's event names its target)
//! ```

use std::fmt;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::EnvFilter;

/// The filter used when `RUST_LOG` is not set. Zenoh's "scouting delay
/// elapsed" warning is routine for a peer whose other site is not up yet
/// (the sites say themselves when the other does not answer), so it is off.
pub const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh_transport=warn,zenoh_link_tls=warn,\
zenoh::net::runtime::orchestrator=error";

/// The crates whose events print without their target.
const OURS: [&str; 6] = [
    "teleop_core",
    "teleop_link",
    "teleop_site",
    "teleop_sim",
    "remote_site",
    "operator_site",
];

/// The short format of the module doc.
#[derive(Debug, Default)]
pub struct Short;

impl<S, N> FormatEvent<S, N> for Short
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        let meta = event.metadata();
        match *meta.level() {
            Level::ERROR => write!(writer, "error: ")?,
            Level::WARN => write!(writer, "warning: ")?,
            Level::DEBUG => write!(writer, "debug: ")?,
            Level::TRACE => write!(writer, "trace: ")?,
            Level::INFO => {}
        }
        let crate_name = meta.target().split("::").next().unwrap_or_default();
        if !OURS.contains(&crate_name) {
            write!(writer, "[{}] ", meta.target())?;
        }
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// Installs the subscriber once, writing to standard error (the summary goes
/// to standard output).
pub fn init() {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .event_format(Short)
        .try_init()
        .ok();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_filter_parses() {
        // A directive that does not parse would be dropped without a word.
        assert!(EnvFilter::try_new(DEFAULT_FILTER).is_ok());
    }
}
