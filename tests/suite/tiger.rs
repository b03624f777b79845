//! The Tiger example's own files (`examples/tiger/`), so that the tests check exactly what
//! the example runs: the exact two-state solver, the family of variants and the comparison
//! of a solve with its optimum.

#[path = "../../examples/tiger/compare.rs"]
pub mod compare;
#[path = "../../examples/tiger/exact.rs"]
pub mod exact;
#[path = "../../examples/tiger/model.rs"]
pub mod model;
