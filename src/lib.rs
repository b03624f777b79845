//! px4-cas: collision avoidance for small PX4 drones.
//!
//! The library holds everything; the `px4-cas` binary only parses arguments and prints.
//! [`cas`] is the decision core shared by the simulator and the flight daemon.
//! [`daemon`] is the flight daemon (`px4-cas run`) around that core; [`bench`] flies it end
//! to end against a stand-in PX4 and a synthetic intruder.
//! [`pomdp`] is the generic problem/solver/policy layer (MCVI), [`encounter`] the paper's
//! two-aircraft model, [`config`] the loading of TOML files with errors that point at the
//! offending line, and [`rng`] the deterministic random streams everything draws from.

pub mod bench;
pub mod cas;
pub mod config;
pub mod daemon;
pub mod encounter;
pub mod pomdp;
pub mod rng;
pub mod sim;
