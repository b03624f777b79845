//! The bench: everything needed to fly the daemon end to end without PX4.
//!
//! [`vehicle`] is a stand-in PX4 (mode semantics, offboard rules and failsafe, the
//! simulator's multicopter as airframe) and [`telemetry`] what it streams; [`injector`] is
//! the ground station's synthetic intruder, flying the simulator's scenarios; both are
//! sans-IO cores driven by [`udp`]; [`flood`] is the ADS-B flood the injector can add, the tokio shell with PX4's first-peer UDP links.
//! [`analysis`] reads a flight recorder log back into the paper's metrics with the
//! simulator's metric code, [`ulog`] and [`ulog_analysis`] do the same for PX4's own flight
//! log (ULog), and [`rig`] starts vehicle, injector and daemon as processes for
//! `px4-cas demo` and the end-to-end tests.

pub mod analysis;
pub mod flood;
pub mod injector;
pub mod rig;
pub mod telemetry;
pub mod udp;
pub mod ulog;
pub mod ulog_analysis;
pub mod vehicle;
