//! A whole scene: its cases reduced to the rows of Table I, then its
//! six-axis study and its `[coupling]` sweep when it has them.

use crate::model::derived::Derived;
use crate::scene::Scene;
use crate::study::coupling::sweep;
use crate::study::error::StudyError;
use crate::study::runner::{RunOptions, SceneResult, run_cases};

/// Run a whole scene.
pub fn run_scene(s: &Scene, opts: &RunOptions) -> Result<SceneResult, StudyError> {
    let d = Derived::new(s)?;
    run_scene_with(s, &d, opts)
}

/// Run a whole scene with its constants already derived (`d` from
/// [`Derived::new`] of `s`: a stage is identified once), then its six-axis
/// study and its `[coupling]` sweep if any.
pub fn run_scene_with(
    s: &Scene,
    d: &Derived,
    opts: &RunOptions,
) -> Result<SceneResult, StudyError> {
    let mut result = run_cases(s, d, opts)?;
    if let (true, Some(m)) = (s.six_axis.enabled, &d.stage) {
        let seeds = opts.seeds.unwrap_or(s.seeds).max(1);
        result.summary.six_axis = Some(crate::study::sixaxis::run(s, m, seeds, opts.threads)?);
    }
    if let (Some(c), Some(st)) = (&s.coupling, &s.stage) {
        result.summary.coupling = sweep(s, st, c, opts)?;
    }
    Ok(result)
}
