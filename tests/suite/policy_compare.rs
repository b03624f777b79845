//! `px4-cas policy compare`: every controller flies the same encounters (paired runs), so
//! its rows are what `policy eval` reports for the same seed, and its pair differences are
//! the differences of the rows' means. Bad input is refused in tests/suite/cli_errors.rs.

use serde_json::Value;

use crate::common;
use common::{json_of, px4_cas, words};

const RUNS: &str = "2000";

/// `policy compare` of the default policy given twice, against the shipped model.
fn compare_default_twice(extra: &str) -> Value {
    json_of(&format!(
        "policy compare policies/default.json policies/default.json --model config/model.toml --runs {RUNS} {extra}"
    ))
}

fn f64_of(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

/// `a` and `b` agree to rounding (a mean of differences against a difference of means).
fn assert_close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs())),
        "{what}: {a} vs {b}"
    );
}

#[test]
fn compare_prints_the_contract() {
    let c = compare_default_twice("");
    for key in [
        "model",
        "fingerprint",
        "runs",
        "seed",
        "rows",
        "pairs",
        "best",
    ] {
        assert!(c.get(key).is_some(), "compare --json lacks {key}: {c}");
    }
    assert_eq!(c["model"], "config/model.toml");
    assert_eq!(c["runs"], 2000);
    assert_eq!(c["seed"], 2026);
    let rows = c["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "policies/default.json",
            "policies/default.json",
            "rule_based",
            "unequipped"
        ]
    );
    for r in rows {
        for key in [
            "value",
            "ci95",
            "nmacs",
            "nmac_rate",
            "nmac_ci95",
            "nmac_steps_per_run",
            "beaten_by",
        ] {
            assert!(r.get(key).is_some(), "row lacks {key}: {r}");
        }
        let [lo, hi] = [0, 1].map(|k| r["nmac_ci95"][k].as_f64().unwrap());
        let rate = f64_of(r, "nmac_rate");
        assert!(lo <= rate && rate <= hi, "Clopper–Pearson interval: {r}");
    }
    let pairs = c["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 6, "every ordered pair i < j of 4 rows");
    for p in pairs {
        for key in [
            "i",
            "j",
            "a",
            "b",
            "value_difference",
            "nmac_rate_difference",
        ] {
            assert!(p.get(key).is_some(), "pair lacks {key}: {p}");
        }
        for d in ["value_difference", "nmac_rate_difference"] {
            let (mean, ci95) = (f64_of(&p[d], "mean"), f64_of(&p[d], "ci95"));
            assert_eq!(p[d]["significant"], mean.abs() > ci95, "{p}");
        }
    }
    let best = c["best"]["index"].as_u64().unwrap() as usize;
    let top = rows
        .iter()
        .map(|r| f64_of(r, "value"))
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(f64_of(&rows[best], "value"), top);
    assert_eq!(c["best"]["name"], rows[best]["name"]);
}

#[test]
fn compare_rows_are_eval_on_the_same_encounters_and_pairs_are_differences_of_means() {
    let c = compare_default_twice("");
    let e = json_of(&format!(
        "policy eval policies/default.json --model config/model.toml --runs {RUNS}"
    ));
    let rows = c["rows"].as_array().unwrap();
    let same = |row: &Value, eval: &Value| {
        for key in ["value", "ci95", "nmacs", "nmac_rate", "nmac_steps_per_run"] {
            assert_eq!(row[key], eval[key], "{key}: compare {row} vs eval {eval}");
        }
    };
    same(&rows[0], &e);
    same(&rows[1], &e);
    same(&rows[2], &e["baselines"]["rule_based"]);
    same(&rows[3], &e["baselines"]["unequipped"]);

    for p in c["pairs"].as_array().unwrap() {
        let (i, j) = (
            p["i"].as_u64().unwrap() as usize,
            p["j"].as_u64().unwrap() as usize,
        );
        assert!(i < j, "{p}");
        assert_eq!((&p["a"], &p["b"]), (&rows[i]["name"], &rows[j]["name"]));
        for (d, key) in [
            ("value_difference", "value"),
            ("nmac_rate_difference", "nmac_rate"),
        ] {
            assert_close(
                f64_of(&p[d], "mean"),
                f64_of(&rows[i], key) - f64_of(&rows[j], key),
                &format!("{d} of rows {i} and {j}"),
            );
        }
        if (i, j) == (0, 2) {
            let eval = &e["baselines"]["rule_based"]["policy_minus_this"];
            assert_eq!(p["value_difference"]["mean"], eval["mean"]);
            assert_eq!(p["value_difference"]["ci95"], eval["ci95"]);
        }
    }
    // A policy against itself: every encounter is the same flight.
    let itself = &c["pairs"][0];
    assert_eq!((&itself["i"], &itself["j"]), (&0.into(), &1.into()));
    for d in ["value_difference", "nmac_rate_difference"] {
        assert_eq!(f64_of(&itself[d], "mean"), 0.0);
        assert_eq!(f64_of(&itself[d], "ci95"), 0.0);
        assert_eq!(itself[d]["significant"], false);
    }
    assert_eq!(rows[0]["beaten_by"], rows[1]["beaten_by"]);
}

#[test]
fn compare_does_not_depend_on_threads_and_prints_a_table_without_json() {
    assert_eq!(
        compare_default_twice("--threads 1"),
        compare_default_twice("")
    );
    let o = px4_cas(&words(
        "policy compare policies/default.json --model config/model.toml --runs 200",
    ));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(o.stdout.is_empty(), "human output goes to stderr");
    for needle in [
        "controller",
        "NMAC rate [95% CI]",
        "policies/default.json − rule_based",
        "rule_based − unequipped",
        "best by value:",
    ] {
        assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
    }
}

#[test]
fn across_models_judges_a_policy_on_an_objective_it_was_not_solved_for() {
    // Refused without the flag (tests/suite/cli_errors.rs), flown with it: the flight policy on
    // the paper's model, beside the policy solved for that model, on the same encounters.
    let v = json_of(&format!(
        "policy compare policies/default.json policies/flight.json --model config/model.toml --across-models --runs {RUNS}"
    ));
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows[1]["name"], "policies/flight.json");
    assert!(f64_of(&rows[1], "value").is_finite());
    assert_eq!(v["runs"], 2000);
}

#[test]
fn the_hindsight_bound_lies_above_every_row_on_every_encounter() {
    let c = compare_default_twice("--hindsight");
    let h = &c["hindsight"];
    assert!(
        f64_of(h, "min_margin") >= 0.0,
        "a controller beat the best action sequence on its own encounter: {h}"
    );
    let bound = f64_of(h, "value");
    let rows = c["rows"].as_array().unwrap();
    let below = h["below"].as_array().unwrap();
    assert_eq!(below.len(), rows.len());
    for (row, b) in rows.iter().zip(below) {
        assert_eq!(row["name"], b["name"]);
        assert_close(
            f64_of(b, "mean"),
            bound - f64_of(row, "value"),
            "bound − row",
        );
        assert!(
            f64_of(b, "mean") > f64_of(b, "ci95"),
            "the bound is not above {row}"
        );
    }
    assert!(f64_of(h, "exact_fraction") > 0.9, "{h}");
    assert!(compare_default_twice("").get("hindsight").is_none());
}
