//! Diagnostics of the site programs through `tracing`, which Zenoh logs
//! through too: `RUST_LOG` filters (default: this stack's `info`, Zenoh's
//! `warn`; a `RUST_LOG` that does not name Zenoh, the TLS stack or Rerun
//! keeps them at `info`), and the format is short, one line per event on
//! standard error:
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

/// The libraries that log through `tracing` beside the stack (Zenoh, the
/// TLS stack, Rerun's SDK): kept at `info` under a `RUST_LOG` that does not
/// name them, so `RUST_LOG=debug` shows the sites' own debug lines rather
/// than Zenoh's internals.
const QUIET_UNLESS_NAMED: [&str; 4] = ["zenoh", "rustls", "re_", "rerun"];

/// The filter for `RUST_LOG` = `env`: `env`, with each of
/// [`QUIET_UNLESS_NAMED`] it does not name at `info`; [`DEFAULT_FILTER`]
/// when it is unset or empty.
pub fn filter_directives(env: Option<&str>) -> String {
    let Some(env) = env.map(str::trim).filter(|e| !e.is_empty()) else {
        return DEFAULT_FILTER.to_string();
    };
    let mut out = env.to_string();
    for lib in QUIET_UNLESS_NAMED {
        let named = env
            .split(',')
            .any(|d| d.trim().starts_with(lib.trim_end_matches('_')));
        if !named {
            out.push_str(&format!(",{lib}=info"));
        }
    }
    out
}

/// Installs the subscriber once, writing to standard error (the summary goes
/// to standard output).
pub fn init() {
    let env = std::env::var(EnvFilter::DEFAULT_ENV).ok();
    let filter = EnvFilter::try_new(filter_directives(env.as_deref()))
        .unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER));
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
    fn rust_log_keeps_the_libraries_at_info_unless_it_names_them() {
        assert_eq!(filter_directives(None), DEFAULT_FILTER);
        assert_eq!(filter_directives(Some(" ")), DEFAULT_FILTER);
        assert_eq!(
            filter_directives(Some("debug")),
            "debug,zenoh=info,rustls=info,re_=info,rerun=info"
        );
        // Named (a crate of its, too): left as asked.
        let f = filter_directives(Some("debug,zenoh_transport=trace"));
        assert!(!f.contains("zenoh=info"), "{f}");
        assert!(f.contains("rustls=info"), "{f}");
        for d in ["debug", "remote_site=debug,zenoh=info", "trace,re_sdk=warn"] {
            assert!(
                EnvFilter::try_new(filter_directives(Some(d))).is_ok(),
                "{d}"
            );
        }
    }

    #[test]
    fn the_default_filter_parses() {
        // A directive that does not parse would be dropped without a word.
        assert!(EnvFilter::try_new(DEFAULT_FILTER).is_ok());
    }
}
