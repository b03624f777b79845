//! Encounter policies: a policy file checked against the encounter model end to end.
//!
//! Everything that loads a policy to use it — `policy check/info/eval`, the simulator, the
//! daemon — goes through [`EncounterPolicy::load`], so a policy solved for another model, a
//! corrupted file or a dangling edge stops start-up with a message and never flies.

use std::path::Path;

use super::params::ModelParams;
use super::EncounterModel;
use crate::pomdp::graph::PolicyGraph;
use crate::pomdp::policy_file::{ModelRecord, PolicyError, PolicyFile};

/// The model name written into encounter policy files.
pub const MODEL_NAME: &str = "encounter";

/// A policy file that passed every check, with its model and graph.
#[derive(Clone, Debug)]
pub struct EncounterPolicy {
    pub file: PolicyFile,
    pub model: EncounterModel,
    pub graph: PolicyGraph,
}

/// The model record for `params`.
pub fn model_record(params: &ModelParams) -> ModelRecord {
    ModelRecord {
        name: MODEL_NAME.to_string(),
        fingerprint: params.fingerprint(),
        params: serde_json::to_value(params).expect("parameters serialise"),
    }
}

impl EncounterPolicy {
    /// Reads `path` and checks: format and version; the graph's shape (every edge to an
    /// existing node, a successor for every observation); the model's name; that the
    /// embedded parameters parse, are valid and match the embedded fingerprint; and that the
    /// actions and observations are the model's.
    pub fn load(path: &Path) -> Result<EncounterPolicy, PolicyError> {
        EncounterPolicy::from_file(path, PolicyFile::read(path)?)
    }

    /// The same checks on a policy file's contents (e.g. one embedded in the binary);
    /// `path` names it in errors.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<EncounterPolicy, PolicyError> {
        EncounterPolicy::from_file(path, PolicyFile::parse(path, bytes)?)
    }

    fn from_file(path: &Path, file: PolicyFile) -> Result<EncounterPolicy, PolicyError> {
        let err = |message: String| PolicyError {
            path: path.to_path_buf(),
            message,
        };
        if file.model.name != MODEL_NAME {
            return Err(err(format!(
                "the policy is for model {:?}, not {MODEL_NAME:?}",
                file.model.name
            )));
        }
        let params: ModelParams = serde_json::from_value(file.model.params.clone())
            .map_err(|e| err(format!("model.params: {e}")))?;
        if params.fingerprint() != file.model.fingerprint {
            return Err(err(format!(
                "model.params do not match model.fingerprint (the file was edited or corrupted): params hash to {}, the file says {}",
                params.fingerprint(),
                file.model.fingerprint
            )));
        }
        let model = EncounterModel::new(params).map_err(|e| err(format!("model.params: {e}")))?;
        file.check_names(&model).map_err(err)?;
        let graph = file.graph().map_err(err)?;
        Ok(EncounterPolicy { file, model, graph })
    }

    /// Checks that the policy was solved for `params` (e.g. `config/model.toml`).
    pub fn check_model(&self, params: &ModelParams, model_path: &Path) -> Result<(), String> {
        if params.fingerprint() == self.file.model.fingerprint {
            return Ok(());
        }
        let differences = differing_keys(
            &self.file.model.params,
            &serde_json::to_value(params).expect("parameters serialise"),
            "",
        );
        // An embedded model (`<embedded config/model.toml>`) is what `solve` uses without --model.
        let solve = if model_path.to_string_lossy().starts_with('<') {
            "`px4-cas solve`".to_string()
        } else {
            format!("`px4-cas solve --model {}`", model_path.display())
        };
        Err(format!(
            "the policy was solved for another model than {}: fingerprints {} (policy) and {} (model) differ in {}. Re-solve with {solve} or pass the model the policy was made for",
            model_path.display(),
            self.file.model.fingerprint,
            params.fingerprint(),
            differences.join(", "),
        ))
    }
}

/// The dotted keys whose values differ between two JSON objects.
fn differing_keys(a: &serde_json::Value, b: &serde_json::Value, prefix: &str) -> Vec<String> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .flat_map(|k| {
                    let p = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => differing_keys(u, v, &p),
                        _ => vec![p],
                    }
                })
                .collect()
        }
        _ if a == b => vec![],
        _ => vec![format!("{prefix} ({a} vs {b})")],
    }
}
