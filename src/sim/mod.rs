//! The encounter simulator: the paper's experiments (§4.2–4.3) and campaigns far larger,
//! flown through the same decision core (`cas`) the daemon flies.
//!
//! [`scenario`] places intruders, [`flight`] flies one encounter with one controller on one
//! vehicle model, [`metrics`] measures it as the paper does, [`campaign`] flies many paired
//! encounters in parallel, summarised in bounded memory by [`sketch`] and [`stats`], and
//! [`shard`] splits a campaign across processes and merges it back; [`paper`] and
//! [`sweep`] are the reports, drawn by [`svg`]; [`trace`] shows one encounter decision by
//! decision.

pub mod campaign;
pub mod flight;
pub mod metrics;
pub mod paper;
pub mod params;
pub mod scenario;
pub mod shard;
pub mod sketch;
pub mod stats;
pub mod svg;
pub mod sweep;
pub mod trace;
pub mod vehicle;

/// Parses one of `all` by its name, or says which names there are.
pub(crate) fn parse_named<T: Copy>(
    what: &str,
    s: &str,
    all: &[T],
    name: fn(T) -> &'static str,
) -> Result<T, String> {
    all.iter().copied().find(|c| name(*c) == s).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|c| name(*c)).collect();
        format!("unknown {what} {s:?}; expected one of {}", names.join(", "))
    })
}
