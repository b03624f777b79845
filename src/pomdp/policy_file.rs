//! The versioned policy file: a solved graph with everything needed to trust it.
//!
//! The file records the format and version, the model's name, parameters and fingerprint,
//! the solver's parameters (seed included), the bounds the solver reached, the action and
//! observation names, the start rule and the nodes. It deliberately holds nothing that
//! depends on the machine or the thread count (no timings), so the same seed writes the
//! same bytes. Its last member is a digest of all the bytes before it, so that a file
//! corrupted on the companion computer's card (one flipped bit in a successor index still
//! makes a valid graph) is refused rather than flown. `docs/policy-format.md` is the
//! reference for every field.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::graph::{Node, NodeId, PolicyGraph, Start};
use super::mcvi::{Solution, SolverParams, StopReason};
use super::Pomdp;

/// The `format` field of every policy file.
pub const FORMAT: &str = "px4-cas-policy";
/// The version this build writes and reads. Version 2 walks the graph as the model's
/// parameters say (the encounter model's `protocol.max_unseen_steps`); version 1 files were solved
/// for a walk in which N always released control, so they are refused with the way to
/// re-solve them rather than flown under rules they were not optimised for.
pub const VERSION: u32 = 2;

/// The model a policy was solved for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelRecord {
    pub name: String,
    pub fingerprint: String,
    pub params: serde_json::Value,
}

/// What the solver reached.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundsRecord {
    /// The graph's value at b0 by the solver's independent check (`solver.check_runs`
    /// episodes on streams no choice of the solver used); `policy eval` gives another.
    pub lower_bound: f64,
    /// Half-width of its 95% interval (absent in files written before the check existed,
    /// whose `lower_bound` was the solver's selection-biased estimate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_ci95: Option<f64>,
    /// The solver's upper bound on the optimal value at b0.
    pub upper_bound: f64,
    pub iterations: usize,
    pub backups: u64,
    pub stop: StopReason,
}

/// How a walk starts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum StartRecord {
    Node(NodeId),
    /// Entry node per observation index (`null`: that observation does not start it).
    ByObservation(Vec<Option<NodeId>>),
}

/// One node. Node 0 is `{"id": 0, "terminal": true}`; others carry an action index and
/// one successor per observation index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeRecord {
    pub id: NodeId,
    #[serde(default)]
    pub terminal: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub next: Option<Vec<NodeId>>,
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyFile {
    pub format: String,
    pub version: u32,
    pub model: ModelRecord,
    pub solver: SolverParams,
    pub bounds: BoundsRecord,
    pub actions: Vec<String>,
    pub observations: Vec<String>,
    pub start: StartRecord,
    pub nodes: Vec<NodeRecord>,
    /// The digest of the policy file the solve started from (`px4-cas solve --warm-start`);
    /// absent for a solve from scratch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_start: Option<String>,
    /// `sha256:` + hex of the file's bytes without this member (see [`PolicyFile::to_bytes`]);
    /// files written before it existed have none and are checked for shape only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub digest: Option<String>,
}

/// `sha256:` and the hex SHA-256 of `bytes`.
pub fn sha256(bytes: &[u8]) -> String {
    let hex: String = Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    format!("sha256:{hex}")
}

/// The digest member as [`PolicyFile::to_bytes`] writes it, last in the object.
fn digest_member(digest: &str) -> String {
    format!(",\n  \"digest\": \"{digest}\"\n}}\n")
}

/// A policy file that cannot be used.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyError {
    pub path: PathBuf,
    pub message: String,
}

impl fmt::Display for PolicyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for PolicyError {}

impl PolicyFile {
    /// The file for a solution of `pomdp`, whose parameters are `model`.
    pub fn new<P: Pomdp>(
        pomdp: &P,
        model: ModelRecord,
        solver: SolverParams,
        solution: &Solution,
    ) -> PolicyFile {
        let g = &solution.graph;
        let nodes = g
            .nodes()
            .iter()
            .enumerate()
            .map(|(i, n)| NodeRecord {
                id: i as NodeId,
                terminal: n.is_none(),
                action: n.as_ref().map(|n| n.action),
                next: n.as_ref().map(|n| n.next.clone()),
            })
            .collect();
        PolicyFile {
            format: FORMAT.to_string(),
            version: VERSION,
            model,
            solver,
            bounds: BoundsRecord {
                lower_bound: solution.progress.lower_bound,
                lower_ci95: Some(solution.progress.lower_ci95),
                upper_bound: solution.progress.upper_bound,
                iterations: solution.progress.iteration,
                backups: solution.progress.backups,
                stop: solution.stop,
            },
            actions: (0..pomdp.num_actions())
                .map(|a| pomdp.action_name(a))
                .collect(),
            observations: (0..pomdp.num_observations())
                .map(|o| pomdp.observation_name(o))
                .collect(),
            start: match g.start() {
                Start::Node(id) => StartRecord::Node(*id),
                Start::ByObservation(e) => StartRecord::ByObservation(e.clone()),
            },
            nodes,
            warm_start: None,
            digest: None,
        }
    }

    /// Serialises to the file's bytes: pretty JSON, newline-terminated, the last member
    /// `"digest"` = [`sha256`] of the bytes the file would have without it.
    pub fn to_bytes(&self) -> Vec<u8> {
        let (mut body, digest) = self.bare_and_digest();
        body.truncate(body.len() - 2); // the closing "\n}"
        body.push_str(&digest_member(&digest));
        body.into_bytes()
    }

    /// The digest [`PolicyFile::to_bytes`] writes: the file's own when it has one, or the one
    /// it would have.
    pub fn canonical_digest(&self) -> String {
        self.digest
            .clone()
            .unwrap_or_else(|| self.bare_and_digest().1)
    }

    /// The pretty JSON without the digest member, and its digest.
    fn bare_and_digest(&self) -> (String, String) {
        let bare = PolicyFile {
            digest: None,
            ..self.clone()
        };
        let body = serde_json::to_string_pretty(&bare).expect("policy serialises");
        let digest = sha256(format!("{body}\n").as_bytes());
        (body, digest)
    }

    /// Writes atomically (temporary file, then rename), so a reader never sees half a file.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, self.to_bytes())?;
        std::fs::rename(&tmp, path)
    }

    /// Reads and parses `path`, checking the format, the version and the graph's shape.
    pub fn read(path: &Path) -> Result<PolicyFile, PolicyError> {
        let bytes = std::fs::read(path).map_err(|e| PolicyError {
            path: path.to_path_buf(),
            message: format!("cannot read the file: {e}"),
        })?;
        PolicyFile::parse(path, &bytes)
    }

    /// Parses and shape-checks the contents of a policy file; `path` names it in errors.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<PolicyFile, PolicyError> {
        let err = |message: String| PolicyError {
            path: path.to_path_buf(),
            message,
        };
        let file: PolicyFile = serde_json::from_slice(bytes).map_err(|e| {
            let hint = if e.is_eof() {
                " (the file is truncated)"
            } else {
                ""
            };
            err(format!(
                "not a valid policy file: line {}, column {}: {e}{hint}",
                e.line(),
                e.column()
            ))
        })?;
        if let Some(digest) = &file.digest {
            let member = digest_member(digest);
            let body = bytes.strip_suffix(member.as_bytes()).ok_or_else(|| {
                err(
                    "`digest` is not the last member as px4-cas writes it: the file was \
                         edited (re-solve it, or remove `digest` to skip the check)"
                        .into(),
                )
            })?;
            let actual = sha256(&[body, b"\n}\n"].concat());
            if actual != *digest {
                return Err(err(format!(
                    "the contents hash to {actual}, the file says {digest}: the file was \
                     corrupted or edited after it was written"
                )));
            }
        }
        file.check_shape().map_err(err)?;
        Ok(file)
    }

    fn check_shape(&self) -> Result<(), String> {
        if self.format != FORMAT {
            return Err(format!(
                "`format` is {:?}; expected {FORMAT:?}",
                self.format
            ));
        }
        if self.version == 1 {
            return Err(format!(
                "policy format version 1 is no longer read: its graphs were solved for a walk \
                 in which N always hands control back, and this px4-cas (version {VERSION}) \
                 walks the graph as model.params.protocol says. Re-solve it with the model \
                 and seed it records: `px4-cas solve --model M --seed {} --out F`, with \
                 `[protocol] max_unseen_steps = 0` in M to keep the old walk",
                self.solver.seed
            ));
        }
        if self.version != VERSION {
            return Err(format!(
                "policy format version {} is not supported: this px4-cas reads version {VERSION}",
                self.version
            ));
        }
        self.graph()?.validate(self.actions.len())
    }

    /// The policy graph the file describes.
    pub fn graph(&self) -> Result<PolicyGraph, String> {
        let mut nodes: Vec<Option<Node>> = Vec::with_capacity(self.nodes.len());
        for (i, n) in self.nodes.iter().enumerate() {
            if n.id as usize != i {
                return Err(format!(
                    "nodes[{i}] has id {}; ids must be 0, 1, 2, … in order",
                    n.id
                ));
            }
            nodes.push(match (n.terminal, n.action, &n.next) {
                (true, None, None) => None,
                (false, Some(action), Some(next)) => Some(Node {
                    action,
                    next: next.clone(),
                }),
                (true, _, _) => {
                    return Err(format!(
                        "node {i} is terminal but has an action or successors"
                    ))
                }
                (false, _, _) => {
                    return Err(format!(
                        "node {i} is not terminal, so it needs both `action` and `next`"
                    ))
                }
            });
        }
        let start = match &self.start {
            StartRecord::Node(id) => Start::Node(*id),
            StartRecord::ByObservation(e) => Start::ByObservation(e.clone()),
        };
        Ok(PolicyGraph::from_parts(
            self.observations.len(),
            nodes,
            start,
        ))
    }

    /// Checks that the file was solved for a problem with `pomdp`'s actions and observations.
    pub fn check_names<P: Pomdp>(&self, pomdp: &P) -> Result<(), String> {
        let actions: Vec<String> = (0..pomdp.num_actions())
            .map(|a| pomdp.action_name(a))
            .collect();
        let observations: Vec<String> = (0..pomdp.num_observations())
            .map(|o| pomdp.observation_name(o))
            .collect();
        if actions != self.actions {
            return Err(format!(
                "actions are {:?}; the model has {:?}",
                self.actions, actions
            ));
        }
        if observations != self.observations {
            return Err(format!(
                "observations are {:?}; the model has {:?}",
                self.observations, observations
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> (PathBuf, Vec<u8>) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/flight.json");
        let bytes = std::fs::read(&path).unwrap();
        (path, bytes)
    }

    #[test]
    fn the_digest_covers_every_byte_and_writing_reproduces_the_file() {
        let (path, bytes) = shipped();
        let file = PolicyFile::parse(&path, &bytes).unwrap();
        assert!(file
            .digest
            .as_deref()
            .is_some_and(|d| d.starts_with("sha256:")));
        assert!(file.to_bytes() == bytes);
        let without = PolicyFile {
            digest: None,
            ..file.clone()
        };
        assert!(
            without.to_bytes() == bytes,
            "the digest is computed, not copied"
        );
    }

    #[test]
    fn any_flipped_bit_is_refused() {
        let (path, bytes) = shipped();
        let mut accepted = vec![];
        // Every bit of every 13th byte (≈ 13 000 files; a changed successor index was
        // accepted as another valid graph before the digest).
        for at in (0..bytes.len()).step_by(13) {
            for bit in 0..8 {
                let mut bad = bytes.clone();
                bad[at] ^= 1 << bit;
                if PolicyFile::parse(&path, &bad).is_ok() {
                    accepted.push((at, bit));
                }
            }
        }
        assert!(
            accepted.is_empty(),
            "accepted with a flipped bit: {accepted:?}"
        );
        let mut bad = bytes.clone();
        let next = String::from_utf8_lossy(&bytes).find("\"next\": [").unwrap();
        let at = next + bytes[next..].iter().position(u8::is_ascii_digit).unwrap();
        bad[at] ^= 1; // a successor index, 2 ↔ 3 and so on
        let e = PolicyFile::parse(&path, &bad).unwrap_err().to_string();
        assert!(
            e.contains("flight.json") && e.contains("corrupted or edited"),
            "{e}"
        );
    }

    #[test]
    fn a_file_without_a_digest_is_checked_for_shape_only() {
        let (path, bytes) = shipped();
        let text = String::from_utf8(bytes).unwrap();
        let digest = PolicyFile::parse(&path, text.as_bytes())
            .unwrap()
            .digest
            .unwrap();
        let bare = text.replace(&digest_member(&digest), "\n}\n");
        let file = PolicyFile::parse(&path, bare.as_bytes()).unwrap();
        assert_eq!(file.digest, None);
        let reformatted = text.replace("\n  \"digest\"", "\n \"digest\"");
        let e = PolicyFile::parse(&path, reformatted.as_bytes())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("not the last member as px4-cas writes it"),
            "{e}"
        );
    }
}
