//! The same seed gives the same policy bytes whatever the thread count.

use std::process::Command;

fn solve(threads: usize, out: &std::path::Path, solver: &std::path::Path) {
    let status = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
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
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn one_and_two_threads_write_identical_policies() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/solver.toml"))
        .unwrap();
    let small: String = text
        .lines()
        .map(|l| match l.split('=').next().map(str::trim) {
            Some("max_iterations") => "max_iterations = 12".to_string(),
            Some("particles") => "particles = 96".to_string(),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let solver = dir.path().join("solver.toml");
    std::fs::write(&solver, small).unwrap();
    let (a, b) = (dir.path().join("t1.json"), dir.path().join("t2.json"));
    solve(1, &a, &solver);
    solve(2, &b, &solver);
    let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(x == y, "policies differ between 1 and 2 threads");
    assert!(String::from_utf8(x).unwrap().contains("\"seed\": 7"));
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
