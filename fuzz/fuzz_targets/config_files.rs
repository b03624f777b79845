//! Any text given as a model, solver or simulator config is refused with a located error
//! or accepted as valid parameters; never a panic.
#![no_main]

use std::path::PathBuf;

use libfuzzer_sys::fuzz_target;
use px4_cas::config::Source;
use px4_cas::encounter::params::ModelParams;
use px4_cas::pomdp::mcvi::SolverParams;
use px4_cas::sim::params::SimParams;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let source = Source {
        path: PathBuf::from("fuzz.toml"),
        text: text.to_string(),
    };
    if let Ok(p) = source.parse::<ModelParams>() {
        let _ = p.validate().map_err(|e| e.locate(&source));
    }
    if let Ok(p) = source.parse::<SolverParams>() {
        let _ = p.validate();
    }
    if let Ok(p) = source.parse::<SimParams>() {
        let _ = p.validate(1.0).map_err(|e| e.locate(&source));
    }
});
