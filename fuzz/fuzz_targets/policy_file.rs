//! Any bytes given as a policy file are refused with an error or accepted as a policy whose
//! graph the executor can walk; never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::pomdp::Pomdp;

fuzz_target!(|data: &[u8]| {
    if let Ok(policy) = EncounterPolicy::parse(Path::new("fuzz.json"), data) {
        // An accepted graph has a successor for every observation of every node, and every
        // action is one of its model's (three in the plane, six in 3-D).
        assert!(policy.graph.validate(policy.model.num_actions()).is_ok());
    }
});
