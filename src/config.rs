//! Loading TOML configuration with errors that point at the offending line.
//!
//! Every config file (model, solver, daemon) is parsed with unknown keys rejected, and
//! every error — a syntax error, an unknown key, a wrong type, or a value out of range found
//! by validation afterwards — names the file, the line, the `[section] key` and what was
//! expected, so the user can fix it without reading our source.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A configuration file that could not be used.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    pub path: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// `section.key`, when known.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": key `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

/// A TOML document kept with its text, so that later validation errors can be located.
pub struct Source {
    pub path: PathBuf,
    pub text: String,
}

impl Source {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Source, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            path: path.to_path_buf(),
            line: None,
            key: None,
            message: format!("cannot read the file: {e}"),
        })?;
        Ok(Source {
            path: path.to_path_buf(),
            text,
        })
    }

    /// Parses the document into `T`, rejecting syntax errors, unknown keys and wrong types.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        toml::from_str(&self.text).map_err(|e| {
            let line = e.span().map(|s| {
                self.text[..s.start.min(self.text.len())]
                    .matches('\n')
                    .count()
                    + 1
            });
            let key = line.and_then(|l| self.key_at(l));
            ConfigError {
                path: self.path.clone(),
                line,
                key,
                message: e.message().trim().to_string(),
            }
        })
    }

    /// An error about `section.key` (`section` may be empty for top-level keys), located at
    /// the line that sets it if the file does.
    pub fn invalid(&self, section: &str, key: &str, message: impl Into<String>) -> ConfigError {
        let dotted = if section.is_empty() {
            key.to_string()
        } else {
            format!("{section}.{key}")
        };
        ConfigError {
            path: self.path.clone(),
            line: self.line_of(section, key),
            key: Some(dotted),
            message: message.into(),
        }
    }

    /// The `section.key` set on 1-based line `line`.
    fn key_at(&self, line: usize) -> Option<String> {
        let text = self.text.lines().nth(line - 1)?;
        let key = text.split('=').next()?.trim();
        if key.is_empty() || key.starts_with('[') || !text.contains('=') {
            return None;
        }
        Some(match sections(&self.text).nth(line - 1).flatten() {
            Some(s) => format!("{s}.{key}"),
            None => key.to_string(),
        })
    }

    /// The 1-based line setting `key` inside `[section]` (the n-th `[[array]]` table is
    /// `array[n]`, counting from 0).
    fn line_of(&self, section: &str, key: &str) -> Option<usize> {
        let want = (!section.is_empty()).then_some(section);
        self.text
            .lines()
            .zip(sections(&self.text))
            .position(|(l, s)| {
                s.as_deref() == want
                    && l.contains('=')
                    && l.split('=').next().map(str::trim) == Some(key)
            })
            .map(|i| i + 1)
    }
}

/// The section each line of a TOML text belongs to: `[a.b]` → `a.b`, the n-th `[[a.b]]` →
/// `a.b[n]`; `None` before the first header (and on header lines no key is set).
fn sections(text: &str) -> impl Iterator<Item = Option<String>> + '_ {
    let mut current: Option<String> = None;
    let mut arrays: std::collections::HashMap<String, usize> = Default::default();
    text.lines().map(move |l| {
        let t = l.trim();
        if let Some(name) = t.strip_prefix("[[").and_then(|t| t.strip_suffix("]]")) {
            let name = name.trim().to_string();
            let n = arrays.entry(name.clone()).or_insert(0);
            current = Some(format!("{name}[{n}]"));
            *n += 1;
        } else if let Some(name) = t.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
            current = Some(name.trim().to_string());
        }
        current.clone()
    })
}

/// Reads and parses `path` into `T`.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<(T, Source), ConfigError> {
    let source = Source::read(path)?;
    let value = source.parse()?;
    Ok((value, source))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Demo {
        top: Option<u32>,
        section: Inner,
    }
    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        radius_m: f64,
    }

    fn source(text: &str) -> Source {
        Source {
            path: PathBuf::from("demo.toml"),
            text: text.to_string(),
        }
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let err = source("top = 1\n[section]\nradius_m = 2.0\nradius = 3.0\n")
            .parse::<Demo>()
            .unwrap_err();
        assert_eq!(err.line, Some(4));
        assert_eq!(err.key.as_deref(), Some("section.radius"));
        assert!(err.message.contains("unknown field `radius`"), "{err}");
        assert!(
            err.to_string()
                .starts_with("demo.toml:4: key `section.radius`:"),
            "{err}"
        );
    }

    #[test]
    fn wrong_type_is_named_with_its_line() {
        let err = source("[section]\nradius_m = \"ten\"\n")
            .parse::<Demo>()
            .unwrap_err();
        assert_eq!(
            (err.line, err.key.as_deref()),
            (Some(2), Some("section.radius_m"))
        );
        assert!(err.message.contains("expected f64"), "{err}");
    }

    #[test]
    fn validation_errors_find_the_line_that_set_the_key() {
        let s = source("top = 1\n[section]\n# comment\nradius_m = -2.0\n");
        let err = s.invalid("section", "radius_m", "must be positive");
        assert_eq!(
            err.to_string(),
            "demo.toml:4: key `section.radius_m`: must be positive"
        );
        assert_eq!(s.invalid("", "top", "x").line, Some(1));
        assert_eq!(s.invalid("section", "absent", "x").line, None);
    }

    #[test]
    fn array_tables_are_numbered_from_zero() {
        let s = source("[links.a]\nk = 1\n[[links.extra]]\nk = 2\n[[links.extra]]\nk = 3\n");
        assert_eq!(s.invalid("links.a", "k", "x").line, Some(2));
        assert_eq!(s.invalid("links.extra[0]", "k", "x").line, Some(4));
        assert_eq!(s.invalid("links.extra[1]", "k", "x").line, Some(6));
        assert_eq!(s.key_at(6).as_deref(), Some("links.extra[1].k"));
    }
}
