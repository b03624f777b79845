//! Shards of a campaign and their part files: how one campaign is flown by many processes —
//! the tasks of a cluster engine's array job, or one machine resuming after it was killed —
//! and merged back into exactly the single run's result.
//!
//! Shard I of N flies encounters I, I+N, I+2N, … of the campaign's seed. Its [`Tally`] is
//! written as a part file naming the campaign it belongs to ([`CampaignId`]: scenario,
//! controller, vehicle, seed, size and the fingerprints of the model, simulator parameters
//! and policy), its shard and a digest of its contents. [`merge`] accepts only the N parts
//! of one campaign, each once, and says which part is wrong otherwise.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::campaign::{CampaignId, Tally, TallyRecord};
use crate::pomdp::policy_file::sha256;

/// The environment variables cluster engines put a task's index in, in the order they are
/// read: Slurm array jobs, then Kubernetes indexed Jobs.
pub const INDEX_VARIABLES: [&str; 2] = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"];

/// The `format` member of a part file.
pub const PART_FORMAT: &str = "px4-cas-campaign-part";
/// The part file format's version.
pub const PART_VERSION: u32 = 1;

/// Which encounters of a campaign to fly: `index`, `index + count`, `index + 2·count`, ….
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// The whole campaign.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N`, or `auto/N` with I from the first of [`INDEX_VARIABLES`] that `env` has.
    pub fn parse(s: &str, env: &dyn Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let usage = "--shard takes I/N (fly encounters I, I+N, I+2N, …; 0 ≤ I < N) or auto/N (I from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX)";
        let (index, count) = s
            .split_once('/')
            .ok_or_else(|| format!("{usage}; got {s:?}"))?;
        let count: u64 = count
            .parse()
            .map_err(|_| format!("{usage}; got {s:?}: N is not a whole number"))?;
        let index: u64 = if index == "auto" {
            let (name, value) = INDEX_VARIABLES
                .iter()
                .find_map(|name| env(name).map(|v| (*name, v)))
                .ok_or_else(|| {
                    format!(
                        "--shard {s}: neither SLURM_ARRAY_TASK_ID (a Slurm array job) nor JOB_COMPLETION_INDEX (a Kubernetes indexed Job) is set; outside a cluster engine give the index, e.g. --shard 0/{count}"
                    )
                })?;
            value
                .trim()
                .parse()
                .map_err(|_| format!("--shard {s}: {name}={value:?} is not a whole number"))?
        } else {
            index
                .parse()
                .map_err(|_| format!("{usage}; got {s:?}: I is not a whole number"))?
        };
        if count == 0 || index >= count {
            return Err(format!(
                "--shard {s}: the index must be below the number of shards (0 ≤ I < N), got shard {index} of {count}{}",
                if count > 0 { format!("; a Slurm array for {count} shards is --array=0-{}", count - 1) } else { String::new() }
            ));
        }
        Ok(Shard { index, count })
    }

    /// Checks that a campaign of `total` encounters has at least one for every shard.
    pub fn check(self, total: u64) -> Result<(), String> {
        if self.count > total {
            return Err(format!(
                "{} shards for a campaign of {total} encounters: use at most {total} shards",
                self.count
            ));
        }
        Ok(())
    }

    /// How many of a campaign's `total` encounters this shard flies.
    pub fn encounters(self, total: u64) -> u64 {
        if self.index >= total {
            0
        } else {
            (total - self.index - 1) / self.count + 1
        }
    }

    /// The campaign's index of the shard's `j`-th encounter.
    pub fn encounter(self, j: u64) -> u64 {
        self.index + j * self.count
    }

    /// The part file's name, e.g. `part-0003-of-0008.json`.
    pub fn file_name(self) -> String {
        format!("part-{:04}-of-{:04}.json", self.index, self.count)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "shard {} of {}", self.index, self.count)
    }
}

/// A part file as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PartFile {
    format: String,
    version: u32,
    campaign: CampaignId,
    shard: Shard,
    tally: TallyRecord,
    /// `sha256:` of the file's JSON without this member.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    digest: Option<String>,
}

impl PartFile {
    fn digest(&self) -> String {
        let bare = PartFile {
            digest: None,
            ..self.clone()
        };
        sha256(
            serde_json::to_string(&bare)
                .expect("a part serialises")
                .as_bytes(),
        )
    }
}

/// One shard's result, read back and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub path: PathBuf,
    pub campaign: CampaignId,
    pub shard: Shard,
    pub tally: Tally,
}

impl Part {
    /// Writes the part of `campaign` that `shard` flew into `dir` (as
    /// [`Shard::file_name`]), atomically: a reader, or a run resuming after a kill, sees
    /// the whole file or none.
    pub fn write(
        dir: &Path,
        campaign: &CampaignId,
        shard: Shard,
        tally: &Tally,
    ) -> Result<PathBuf, String> {
        let mut file = PartFile {
            format: PART_FORMAT.to_string(),
            version: PART_VERSION,
            campaign: campaign.clone(),
            shard,
            tally: tally.record_of(),
            digest: None,
        };
        file.digest = Some(file.digest());
        let path = dir.join(shard.file_name());
        let partial = dir.join(format!(".{}.partial", shard.file_name()));
        let text = serde_json::to_string(&file).expect("a part serialises");
        std::fs::write(&partial, text + "\n")
            .and_then(|()| std::fs::rename(&partial, &path))
            .map_err(|e| format!("writing {}: {e}", path.display()))?;
        Ok(path)
    }

    /// Reads and checks a part file: its format, its digest, its shard, and that it holds
    /// exactly the encounters of its shard.
    pub fn read(path: &Path) -> Result<Part, String> {
        let at = |message: String| format!("{}: {message}", path.display());
        let text = std::fs::read_to_string(path).map_err(|e| at(format!("cannot read it: {e}")))?;
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            at(format!(
                "not a complete campaign part ({e}); was it truncated while copied? Fly its shard again"
            ))
        })?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(PART_FORMAT) => {}
            Some(other) => {
                return Err(at(format!(
                    "not a campaign part: its format is {other:?}, a part's is {PART_FORMAT:?} (written by `sim campaign --shard I/N --out DIR`)"
                )))
            }
            None => {
                return Err(at(format!(
                    "not a campaign part: it has no \"format\": {PART_FORMAT:?} (parts are written by `sim campaign --shard I/N --out DIR`)"
                )))
            }
        }
        match value.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v == u64::from(PART_VERSION) => {}
            v => {
                return Err(at(format!(
                    "part format version {} is not the {PART_VERSION} this px4-cas reads; fly it again with this version",
                    v.map_or("(missing)".to_string(), |v| v.to_string())
                )))
            }
        }
        let file: PartFile = serde_json::from_value(value)
            .map_err(|e| at(format!("malformed campaign part: {e}")))?;
        match &file.digest {
            Some(d) if *d == file.digest() => {}
            Some(_) => {
                return Err(at(
                    "its digest does not match its contents: the file was edited or corrupted; fly its shard again"
                        .to_string(),
                ))
            }
            None => return Err(at("it has no digest".to_string())),
        }
        let shard = file.shard;
        if shard.count == 0 || shard.index >= shard.count {
            return Err(at(format!(
                "{shard} does not exist (the index must be below the count)"
            )));
        }
        let tally = Tally::from_record(&file.tally).map_err(|e| at(format!("tally.{e}")))?;
        let expected = shard.encounters(file.campaign.encounters);
        if tally.encounters != expected {
            return Err(at(format!(
                "it holds {} encounters, but {shard} of a {}-encounter campaign has {expected}",
                tally.encounters, file.campaign.encounters
            )));
        }
        Ok(Part {
            path: path.to_path_buf(),
            campaign: file.campaign,
            shard,
            tally,
        })
    }
}

/// How two campaigns differ, member by member (`seed 7 vs 2026`).
pub fn differences(a: &CampaignId, b: &CampaignId) -> Vec<String> {
    let (a, b) = (
        serde_json::to_value(a).expect("an id serialises"),
        serde_json::to_value(b).expect("an id serialises"),
    );
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        unreachable!("a campaign id is an object")
    };
    a.iter()
        .filter(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| format!("{k} {v} vs {}", b[k]))
        .collect()
}

/// Merges the parts of one campaign: every shard of it exactly once. The result equals
/// the single run's tally bit for bit.
pub fn merge(parts: &[Part]) -> Result<(CampaignId, Tally), String> {
    let first = parts
        .first()
        .ok_or("no parts to merge: give the part files (or the directory) that `sim campaign --shard` wrote")?;
    let count = first.shard.count;
    let mut by_index: Vec<Option<&Part>> = vec![None; count as usize];
    for part in parts {
        let differ = differences(&part.campaign, &first.campaign);
        if !differ.is_empty() {
            return Err(format!(
                "{} is a part of another campaign than {}: {}",
                part.path.display(),
                first.path.display(),
                differ.join(", ")
            ));
        }
        if part.shard.count != count {
            return Err(format!(
                "{} is {}, but {} is of {count} shards: parts of one split only",
                part.path.display(),
                part.shard,
                first.path.display()
            ));
        }
        let slot = &mut by_index[part.shard.index as usize];
        if let Some(other) = slot {
            return Err(format!(
                "{} given twice: {} and {}",
                part.shard,
                other.path.display(),
                part.path.display()
            ));
        }
        *slot = Some(part);
    }
    let missing: Vec<String> = (0..count)
        .filter(|&i| by_index[i as usize].is_none())
        .map(|i| i.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "missing shard{} {} of {count} (have {} parts of the campaign of {})",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            parts.len(),
            first.path.display()
        ));
    }
    let mut tally = Tally::default();
    for part in by_index.into_iter().flatten() {
        tally.merge(&part.tally);
    }
    Ok((first.campaign.clone(), tally))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| {
            vars.iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_partition_the_encounters() {
        for total in [1u64, 7, 8, 9, 100] {
            for count in 1..=total.min(9) {
                let mut seen = vec![0; total as usize];
                for index in 0..count {
                    let s = Shard { index, count };
                    for j in 0..s.encounters(total) {
                        seen[s.encounter(j) as usize] += 1;
                    }
                }
                assert!(seen.iter().all(|&n| n == 1), "{total} in {count}");
            }
        }
    }

    #[test]
    fn a_shard_is_given_or_taken_from_the_cluster_engine() {
        let none = env(&[]);
        assert_eq!(Shard::parse("3/8", &none), Ok(Shard { index: 3, count: 8 }));
        let slurm = env(&[("SLURM_ARRAY_TASK_ID", "5"), ("JOB_COMPLETION_INDEX", "1")]);
        assert_eq!(Shard::parse("auto/8", &slurm).unwrap().index, 5);
        let k8s = env(&[("JOB_COMPLETION_INDEX", "2")]);
        assert_eq!(Shard::parse("auto/4", &k8s).unwrap().index, 2);
        let e = Shard::parse("auto/8", &none).unwrap_err();
        assert!(
            e.contains("neither SLURM_ARRAY_TASK_ID") && e.contains("--shard 0/8"),
            "{e}"
        );
        let e = Shard::parse("auto/4", &env(&[("SLURM_ARRAY_TASK_ID", "4")])).unwrap_err();
        assert!(
            e.contains("shard 4 of 4") && e.contains("--array=0-3"),
            "{e}"
        );
        assert!(Shard::parse("8/8", &none)
            .unwrap_err()
            .contains("0 ≤ I < N"));
        assert!(Shard::parse("3", &none).unwrap_err().contains("got \"3\""));
        assert!(Shard::parse("x/8", &none)
            .unwrap_err()
            .contains("I is not a whole number"));
        assert!(Shard::parse("0/0", &none)
            .unwrap_err()
            .contains("shard 0 of 0"));
    }

    #[test]
    fn a_campaign_has_an_encounter_for_every_shard() {
        assert!(Shard { index: 0, count: 5 }.check(5).is_ok());
        assert_eq!(
            Shard { index: 0, count: 6 }.check(5).unwrap_err(),
            "6 shards for a campaign of 5 encounters: use at most 5 shards"
        );
    }
}
