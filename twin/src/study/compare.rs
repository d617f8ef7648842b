//! A scene's per-seed metrics against a baseline's (`twin check`,
//! docs/regression.md): one one-sided test per (row, metric) of "the error
//! grew", on the logarithms of the per-seed errors, with Holm's control of
//! the family-wise false-alarm rate over all of them.
//!
//! * Same seeds (the baseline's `base_seed` and seed count): the paired t
//!   test of the per-seed log ratios `ln|now_i| − ln|base_i|`. Unchanged code
//!   gives identical values, hence differences of exactly zero and p = 1.
//! * Otherwise: Welch's two-sample t test of `ln|x|`.
//!
//! Every metric is an error (smaller is better); the null hypothesis is "the
//! geometric mean of the error grew by at most the factor `margin`".

use serde::{Deserialize, Serialize};
use twin_estimation::hypothesis::{TTest, holm, paired_t, welch_t};

use crate::study::seeds::{SceneSeeds, SeedSet, Series};

/// What `twin baseline` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    /// Format tag, [`Baseline::FORMAT`].
    pub format: String,
    /// The twin's version (`CARGO_PKG_VERSION`).
    pub twin_version: String,
    /// The git commit the twin was built from, when the build was given one
    /// (`TWIN_GIT_COMMIT` at build time).
    pub git_commit: Option<String>,
    /// The scene file as given on the command line.
    pub scene_file: String,
    /// FNV-1a 64 of the scene file's bytes, hex.
    pub scene_fnv1a64: String,
    /// The `--set` overrides the baseline was made with.
    pub overrides: Vec<String>,
    /// The engine that ran the seeds when not `twin run`'s (`cpu`: the
    /// batched engine, [`crate::study::sweep::batched::scene_seeds`]);
    /// absent for `twin run`'s. Values of different engines are draws of the
    /// same model but not the same numbers, so `twin check` compares a
    /// baseline only with a run on its own engine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<String>,
    /// The per-seed metrics.
    pub seeds: SceneSeeds,
}

impl Baseline {
    /// The format tag of this layout.
    pub const FORMAT: &'static str = "twin-baseline/1";
}

/// FNV-1a 64 of `bytes`, as 16 hex digits.
pub fn fnv1a64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The design of one comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Design {
    /// Same seeds: paired t test of per-seed log ratios.
    Paired,
    /// Different seeds: Welch's t test of log errors.
    Welch,
}

/// The verdict of one comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// No significant growth.
    Pass,
    /// Significant growth after Holm's correction.
    Regression,
    /// `two_sided`: a significant fall after Holm's correction (the
    /// baseline no longer describes the code: fails, to be regenerated).
    Changed,
    /// The baseline had values (≥ 2) and the run has fewer than 2: fails.
    Missing,
    /// The baseline has fewer than 2 values: not tested.
    Skipped,
}

/// One row of the comparison table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Row key (see [`crate::study::summary::Summary::seeds`]).
    pub row: String,
    /// Metric.
    pub metric: String,
    /// Seed set.
    pub set: SeedSet,
    /// Test design.
    pub design: Design,
    /// Usable values (finite, non-zero) in the baseline.
    pub n_baseline: usize,
    /// Usable values in the run.
    pub n_now: usize,
    /// Geometric mean of `|x|` in the baseline.
    pub baseline: f64,
    /// Geometric mean of `|x|` in the run.
    pub now: f64,
    /// `exp(shift)`: the paired mean ratio or the ratio of geometric means.
    pub ratio: f64,
    /// The t statistic (NaN where not tested).
    pub t: f64,
    /// Degrees of freedom.
    pub df: f64,
    /// One-sided p value (NaN where not tested).
    pub p: f64,
    /// The verdict.
    pub verdict: Verdict,
    /// Why a comparison was skipped (empty otherwise).
    #[serde(skip_serializing_if = "String::is_empty")]
    pub note: String,
}

/// The options of a comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompareOptions {
    /// Family-wise false-alarm rate over all tested (row, metric) pairs.
    pub alpha: f64,
    /// The growth factor of the geometric mean tolerated (≥ 1).
    pub margin: f64,
    /// Test "changed" (either direction; `margin` then applies both ways)
    /// instead of "grew".
    pub two_sided: bool,
}

/// A whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The design (every comparison shares it).
    pub design: Design,
    /// Family-wise false-alarm rate.
    pub alpha: f64,
    /// Tolerated growth factor.
    pub margin: f64,
    /// Whether falls fail too.
    pub two_sided: bool,
    /// Comparisons tested (the Holm family size).
    pub tested: usize,
    /// Regressions and missing metrics.
    pub failures: usize,
    /// Baseline rows absent from the run (each counts as a failure).
    pub missing_rows: Vec<String>,
    /// Rows of the run absent from the baseline (not tested).
    pub new_rows: Vec<String>,
    /// Every comparison, in the baseline's order.
    pub rows: Vec<Comparison>,
}

impl Report {
    /// Whether the run failed the check.
    pub fn failed(&self) -> bool {
        self.failures > 0 || !self.missing_rows.is_empty()
    }
}

/// Log ratios smaller than this are a number read back, not a change.
const SAME_NUMBER: f64 = 1e-12;

/// `ln|x|` of the usable values (finite, non-zero), with their seed positions.
fn logs(s: &Series) -> Vec<(usize, f64)> {
    s.values
        .iter()
        .enumerate()
        .filter_map(|(i, v)| {
            v.filter(|x| x.is_finite() && *x != 0.0)
                .map(|x| (i, x.abs().ln()))
        })
        .collect()
}

fn gmean(v: &[(usize, f64)]) -> f64 {
    (v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64).exp()
}

/// Whether `base` and `now` were run on the same seeds.
pub fn same_seeds(base: &SceneSeeds, now: &SceneSeeds) -> bool {
    base.base_seed == now.base_seed && base.seeds == now.seeds
}

/// The untested comparison of `b` and `n` (verdict filled in later).
fn test_one(b: &Series, n: &Series, paired: bool, margin: f64) -> (Comparison, Option<TTest>) {
    let (lb, ln) = (logs(b), logs(n));
    let paired = paired && (b.set != SeedSet::Fits || b.values.len() == n.values.len());
    let test = if lb.len() < 2 || ln.len() < 2 {
        None
    } else if paired {
        // serde_json's float parsing may be 1 ulp off the written value:
        // a log ratio below 1e-12 is the same number read back.
        let d: Vec<f64> = lb
            .iter()
            .filter_map(|(i, x)| ln.iter().find(|(j, _)| j == i).map(|(_, y)| y - x))
            .map(|d| if d.abs() < SAME_NUMBER { 0.0 } else { d })
            .collect();
        paired_t(&d, margin.ln()).ok()
    } else {
        welch_t(
            &lb.iter().map(|x| x.1).collect::<Vec<_>>(),
            &ln.iter().map(|x| x.1).collect::<Vec<_>>(),
            margin.ln(),
        )
        .ok()
    };
    // Held-out values are draws of one distribution only at one pair of
    // phases: other seeds may choose other phases.
    let other_phases = !paired && b.phases != n.phases;
    let (verdict, note) = match (lb.len() >= 2, test.is_some()) {
        (false, _) => (Verdict::Skipped, "fewer than 2 baseline values".to_owned()),
        (true, _) if other_phases && ln.len() >= 2 => (
            Verdict::Skipped,
            format!("held-out phases differ: {:?} vs {:?}", b.phases, n.phases),
        ),
        (true, false) => (Verdict::Missing, String::new()),
        (true, true) => (Verdict::Pass, String::new()),
    };
    let c = Comparison {
        row: String::new(),
        metric: b.metric.clone(),
        set: b.set,
        design: if paired {
            Design::Paired
        } else {
            Design::Welch
        },
        n_baseline: lb.len(),
        n_now: ln.len(),
        baseline: if lb.is_empty() { f64::NAN } else { gmean(&lb) },
        now: if ln.is_empty() { f64::NAN } else { gmean(&ln) },
        ratio: test.map_or(f64::NAN, |t| (t.shift + margin.ln()).exp()),
        t: test.map_or(f64::NAN, |t| t.t),
        df: test.map_or(f64::NAN, |t| t.df),
        p: test.map_or(f64::NAN, |t| t.p),
        verdict,
        note,
    };
    (c, test)
}

/// The two-sided p value of a one-sided test `c` of "grew by more than
/// `margin`": a fall is tested against `1/margin` (no shift at all: 1).
fn two_sided_p(c: &Comparison, margin: f64) -> f64 {
    if c.ratio >= 1.0 {
        (2.0 * c.p).min(1.0)
    } else if c.t == 0.0 || c.df.is_nan() {
        1.0
    } else {
        // The lower tail about ln(1/margin): t' = t + 2 ln(margin)/se, and
        // se = shift/t where the shift is finite and t is not 0.
        let t_low = if margin == 1.0 {
            c.t
        } else {
            let se = (c.ratio.ln() - margin.ln()) / c.t;
            (c.ratio.ln() + margin.ln()) / se
        };
        (2.0 * (1.0 - twin_estimation::hypothesis::student_t_sf(t_low, c.df))).min(1.0)
    }
}

/// Compare the run `now` against the baseline `base`.
pub fn compare(base: &SceneSeeds, now: &SceneSeeds, opts: &CompareOptions) -> Report {
    let paired = same_seeds(base, now);
    let mut rows = Vec::new();
    let mut missing_rows = Vec::new();
    for br in &base.rows {
        let Some(nr) = now.rows.iter().find(|r| r.row == br.row) else {
            missing_rows.push(br.row.clone());
            continue;
        };
        for bs in &br.series {
            let empty = Series::new(&bs.metric, bs.set, Vec::new());
            let ns = nr
                .series
                .iter()
                .find(|s| s.metric == bs.metric)
                .unwrap_or(&empty);
            let (mut c, _) = test_one(bs, ns, paired, opts.margin);
            c.row = br.row.clone();
            rows.push(c);
        }
    }
    let tested: Vec<usize> = (0..rows.len())
        .filter(|&i| rows[i].verdict == Verdict::Pass)
        .collect();
    if opts.two_sided {
        for &i in &tested {
            rows[i].p = two_sided_p(&rows[i], opts.margin);
        }
    }
    let p: Vec<f64> = tested.iter().map(|&i| rows[i].p).collect();
    for (k, reject) in holm(&p, opts.alpha).into_iter().enumerate() {
        if reject {
            let c = &mut rows[tested[k]];
            c.verdict = if c.ratio >= 1.0 {
                Verdict::Regression
            } else {
                Verdict::Changed
            };
        }
    }
    let new_rows = now
        .rows
        .iter()
        .filter(|r| !base.rows.iter().any(|b| b.row == r.row))
        .map(|r| r.row.clone())
        .collect();
    Report {
        design: if paired {
            Design::Paired
        } else {
            Design::Welch
        },
        alpha: opts.alpha,
        margin: opts.margin,
        two_sided: opts.two_sided,
        tested: tested.len(),
        failures: rows
            .iter()
            .filter(|c| {
                matches!(
                    c.verdict,
                    Verdict::Regression | Verdict::Changed | Verdict::Missing
                )
            })
            .count(),
        missing_rows,
        new_rows,
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::seeds::RowSeeds;

    fn scene(base_seed: u64, best: &[f64], held: &[f64]) -> SceneSeeds {
        let some = |v: &[f64]| v.iter().map(|x| Some(*x)).collect();
        SceneSeeds {
            format: SceneSeeds::FORMAT.to_owned(),
            scene: "t".to_owned(),
            base_seed,
            seeds: best.len() as u32,
            rows: vec![RowSeeds {
                row: "rows/1/none/filter".to_owned(),
                series: vec![
                    Series::new("best_ppm", SeedSet::Main, some(best)),
                    Series::new("heldout_best_ppm", SeedSet::Heldout, some(held)),
                ],
            }],
        }
    }

    const OPTS: CompareOptions = CompareOptions {
        alpha: 1e-3,
        margin: 1.0,
        two_sided: false,
    };

    #[test]
    fn two_sided_flags_a_fall_too() {
        let a = scene(1, &[10.5, 21.0, 31.4, 42.0], &[5.0, 6.0, 7.0, 8.0]);
        let b = scene(1, &[10.0, 20.0, 30.0, 40.0], &[5.0, 6.0, 7.0, 8.0]);
        assert!(!compare(&a, &b, &OPTS).failed());
        let two = CompareOptions {
            two_sided: true,
            ..OPTS
        };
        let r = compare(&a, &b, &two);
        assert_eq!(r.rows[0].verdict, Verdict::Changed);
        assert_eq!(r.rows[1].verdict, Verdict::Pass);
        assert!(r.failed());
        assert!(!compare(&a, &a, &two).failed());
    }

    #[test]
    fn identical_runs_pass_with_zero_differences() {
        let a = scene(1, &[10.0, 20.0, 30.0], &[5.0, 6.0, 7.0]);
        let r = compare(&a, &a, &OPTS);
        assert_eq!((r.design, r.tested, r.failures), (Design::Paired, 2, 0));
        assert!(r.rows.iter().all(|c| c.p == 1.0 && c.ratio == 1.0));
    }

    #[test]
    fn a_uniform_growth_on_the_same_seeds_is_a_regression() {
        let a = scene(1, &[10.0, 20.0, 30.0, 40.0], &[5.0, 6.0, 7.0, 8.0]);
        let b = scene(1, &[10.5, 21.0, 31.4, 42.0], &[5.0, 6.0, 7.0, 8.0]);
        let r = compare(&a, &b, &OPTS);
        assert_eq!(r.rows[0].verdict, Verdict::Regression);
        assert_eq!(r.rows[1].verdict, Verdict::Pass);
        assert!(r.failed());
        // An improvement never fails.
        assert!(!compare(&b, &a, &OPTS).failed());
    }

    #[test]
    fn other_seeds_use_welch_and_holm() {
        let a = scene(
            1,
            &[10.0, 12.0, 9.0, 11.0, 10.5],
            &[1.0, 1.1, 0.9, 1.0, 1.05],
        );
        let b = scene(
            2,
            &[30.0, 36.0, 27.0, 33.0, 31.5],
            &[1.0, 1.1, 0.9, 1.0, 1.05],
        );
        let r = compare(&a, &b, &OPTS);
        assert_eq!(r.design, Design::Welch);
        assert_eq!(r.rows[0].verdict, Verdict::Regression);
        assert!((r.rows[0].ratio - 3.0).abs() < 1e-12);
        assert_eq!(r.rows[1].verdict, Verdict::Pass);
        // With the tolerated growth above 3× it passes.
        let loose = CompareOptions {
            margin: 3.5,
            ..OPTS
        };
        assert!(!compare(&a, &b, &loose).failed());
    }

    #[test]
    fn a_vanished_row_or_metric_fails() {
        let a = scene(1, &[10.0, 20.0, 30.0], &[5.0, 6.0, 7.0]);
        let mut b = a.clone();
        b.rows[0].series[1].values = vec![None, None, Some(3.0)];
        let r = compare(&a, &b, &OPTS);
        assert_eq!(r.rows[1].verdict, Verdict::Missing);
        b.rows[0].row = "rows/2/none/filter".to_owned();
        let r = compare(&a, &b, &OPTS);
        assert_eq!(r.missing_rows, vec!["rows/1/none/filter".to_owned()]);
        assert_eq!(r.new_rows, vec!["rows/2/none/filter".to_owned()]);
        assert!(r.failed());
    }

    #[test]
    fn heldout_values_at_other_phases_are_not_compared() {
        let mut a = scene(1, &[10.0, 12.0, 9.0], &[1.0, 1.1, 0.9]);
        let mut b = scene(2, &[10.0, 12.0, 9.0], &[9.0, 9.9, 8.1]);
        a.rows[0].series[1].phases = vec!["sample 1".to_owned(), "sample 5".to_owned()];
        b.rows[0].series[1].phases = vec!["sample 2".to_owned(), "sample 5".to_owned()];
        let r = compare(&a, &b, &OPTS);
        assert_eq!(r.rows[1].verdict, Verdict::Skipped);
        b.rows[0].series[1]
            .phases
            .clone_from(&a.rows[0].series[1].phases);
        assert_eq!(compare(&a, &b, &OPTS).rows[1].verdict, Verdict::Regression);
    }

    #[test]
    fn a_number_read_back_one_ulp_off_is_no_change() {
        let a = scene(1, &[10.0, 20.0, 30.0], &[5.0, 6.0, 7.0]);
        let mut b = a.clone();
        b.rows[0].series[0].values[1] = Some(f64::from_bits(20.0_f64.to_bits() + 1));
        assert_eq!(compare(&a, &b, &OPTS).rows[0].p, 1.0);
    }

    #[test]
    fn fnv1a64_known_values() {
        // The FNV test vectors (Fowler/Noll/Vo): "" and "a".
        assert_eq!(fnv1a64(b""), "cbf29ce484222325");
        assert_eq!(fnv1a64(b"a"), "af63dc4c8601ec8c");
    }
}
