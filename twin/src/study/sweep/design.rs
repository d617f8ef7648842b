//! The points of a design: grid, one-at-a-time axes, random, Latin
//! hypercube. Every value is kept as TOML text, the text the point's
//! `--set` override gives the scene (floats in shortest round-trip form, so
//! the value the scene reads is the value drawn, bit for bit).

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::study::sweep::error::SweepError;

/// The `[design]` table as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct DesignFile {
    pub(crate) kind: DesignKind,
    pub(crate) n: Option<u32>,
    #[serde(default)]
    pub(crate) seed: u64,
    #[serde(default)]
    pub(crate) key: Vec<KeyFile>,
}

/// One `[[design.key]]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct KeyFile {
    pub(crate) name: String,
    pub(crate) values: Option<Vec<toml::Value>>,
    pub(crate) lo: Option<f64>,
    pub(crate) hi: Option<f64>,
    #[serde(default)]
    pub(crate) log: bool,
    #[serde(default)]
    pub(crate) integer: bool,
}

/// How the points are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignKind {
    /// The cartesian product of every key's `values` (first key slowest).
    Grid,
    /// One key at a time: each key's `values` with the other keys at the
    /// scene's own values (the paper's Fig. 5 panels).
    Axes,
    /// `n` points, each key uniform in `[lo, hi]` (or log-uniform), seeded.
    Random,
    /// `n` points of a Latin hypercube over the same ranges, seeded.
    Lhs,
}

/// `(KEY, i)` of an array element key `KEY[i]`.
pub fn indexed(key: &str) -> Option<(&str, usize)> {
    let inner = key.strip_suffix(']')?;
    let (base, i) = inner.rsplit_once('[')?;
    Some((base, i.parse().ok()?))
}

/// The most points a design may have.
pub const MAX_POINTS: usize = 1_000_000;

/// One point's values, per key (`None`: the scene's own).
pub type PointValues = Vec<Option<String>>;

/// A design's keys and points.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The swept keys, in spec order.
    pub keys: Vec<String>,
    /// Per key: a log axis.
    pub log_keys: Vec<bool>,
    /// The points.
    pub points: Vec<PointValues>,
}

/// A float as TOML text: shortest round-trip form (`1.0`, `1e20`).
pub fn float_text(v: f64) -> String {
    ryu::Buffer::new().format(v).to_owned()
}

/// The keys, their log flags and the points of `d` (spec `file` for errors).
pub(crate) fn points(file: &Path, d: &DesignFile) -> Result<Design, SweepError> {
    if d.key.is_empty() {
        return Err(SweepError::spec(
            file,
            "design.key",
            "a design needs at least one [[design.key]]",
        ));
    }
    for (i, k) in d.key.iter().enumerate() {
        if k.name.trim().is_empty() || k.name.contains('=') {
            return Err(SweepError::spec(
                file,
                format!("design.key[{i}].name"),
                "a dotted scene key, e.g. timing.ticks_per_sample",
            ));
        }
        if d.key[..i].iter().any(|o| o.name == k.name) {
            return Err(SweepError::spec(
                file,
                format!("design.key[{i}].name"),
                format!("`{}` is swept twice", k.name),
            ));
        }
    }
    check_arrays(file, d)?;
    let keys = d.key.iter().map(|k| k.name.clone()).collect();
    let logs = d.key.iter().map(|k| k.log).collect();
    let pts = match d.kind {
        DesignKind::Grid | DesignKind::Axes => listed(file, d)?,
        DesignKind::Random | DesignKind::Lhs => drawn(file, d)?,
    };
    Ok(Design {
        keys,
        log_keys: logs,
        points: pts,
    })
}

/// Array element keys `KEY[i]`: each array's elements are `0..n`, and an
/// `axes` design (one key at a time) has none.
fn check_arrays(file: &Path, d: &DesignFile) -> Result<(), SweepError> {
    let mut arrays: Vec<(&str, Vec<usize>)> = Vec::new();
    for (i, k) in d.key.iter().enumerate() {
        let at = format!("design.key[{i}].name");
        if k.name.contains('[') && indexed(&k.name).is_none() {
            return Err(SweepError::spec(
                file,
                at,
                "an array element is KEY[i], e.g. thresholds.levels_rad[0]",
            ));
        }
        let Some((base, idx)) = indexed(&k.name) else {
            continue;
        };
        if d.kind == DesignKind::Axes {
            return Err(SweepError::spec(
                file,
                at,
                "an axes design varies one key at a time; array elements need a grid, random or lhs design",
            ));
        }
        if d.key.iter().any(|o| o.name == base) {
            return Err(SweepError::spec(
                file,
                at,
                format!("`{base}` is swept whole and by element"),
            ));
        }
        match arrays.iter_mut().find(|(b, _)| *b == base) {
            Some((_, v)) => v.push(idx),
            None => arrays.push((base, vec![idx])),
        }
    }
    for (base, mut idx) in arrays {
        idx.sort_unstable();
        if idx.iter().enumerate().any(|(j, i)| j != *i) {
            return Err(SweepError::spec(
                file,
                "design.key",
                format!(
                    "the elements of `{base}` must be {base}[0] .. {base}[n-1], each once (got {idx:?})"
                ),
            ));
        }
    }
    Ok(())
}

/// The listed values of every key (grid, axes), as text.
fn listed(file: &Path, d: &DesignFile) -> Result<Vec<Vec<Option<String>>>, SweepError> {
    if d.n.is_some() {
        return Err(SweepError::spec(
            file,
            "design.n",
            "only random and lhs designs take n (grid and axes list values)",
        ));
    }
    let mut lists: Vec<Vec<String>> = Vec::new();
    for (i, k) in d.key.iter().enumerate() {
        let at = |f: &str| format!("design.key[{i}].{f}");
        if k.lo.is_some() || k.hi.is_some() || k.integer {
            return Err(SweepError::spec(
                file,
                at("lo"),
                "grid and axes keys list `values`; lo, hi and integer belong to random and lhs designs",
            ));
        }
        let values = k.values.as_ref().filter(|v| !v.is_empty()).ok_or_else(|| {
            SweepError::spec(file, at("values"), "a non-empty list of the key's values")
        })?;
        let mut texts = Vec::new();
        for v in values {
            texts.push(match v {
                toml::Value::Float(x) => float_text(*x),
                toml::Value::String(s) => toml::Value::String(s.clone()).to_string(),
                other => other.to_string(),
            });
        }
        if k.log
            && values.iter().any(|v| {
                v.as_float()
                    .or(v.as_integer().map(|i| i as f64))
                    .is_none_or(|x| x <= 0.0)
            })
        {
            return Err(SweepError::spec(
                file,
                at("log"),
                "a log axis needs positive numeric values",
            ));
        }
        lists.push(texts);
    }
    let n: usize = match d.kind {
        DesignKind::Axes => lists.iter().map(Vec::len).sum(),
        _ => lists
            .iter()
            .try_fold(1usize, |a, l| a.checked_mul(l.len()))
            .unwrap_or(usize::MAX),
    };
    if n > MAX_POINTS {
        return Err(SweepError::spec(
            file,
            "design",
            format!("{n} points; at most {MAX_POINTS}"),
        ));
    }
    let mut pts = Vec::with_capacity(n);
    if d.kind == DesignKind::Axes {
        for (i, l) in lists.iter().enumerate() {
            for v in l {
                let mut p = vec![None; lists.len()];
                p[i] = Some(v.clone());
                pts.push(p);
            }
        }
    } else {
        for mut idx in 0..n {
            let mut p = vec![None; lists.len()];
            // First key slowest: the last key's index varies fastest.
            for (slot, l) in p.iter_mut().zip(&lists).rev() {
                *slot = Some(l[idx % l.len()].clone());
                idx /= l.len();
            }
            pts.push(p);
        }
    }
    Ok(pts)
}

/// A checked `[lo, hi]` range of key `i`.
fn range(file: &Path, i: usize, k: &KeyFile) -> Result<(f64, f64), SweepError> {
    let at = |f: &str| format!("design.key[{i}].{f}");
    if k.values.is_some() {
        return Err(SweepError::spec(
            file,
            at("values"),
            "random and lhs keys take lo and hi, not values",
        ));
    }
    let lo = k
        .lo
        .ok_or_else(|| SweepError::spec(file, at("lo"), "required for random and lhs designs"))?;
    let hi = k
        .hi
        .ok_or_else(|| SweepError::spec(file, at("hi"), "required for random and lhs designs"))?;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(SweepError::spec(
            file,
            at("hi"),
            format!("lo < hi, both finite (got {lo}, {hi})"),
        ));
    }
    if k.log && lo <= 0.0 {
        return Err(SweepError::spec(file, at("lo"), "a log range needs lo > 0"));
    }
    Ok((lo, hi))
}

/// The value of key `k` on `[lo, hi]` at the fraction `u` in `[0, 1)`.
fn at_fraction(k: &KeyFile, (lo, hi): (f64, f64), u: f64) -> String {
    let x = if k.log {
        (lo.ln() + u * (hi.ln() - lo.ln())).exp()
    } else {
        lo + u * (hi - lo)
    };
    if k.integer {
        format!("{}", x.round() as i64)
    } else {
        float_text(x)
    }
}

/// Seeded random or Latin-hypercube points (ChaCha8 seeded with
/// `design.seed`: the same spec gives the same points on every machine).
fn drawn(file: &Path, d: &DesignFile) -> Result<Vec<Vec<Option<String>>>, SweepError> {
    let n = d.n.ok_or_else(|| {
        SweepError::spec(
            file,
            "design.n",
            "random and lhs designs need n, the number of points",
        )
    })? as usize;
    if n == 0 || n > MAX_POINTS {
        return Err(SweepError::spec(
            file,
            "design.n",
            format!("must be in 1..={MAX_POINTS}"),
        ));
    }
    let ranges: Vec<(f64, f64)> = d
        .key
        .iter()
        .enumerate()
        .map(|(i, k)| range(file, i, k))
        .collect::<Result<_, _>>()?;
    let mut rng = ChaCha8Rng::seed_from_u64(d.seed);
    let mut cols: Vec<Vec<String>> = Vec::new();
    for (k, r) in d.key.iter().zip(&ranges) {
        let fractions: Vec<f64> = match d.kind {
            DesignKind::Lhs => {
                // One draw in each of n equal strata, strata in random order
                // (Fisher–Yates).
                let mut strata: Vec<usize> = (0..n).collect();
                for i in (1..n).rev() {
                    strata.swap(i, rng.random_range(0..=i));
                }
                strata
                    .iter()
                    .map(|&s| (s as f64 + rng.random::<f64>()) / n as f64)
                    .collect()
            }
            _ => (0..n).map(|_| rng.random::<f64>()).collect(),
        };
        cols.push(fractions.iter().map(|&u| at_fraction(k, *r, u)).collect());
    }
    Ok((0..n)
        .map(|p| cols.iter().map(|c| Some(c[p].clone())).collect())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(
        name: &str,
        values: Option<Vec<toml::Value>>,
        lo: Option<f64>,
        hi: Option<f64>,
    ) -> KeyFile {
        KeyFile {
            name: name.into(),
            values,
            lo,
            hi,
            log: false,
            integer: false,
        }
    }

    fn design(kind: DesignKind, n: Option<u32>, key: Vec<KeyFile>) -> DesignFile {
        DesignFile {
            kind,
            n,
            seed: 3,
            key,
        }
    }

    /// A grid is the cartesian product, first key slowest.
    #[test]
    fn grid_is_the_cartesian_product() {
        let ints = |v: &[i64]| Some(v.iter().map(|&i| toml::Value::Integer(i)).collect());
        let d = design(
            DesignKind::Grid,
            None,
            vec![
                key("a", ints(&[1, 2]), None, None),
                key("b", ints(&[7, 8, 9]), None, None),
            ],
        );
        let p = points(Path::new("s.toml"), &d).expect("valid").points;
        let got: Vec<String> = p
            .iter()
            .map(|p| p.iter().flatten().cloned().collect::<Vec<_>>().join(","))
            .collect();
        assert_eq!(got, ["1,7", "1,8", "1,9", "2,7", "2,8", "2,9"]);
    }

    /// A Latin hypercube puts exactly one point in each of the n strata of
    /// every key, and the same seed gives the same points.
    #[test]
    fn lhs_fills_every_stratum_once() {
        let d = design(
            DesignKind::Lhs,
            Some(16),
            vec![
                key("a", None, Some(0.0), Some(1.0)),
                key("b", None, Some(10.0), Some(20.0)),
            ],
        );
        let p = points(Path::new("s.toml"), &d).expect("valid").points;
        for (k, (lo, hi)) in [(0, (0.0, 1.0)), (1, (10.0, 20.0))] {
            let mut strata: Vec<usize> = p
                .iter()
                .map(|pt| {
                    let x: f64 = pt[k].as_deref().expect("set").parse().expect("a float");
                    ((x - lo) / (hi - lo) * 16.0).floor() as usize
                })
                .collect();
            strata.sort_unstable();
            assert_eq!(strata, (0..16).collect::<Vec<_>>(), "key {k}");
        }
        let again = points(Path::new("s.toml"), &d).expect("valid").points;
        assert_eq!(p, again);
    }

    /// Errors name the key: a random key without `hi`.
    #[test]
    fn a_missing_range_names_its_key() {
        let d = design(
            DesignKind::Random,
            Some(4),
            vec![key("a", None, Some(0.0), None)],
        );
        let e = points(Path::new("s.toml"), &d)
            .expect_err("invalid")
            .to_string();
        assert!(
            e.contains("s.toml") && e.contains("design.key[0].hi"),
            "{e}"
        );
    }
}
