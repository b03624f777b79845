//! A campaign split into shards — by hand, by a cluster engine's index, or by a run that
//! was killed and resumed — merges into exactly the single run's report, and `sim merge`
//! refuses, naming the part, anything that is not the parts of one campaign.

use crate::common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{json_of, px4_cas, words};
use serde_json::Value;

/// Members of a `--json` report that say how it was flown, not what was measured.
const RUN_MEMBERS: [&str; 9] = [
    "seconds",
    "encounters_per_s",
    "peak_rss_mib",
    "flown",
    "parts",
    "resumed_parts",
    "shard",
    "part",
    "campaign_encounters",
];

/// The report of a successful `px4-cas LINE --json`, without its run members.
fn report(line: &str) -> Value {
    let mut r = json_of(line);
    let o = r.as_object_mut().unwrap();
    for k in RUN_MEMBERS {
        o.remove(k);
    }
    r
}

/// The error `px4-cas LINE` fails with.
fn refusal(line: &str) -> String {
    let o = px4_cas(&words(line));
    assert!(!o.status.success(), "{line} should fail");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn shards(campaign: &str, count: u64, dir: &Path) {
    for i in 0..count {
        let line = format!("{campaign} --shard {i}/{count} --out {}", dir.display());
        let part = json_of(&line);
        assert_eq!(part["shard"]["index"], i);
    }
}

#[test]
fn eight_shards_merged_are_the_single_run_bit_for_bit() {
    for campaign in [
        "sim campaign --scenario random --controller mcvi --encounters 20000 --seed 5",
        "sim campaign --scenario crossing --controller rule-based --vehicle multicopter --encounters 3000 --seed 6",
    ] {
        let single = report(campaign);
        let dir = tempfile::tempdir().unwrap();
        shards(campaign, 8, dir.path());
        let merged = report(&format!("sim merge {}", dir.path().display()));
        assert_eq!(merged, single, "{campaign}");
        assert!(single["nmac"]["count"].as_u64().unwrap() > 0, "{campaign}");
    }
}

#[test]
fn one_shard_reports_its_own_encounters_and_the_engine_can_name_it() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args(words(&format!(
            "sim campaign --scenario head-on --controller rule-based --encounters 10 --shard auto/4 --out {} --json",
            dir.path().display()
        )))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("SLURM_ARRAY_TASK_ID", "2")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["shard"], serde_json::json!({"index": 2, "count": 4}));
    assert_eq!(
        (r["encounters"].clone(), r["campaign_encounters"].clone()),
        (2.into(), 10.into()),
        "encounters 2 and 6"
    );
    assert!(dir.path().join("part-0002-of-0004.json").is_file());
}

#[test]
fn a_campaign_in_parts_resumes_after_a_kill_without_flying_them_again() {
    let campaign = "sim campaign --scenario random --controller mcvi --encounters 200000 --seed 8";
    let single = report(campaign);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let line = format!("{campaign} --out {} --parts 40", out.display());
    // Kill it once its first part is on disk.
    let mut child = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args(words(&line))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = out.join("part-0000-of-0040.json");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !first.exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(first.exists(), "the first part was written within 120 s");
    let written = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("part-")
        })
        .count() as u64;

    let resumed = json_of(&line);
    assert_eq!(resumed["resumed_parts"].as_u64().unwrap(), written);
    assert_eq!(
        resumed["flown"].as_u64().unwrap(),
        (40 - written) * 5000,
        "only the missing parts are flown"
    );
    assert_eq!(report(&line), single, "and the result is the single run's");
    let saved: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("campaign.json")).unwrap()).unwrap();
    assert_eq!(saved, single, "campaign.json holds the report");
}

#[test]
fn merge_refuses_what_is_not_one_campaign_and_names_the_part() {
    let base = "sim campaign --scenario random --controller rule-based --encounters 400";
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| {
        let p = dir.path().join(name);
        std::fs::create_dir_all(&p).unwrap();
        p
    };
    let good = d("good");
    shards(base, 4, &good);
    let part = |n: u64| good.join(format!("part-{n:04}-of-0004.json"));
    let merge = |files: &[&Path]| {
        let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        refusal(&format!("sim merge {}", names.join(" ")))
    };

    // Another seed, scenario, controller, policy or split.
    for (flags, differs) in [
        ("--seed 7", "seed 7 vs 2026"),
        ("", "scenario \"crossing\" vs \"random\""),
        ("--controller mcvi", "controller \"mcvi\" vs \"rule-based\""),
    ] {
        let other = d(&format!("other{}", differs.len()));
        let line = if differs.starts_with("scenario") {
            base.replace("random", "crossing")
        } else if differs.starts_with("controller") {
            base.replace("rule-based", "mcvi")
        } else {
            format!("{base} {flags}")
        };
        shards(&line, 4, &other);
        let foreign = other.join("part-0003-of-0004.json");
        let e = merge(&[&part(0), &part(1), &part(2), &foreign]);
        assert!(
            e.contains(&format!(
                "{} is a part of another campaign",
                foreign.display()
            )) && e.contains(differs),
            "{e}"
        );
    }
    let mcvi = "sim campaign --scenario random --controller mcvi --encounters 400";
    let (a, b) = (d("policy-a"), d("policy-b"));
    shards(mcvi, 2, &a);
    shards(
        &format!("{mcvi} --policy policies/flight.json --model config/model-flight.toml"),
        2,
        &b,
    );
    let e = merge(&[
        &a.join("part-0000-of-0002.json"),
        &b.join("part-0001-of-0002.json"),
    ]);
    assert!(
        e.contains("model \"sha256:") && e.contains("policy \"sha256:"),
        "{e}"
    );

    let halves = d("halves");
    shards(base, 2, &halves);
    let e = merge(&[&part(0), &halves.join("part-0001-of-0002.json")]);
    assert!(
        e.contains("part-0001-of-0002.json is shard 1 of 2, but") && e.contains("is of 4 shards"),
        "{e}"
    );

    // A missing or repeated shard.
    let e = merge(&[&part(0), &part(1), &part(3)]);
    assert!(e.contains("missing shard 2 of 4"), "{e}");
    let copy = d("copy").join("again.json");
    std::fs::copy(part(1), &copy).unwrap();
    let e = merge(&[&part(0), &part(1), &copy, &part(2), &part(3)]);
    assert!(
        e.contains("shard 1 of 4 given twice") && e.contains("again.json"),
        "{e}"
    );

    // A damaged part: truncated, edited, or not a part at all.
    let text = std::fs::read_to_string(part(2)).unwrap();
    let truncated = d("bad").join("truncated.json");
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    let e = merge(&[&part(0), &part(1), &truncated, &part(3)]);
    assert!(
        e.contains(&format!(
            "{}: not a complete campaign part",
            truncated.display()
        )) && e.contains("truncated"),
        "{e}"
    );
    let edited = d("bad").join("edited.json");
    let v: Value = serde_json::from_str(&text).unwrap();
    let both = v["tally"]["pairs"]["both"].as_u64().unwrap();
    let changed = text.replacen(
        &format!("\"both\":{both}"),
        &format!("\"both\":{}", both + 1),
        1,
    );
    assert_ne!(changed, text);
    std::fs::write(&edited, changed).unwrap();
    let e = merge(&[&edited]);
    assert!(
        e.contains("edited.json: its digest does not match its contents"),
        "{e}"
    );
    let report_file = d("bad").join("report.json");
    let o = px4_cas(&words(&format!("{base} --json")));
    std::fs::write(&report_file, &o.stdout).unwrap();
    let e = merge(&[&report_file]);
    assert!(
        e.contains("report.json: not a campaign part: it has no \"format\""),
        "{e}"
    );
    let e = refusal(&format!("sim merge {}", d("empty").display()));
    assert!(e.contains("holds no part-*.json files"), "{e}");
}

#[test]
fn a_split_that_cannot_be_flown_is_refused() {
    let base = "sim campaign --scenario random --controller rule-based --encounters 5";
    let e = refusal(&format!("{base} --shard 1/4"));
    assert!(e.contains("--shard needs --out DIR"), "{e}");
    let e = refusal(&format!("{base} --parts 4"));
    assert!(
        e.contains("--parts splits a campaign") && e.contains("needs --out DIR"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let e = refusal(&format!(
        "{base} --shard 0/6 --out {}",
        dir.path().display()
    ));
    assert!(e.contains("6 shards for a campaign of 5 encounters"), "{e}");
    let e = refusal(&format!(
        "{base} --shard 4/4 --out {}",
        dir.path().display()
    ));
    assert!(
        e.contains("got shard 4 of 4") && e.contains("--array=0-3"),
        "{e}"
    );
    let e = refusal(&format!(
        "{base} --shard auto/4 --out {}",
        dir.path().display()
    ));
    assert!(e.contains("neither SLURM_ARRAY_TASK_ID"), "{e}");
    // A directory holding another campaign's parts is not resumed into.
    let out = dir.path().join("run");
    let line = format!("{base} --out {} --parts 2", out.display());
    json_of(&line);
    let e = refusal(&line.replace("--encounters 5", "--encounters 5 --seed 3"));
    assert!(
        e.contains("part-0000-of-0002.json is a part of another campaign")
            && e.contains("seed 2026 vs 3"),
        "{e}"
    );
}

/// The shipped Kubernetes indexed Job's arguments, run as its pods would be (each with its
/// JOB_COMPLETION_INDEX), with a small campaign and a local directory for its volume.
#[test]
fn the_kubernetes_job_flies_every_shard_once_and_merges() {
    let manifest = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/kubernetes/campaign-job.yaml"),
    )
    .unwrap();
    let value = |key: &str| {
        manifest
            .lines()
            .find_map(|l| l.trim().strip_prefix(key))
            .unwrap_or_else(|| panic!("the manifest has {key}"))
            .trim()
            .to_string()
    };
    assert_eq!(value("completionMode:"), "Indexed");
    let completions: u64 = value("completions:").parse().unwrap();
    let args: Vec<String> = manifest
        .lines()
        .skip_while(|l| l.trim() != "args:")
        .skip(1)
        .map_while(|l| l.trim().strip_prefix("- ").map(str::to_string))
        .collect();
    assert!(
        args.contains(&format!("--shard=auto/{completions}")),
        "{args:?}"
    );
    let dir = tempfile::tempdir().unwrap();
    let local: Vec<String> = args
        .iter()
        .map(|a| match a.split_once('=') {
            Some(("--encounters", _)) => "--encounters=3200".to_string(),
            Some(("--out", _)) => format!("--out={}", dir.path().display()),
            _ => a.clone(),
        })
        .collect();
    for index in 0..completions {
        let o = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
            .args(&local)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env_remove("SLURM_ARRAY_TASK_ID")
            .env("JOB_COMPLETION_INDEX", index.to_string())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let single: Vec<String> = local
        .iter()
        .filter(|a| !a.starts_with("--shard") && !a.starts_with("--out"))
        .cloned()
        .collect();
    let line = single.join(" ");
    assert_eq!(
        report(&format!("sim merge {}", dir.path().display())),
        report(line.trim_end_matches(" --json")),
    );
}
