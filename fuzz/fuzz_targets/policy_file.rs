//! Any bytes given as a policy file are refused with an error or accepted as a policy whose
//! graph the executor can walk; never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use px4_cas::encounter::policy::EncounterPolicy;

fuzz_target!(|data: &[u8]| {
    if let Ok(policy) = EncounterPolicy::parse(Path::new("fuzz.json"), data) {
        // An accepted graph has a successor for every observation of every node.
        assert!(policy.graph.validate(3).is_ok());
    }
});
