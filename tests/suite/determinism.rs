//! The same seed gives the same policy bytes whatever the thread count, whether the solve
//! stops on its trial count or on the gap between its bounds.

use std::process::Command;

/// Solves with `solver` on `threads` threads and returns the `--json` summary.
fn solve(threads: usize, out: &std::path::Path, solver: &std::path::Path) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args([
            "solve",
            "--solver",
            solver.to_str().unwrap(),
            "--seed",
            "7",
            "--threads",
            &threads.to_string(),
            "--out",
            out.to_str().unwrap(),
            "--json",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The shipped solver settings with `changes` (key, value) applied, in a file under `dir`.
fn small_solver(dir: &std::path::Path, changes: &[(&str, &str)]) -> std::path::PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/solver.toml"))
        .unwrap();
    let small: String = text
        .lines()
        .map(|l| {
            let key = l.split('=').next().map(str::trim);
            match changes.iter().find(|(k, _)| Some(*k) == key) {
                Some((k, v)) => format!("{k} = {v}"),
                None => l.to_string(),
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let solver = dir.join("solver.toml");
    std::fs::write(&solver, small).unwrap();
    solver
}

/// Solves on 1 and 2 threads and asserts identical bytes; returns the 2-thread summary.
fn identical_for_one_and_two_threads(changes: &[(&str, &str)]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let solver = small_solver(dir.path(), changes);
    let (a, b) = (dir.path().join("t1.json"), dir.path().join("t2.json"));
    solve(1, &a, &solver);
    let summary = solve(2, &b, &solver);
    let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(x == y, "policies differ between 1 and 2 threads");
    assert!(String::from_utf8(x).unwrap().contains("\"seed\": 7"));
    summary
}

#[test]
fn one_and_two_threads_write_identical_policies() {
    let summary = identical_for_one_and_two_threads(&[
        ("max_iterations", "12"),
        ("particles", "96"),
        ("check_runs", "20000"),
    ]);
    assert_eq!(summary["stop"], "iterations");
}

#[test]
fn a_solve_stopped_by_the_gap_is_as_reproducible_as_one_stopped_by_trials() {
    // A gap of 90% of the upper bound is reached within a few trials.
    let summary = identical_for_one_and_two_threads(&[
        ("max_iterations", "50"),
        ("particles", "96"),
        ("check_runs", "20000"),
        ("target_gap", "0.9"),
    ]);
    assert_eq!(summary["stop"], "target_gap", "{summary}");
    assert!(summary["iterations"].as_u64().unwrap() < 50, "{summary}");
}

#[test]
fn evaluation_prints_the_contract_and_does_not_depend_on_threads() {
    let eval = |threads: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
            .args([
                "policy",
                "eval",
                "policies/default.json",
                "--runs",
                "400",
                "--threads",
                threads,
                "--json",
            ])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let (one, two) = (eval("1"), eval("2"));
    assert_eq!(one, two);
    for key in ["value", "ci95", "runs", "nmac_rate", "nmac_steps_per_run"] {
        assert!(one.get(key).is_some(), "eval --json lacks {key}");
    }
    assert_eq!(one["runs"], 400);
    assert!(one["baselines"]["rule_based"]["policy_minus_this"]["mean"].is_f64());
}
