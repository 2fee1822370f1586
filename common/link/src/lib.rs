//! What crosses the network between the teleoperation sites.
//!
//! - [`messages`]: the command, the slave state and the session-start
//!   answer as typed values; [`wire`]: their fixed-size byte layout
//!   (docs/WIRE.md); [`stream_filter`]: the checks every received message
//!   passes (session, sequence, send time, age).
//! - [`delay`]: delay, jitter and loss inserted in a receive path, for tests.
//! - [`passivity`]: the time-domain passivity two-port whose energies travel
//!   in every message (TDPA, beyond the report, for delay; docs/COMPONENTS.md).
//! - [`ros2`]: ROS 2's wire format over Zenoh (rmw_zenoh's keys, CDR,
//!   attachments, liveliness tokens), for standard tools and device drivers.
//! - [`site_clock`]: each site's clock, with injected offset and drift;
//!   [`clock_sync`]: the other site's clock offset and both one-way delays
//!   from echoed timestamps (NTP's four-timestamp exchange).
//! - [`security`]: TLS, login and access control of the link; with the
//!   `zenoh` feature, [`transport`] opens the sessions and carries the bytes,
//!   and [`tls_check`] names what is wrong with a site's certificates or a
//!   refused TLS handshake.
//!
//! Needs no Zenoh without its `zenoh` feature: the lock-step harness and the
//! fuzz targets use the link in memory.

pub mod clock_sync;
pub mod delay;
pub mod messages;
pub mod passivity;
pub mod ros2;
pub mod security;
pub mod site_clock;
pub mod stream_filter;
#[cfg(feature = "zenoh")]
pub mod tls_check;
#[cfg(feature = "zenoh")]
pub mod transport;
pub mod wave;
pub mod wire;

pub use teleop_core::Invalid;
