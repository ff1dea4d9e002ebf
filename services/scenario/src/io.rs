//! Loading and saving: JSON, or the bincode twin when the path ends in `.bin` or `.bincode`.

use crate::error::ScenarioError;
use crate::types::Scenario;
use std::path::Path;

fn is_bincode(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("bin") || e.eq_ignore_ascii_case("bincode"))
}

fn bincode_config() -> bincode::config::Configuration {
    bincode::config::standard()
}

impl Scenario {
    /// Reads a scenario (JSON, or bincode for `*.bin`) and validates it. Errors name the file
    /// and the field.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let scenario = if is_bincode(path) {
            Self::from_bincode_bytes(&bytes).map_err(|message| ScenarioError::Bincode {
                path: path.to_path_buf(),
                message,
            })?
        } else {
            Self::from_json_bytes(&bytes).map_err(|(field, message)| ScenarioError::Json {
                path: path.to_path_buf(),
                field,
                message,
            })?
        };
        scenario
            .validate()
            .map_err(|source| ScenarioError::Invalid {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(scenario)
    }

    /// Parses JSON without validating; on failure gives (field path, message).
    pub fn from_json_bytes(bytes: &[u8]) -> Result<Scenario, (String, String)> {
        let mut de = serde_json::Deserializer::from_slice(bytes);
        serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let field = e.path().to_string();
            let field = if field == "." {
                "<root>".to_string()
            } else {
                field
            };
            (field, e.into_inner().to_string())
        })
    }

    /// Parses JSON text and validates it.
    pub fn from_json_str(text: &str) -> Result<Scenario, ScenarioError> {
        let path = std::path::PathBuf::from("<string>");
        let scenario = Self::from_json_bytes(text.as_bytes()).map_err(|(field, message)| {
            ScenarioError::Json {
                path: path.clone(),
                field,
                message,
            }
        })?;
        scenario
            .validate()
            .map_err(|source| ScenarioError::Invalid { path, source })?;
        Ok(scenario)
    }

    /// Decodes the bincode twin without validating.
    pub fn from_bincode_bytes(bytes: &[u8]) -> Result<Scenario, String> {
        let (scenario, _) =
            bincode::serde::decode_from_slice(bytes, bincode_config()).map_err(|e| {
                let hint = match e {
                    bincode::error::DecodeError::UnexpectedEnd { .. } => {
                        " (a .bin written before its last field, `traffic_lights`, was added: \
                         write it again with scenario-gen or from its JSON)"
                    }
                    _ => "",
                };
                format!("{e}{hint}")
            })?;
        Ok(scenario)
    }

    /// The bincode twin's bytes.
    pub fn to_bincode_bytes(&self) -> Result<Vec<u8>, String> {
        bincode::serde::encode_to_vec(self, bincode_config()).map_err(|e| e.to_string())
    }

    /// Compact JSON text.
    pub fn to_json_string(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string(self)
    }

    /// Writes the scenario: bincode for `*.bin`, compact JSON otherwise. Not validated here:
    /// generators call [`Scenario::validate`] themselves.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), ScenarioError> {
        let path = path.as_ref();
        let bytes = if is_bincode(path) {
            self.to_bincode_bytes()
                .map_err(|message| ScenarioError::Bincode {
                    path: path.to_path_buf(),
                    message,
                })?
        } else {
            serde_json::to_vec(self).map_err(|e| ScenarioError::Json {
                path: path.to_path_buf(),
                field: "<root>".to_string(),
                message: e.to_string(),
            })?
        };
        std::fs::write(path, bytes).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// The scenario files among `inputs`: files as given, and the `.json` / `.bin` / `.bincode`
/// entries of directories (not recursive, sorted by name so a run does not depend on directory
/// order). Every CLI that takes "files or folders of scenarios" resolves them here.
pub fn scenario_files(
    inputs: &[std::path::PathBuf],
) -> Result<Vec<std::path::PathBuf>, crate::ScenarioError> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let io = |source| crate::ScenarioError::Io {
                path: input.clone(),
                source,
            };
            let mut found = Vec::new();
            for entry in std::fs::read_dir(input).map_err(io)? {
                let path = entry
                    .map_err(|source| crate::ScenarioError::Io {
                        path: input.clone(),
                        source,
                    })?
                    .path();
                if matches!(
                    path.extension().and_then(|e| e.to_str()),
                    Some("json" | "bin" | "bincode")
                ) {
                    found.push(path);
                }
            }
            found.sort();
            files.extend(found);
        } else {
            files.push(input.clone());
        }
    }
    Ok(files)
}
