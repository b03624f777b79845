//! The flight daemon `px4-cas run`: flies the policy over MAVLink on a companion computer.
//!
//! [`machine`] is the whole logic as a sans-IO state machine fed with decoded messages and
//! the time (ARCHITECTURE.md rule 2); it uses the shared decision core [`crate::cas`]
//! unchanged. Around it: [`frames`] (the one place PX4's frames become the paper's),
//! [`vehicle`] and [`traffic`] (inputs validated where they enter; [`remote_id`] decodes and
//! judges Remote ID for the traffic table), [`px4_settings`] (what PX4 would do
//! without us), [`messages`] (what we
//! send), [`reference`] (the moving setpoint of one step), [`record`] (the flight recorder's line) and [`config`]; [`gate`] decides which received
//! frames reach the machine (signatures by [`signing`], trusted senders) and signs what
//! goes out. The I/O lives in
//! [`recorder`] (the rotating JSON-lines file) and [`shell`] (tokio: links, timers, signals,
//! systemd notification).

pub mod config;
pub mod frames;
pub mod gate;
pub mod machine;
pub mod messages;
pub mod mode_rate;
pub mod px4_settings;
pub mod record;
pub mod recorder;
pub mod reference;
pub mod remote_id;
pub mod shell;
pub mod signing;
pub mod traffic;
pub mod vehicle;

pub use config::DaemonConfig;
pub use machine::{Daemon, Dest, Outputs, Sender};
