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
/// TOML values), e.g. `timing.ticks_per_sample=100`.
pub fn load_with_overrides(path: &Path, overrides: &[String]) -> Result<Scene, SceneError> {
    if overrides.is_empty() {
        return load(path);
    }
    let src = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        file: path.to_owned(),
        source,
    })?;
    let mut doc: toml::Table = toml::from_str(&src).map_err(|e| SceneError::Parse {
        file: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    for o in overrides {
        let bad = |message: String| SceneError::Invalid {
            file: path.to_owned(),
            key: o.clone(),
            line: None,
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
    let text = toml::to_string(&doc).map_err(|source| SceneError::Rebuild {
        file: path.to_owned(),
        source,
    })?;
    // Lines must point into the user's file, not into the rebuilt text.
    parse(path, &text).map_err(|e| match e {
        SceneError::Invalid {
            file, key, message, ..
        } => SceneError::Invalid {
            line: crate::scene::validate::locate(&src, &key),
            file,
            key,
            message,
        },
        other => other,
    })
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
