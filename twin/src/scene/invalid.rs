//! [`Invalid`]: the first out-of-range value of a scene, and the small range
//! checks that produce it (shared by `validate` and the `[stage]` checks).

/// The first invalid value of a scene: its dotted key and what is allowed.
/// `SceneError::Invalid` adds the file and the key's line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("key `{key}`: {message}")]
pub struct Invalid {
    /// Dotted key path, e.g. `plant.damping_ratio` or `case[2].control`.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl Invalid {
    /// The error on `key`.
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// `Ok` if `ok`, else the error on `key` (the message is built only then).
pub(crate) fn check(ok: bool, key: &str, message: impl FnOnce() -> String) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(key, message()))
    }
}

/// `v` is finite and > 0.
pub(crate) fn positive(v: f64, key: &str) -> Result<(), Invalid> {
    check(v.is_finite() && v > 0.0, key, || {
        format!("must be a finite number > 0 (got {v})")
    })
}

/// `v` is finite and >= 0.
pub(crate) fn non_negative(v: f64, key: &str) -> Result<(), Invalid> {
    check(v.is_finite() && v >= 0.0, key, || {
        format!("must be a finite number >= 0 (got {v})")
    })
}

/// `v` is in [0, 1).
pub(crate) fn fraction(v: f64, key: &str) -> Result<(), Invalid> {
    check(v.is_finite() && (0.0..1.0).contains(&v), key, || {
        format!("must be in [0, 1) (got {v})")
    })
}
