//! Loading a scene: TOML parsing, `--set KEY=VALUE` overrides, validation,
//! and errors that name the file, the key and its line.

use std::path::{Path, PathBuf};

use crate::scene::{Invalid, Scene};

/// A scene-file error: file, key, line (where known) and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The scene file.
        file: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type (the parser's message names
    /// the key, line and column).
    #[error("{file}: {message}")]
    Parse {
        /// The scene file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The scene with its `--set` overrides cannot be written back as TOML.
    #[error("{file}: {source}")]
    Rebuild {
        /// The scene file.
        file: PathBuf,
        /// The serialiser's error.
        source: toml::ser::Error,
    },
    /// A `--set KEY=VALUE` override that is malformed, names an unknown key,
    /// or gives a value of the wrong type or out of range. The file has no
    /// line for it, so the error names the argument.
    #[error("{file}: --set `{arg}`: key `{key}`: {message}")]
    Override {
        /// The scene file.
        file: PathBuf,
        /// The override as given on the command line.
        arg: String,
        /// Its dotted key.
        key: String,
        /// The parser's or the validator's message: what is allowed.
        message: String,
    },
    /// A value out of its allowed range.
    #[error("{file}{}: key `{key}`: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// The scene file.
        file: PathBuf,
        /// Dotted key path, e.g. `plant.damping_ratio` or `case[2].control`.
        key: String,
        /// 1-based line of the key, where the file has it.
        line: Option<usize>,
        /// What is wrong and what is allowed.
        message: String,
    },
}

/// Parse and validate a scene file.
pub fn load(path: &Path) -> Result<Scene, SceneError> {
    let src = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        file: path.to_owned(),
        source,
    })?;
    parse(path, &src)
}

/// Parse and validate a scene file with `key=value` overrides (dotted keys,
/// TOML values), e.g. `timing.ticks_per_sample=100`. An error that an
/// override causes (a malformed override, an unknown key, a value of the
/// wrong type or out of range) is [`SceneError::Override`], naming the
/// argument: the scene file has no line for it.
pub fn load_with_overrides(path: &Path, overrides: &[String]) -> Result<Scene, SceneError> {
    if overrides.is_empty() {
        return load(path);
    }
    let src = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        file: path.to_owned(),
        source,
    })?;
    let text = with_overrides(path, &src, overrides)?;
    parse(path, &text).map_err(|e| match e {
        SceneError::Parse { .. } => blame(path, &src, overrides),
        SceneError::Invalid {
            file, key, message, ..
        } => match overrides.iter().find(|o| override_key(o) == key) {
            Some(arg) => SceneError::Override {
                file,
                arg: arg.clone(),
                key,
                message,
            },
            // Lines must point into the user's file, not into the rebuilt text.
            None => SceneError::Invalid {
                line: crate::scene::validate::locate(&src, &key),
                file,
                key,
                message,
            },
        },
        other => other,
    })
}

/// The dotted key of an override `KEY=VALUE` (the whole text without `=`).
fn override_key(o: &str) -> &str {
    o.split_once('=').map_or(o, |(k, _)| k).trim()
}

/// The scene text `src` with `overrides` applied, as TOML text.
fn with_overrides(path: &Path, src: &str, overrides: &[String]) -> Result<String, SceneError> {
    let mut doc: toml::Table = toml::from_str(src).map_err(|e| SceneError::Parse {
        file: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    for o in overrides {
        let bad = |message: String| SceneError::Override {
            file: path.to_owned(),
            arg: o.clone(),
            key: override_key(o).to_owned(),
            message,
        };
        let (key, value) = o.split_once('=').ok_or_else(|| {
            bad("an override is KEY=VALUE, e.g. timing.ticks_per_sample=100".into())
        })?;
        let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_owned()));
        let parts: Vec<&str> = key.trim().split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(bad("the key is empty or has an empty part".into()));
        }
        let (last, tables) = parts.split_last().ok_or_else(|| bad("empty key".into()))?;
        let mut t = &mut doc;
        for part in tables {
            t = t
                .entry((*part).to_owned())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .ok_or_else(|| bad(format!("`{part}` is not a table")))?;
        }
        t.insert((*last).to_owned(), value);
    }
    toml::to_string(&doc).map_err(|source| SceneError::Rebuild {
        file: path.to_owned(),
        source,
    })
}

/// The error of a scene that does not parse once `overrides` are applied:
/// the file's own error (with its line) if the file alone does not parse,
/// else the first override after which it does not, named as the argument
/// with the parser's message (its line would be one of the rebuilt text).
fn blame(path: &Path, src: &str, overrides: &[String]) -> SceneError {
    if let Err(e) = toml::from_str::<Scene>(src) {
        return SceneError::Parse {
            file: path.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        };
    }
    for n in 1..=overrides.len() {
        let text = match with_overrides(path, src, &overrides[..n]) {
            Ok(text) => text,
            Err(e) => return e,
        };
        if let Err(e) = toml::from_str::<Scene>(&text) {
            let arg = &overrides[n - 1];
            return SceneError::Override {
                file: path.to_owned(),
                arg: arg.clone(),
                key: override_key(arg).to_owned(),
                message: e.message().trim_end().to_owned(),
            };
        }
    }
    // Unreachable when the full set does not parse; kept total.
    SceneError::Override {
        file: path.to_owned(),
        arg: overrides.join(" "),
        key: String::new(),
        message: "the overrides together do not give a valid scene".into(),
    }
}

/// Parse and validate scene text; `path` names it in errors.
pub fn parse(path: &Path, src: &str) -> Result<Scene, SceneError> {
    let scene: Scene = toml::from_str(src).map_err(|e| SceneError::Parse {
        file: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    crate::scene::validate::validate(&scene).map_err(|Invalid { key, message }| {
        SceneError::Invalid {
            file: path.to_owned(),
            line: crate::scene::validate::locate(src, &key),
            key,
            message,
        }
    })?;
    Ok(scene)
}
