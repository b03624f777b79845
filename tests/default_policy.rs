//! The shipped policy `policies/default.json` is what `config/` says it is: solved for the
//! shipped model, and reproduced bit for bit by re-solving with its recorded seed.

use std::path::Path;
use std::process::Command;

use px4_cas::encounter::params::ModelParams;
use px4_cas::encounter::policy::EncounterPolicy;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn default_policy_matches_the_shipped_model() {
    let policy =
        EncounterPolicy::load(&root().join("policies/default.json")).expect("default policy loads");
    let params = ModelParams::load(&root().join("config/model.toml")).expect("shipped model loads");
    policy
        .check_model(&params, Path::new("config/model.toml"))
        .expect("fingerprint matches config/model.toml");
}

#[test]
fn default_policy_was_solved_with_the_shipped_solver_settings() {
    let policy = EncounterPolicy::load(&root().join("policies/default.json")).unwrap();
    let text = std::fs::read_to_string(root().join("config/solver.toml")).unwrap();
    let shipped: px4_cas::pomdp::mcvi::SolverParams = toml::from_str(&text).unwrap();
    assert_eq!(policy.file.solver, shipped);
}

#[test]
fn resolving_with_the_recorded_seed_reproduces_the_default_policy() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("again.json");
    let status = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args([
            "solve",
            "--model",
            "config/model.toml",
            "--solver",
            "config/solver.toml",
            "--out",
            out.to_str().unwrap(),
        ])
        .current_dir(root())
        .status()
        .unwrap();
    assert!(status.success());
    let shipped = std::fs::read(root().join("policies/default.json")).unwrap();
    assert!(
        std::fs::read(&out).unwrap() == shipped,
        "re-solved policy differs from policies/default.json"
    );
}
