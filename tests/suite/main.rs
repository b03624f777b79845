//! The integration tests: one test binary, a module per behaviour.
//!
//! One binary, not one per file: each test binary links the library and monomorphises its
//! generic solver and simulator again, so two dozen of them cost the suite's build more than
//! all their tests' own code. Run one module with its path as the filter, e.g.
//! `cargo test --release --test suite faults:: -- --nocapture`.
//! `scripts/test.sh` runs the CPU-bound solver modules (`tiger_family`, `default_policy`)
//! beside the others at low priority.

mod common;
mod tiger;

mod bench_cosim;
mod campaign_shards;
mod cli_errors;
mod daemon_cli;
mod daemon_core;
mod daemon_replay;
mod daemon_udp;
mod decision_core;
mod default_policy;
mod determinism;
mod e2e;
mod faults;
mod flood;
mod policy_compare;
mod properties;
mod remote_id;
mod service;
mod simulator;
mod tiger_family;
mod ulog_analyze;
mod warm_start;
