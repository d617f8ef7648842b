//! The loop and what is measured: `[control]`, `[metrics]` and the
//! `[[case]]` tables.

use std::collections::BTreeSet;

use crate::scene::invalid::{Invalid, check, fraction, positive};
use crate::scene::{ControlKind, Scene};

/// `[control.pd]` and `[control.ilc]`.
pub(super) fn check_control(s: &Scene) -> Result<(), Invalid> {
    let pd = &s.control.pd;
    check(
        pd.kp_v_per_rad.is_finite(),
        "control.pd.kp_v_per_rad",
        || "must be finite".into(),
    )?;
    check(
        pd.kd_v_s_per_rad.is_finite(),
        "control.pd.kd_v_s_per_rad",
        || "must be finite".into(),
    )?;
    let ilc = &s.control.ilc;
    if let Some(g) = ilc.gain_v_per_rad {
        positive(g, "control.ilc.gain_v_per_rad")?;
    }
    for (key, grid) in [
        ("control.ilc.search_coarse", &ilc.search_coarse),
        ("control.ilc.search_fine", &ilc.search_fine),
    ] {
        check(grid.iter().all(|g| g.is_finite() && *g > 0.0), key, || {
            "gains must be finite and > 0".into()
        })?;
    }
    if let Some(h) = ilc.learned_harmonics {
        let ns = s.reference.samples_per_cycle;
        check(
            2 * u64::from(h) <= u64::from(ns),
            "control.ilc.learned_harmonics",
            || {
                format!(
                    "must be at most reference.samples_per_cycle / 2 = {} (Nyquist; got {h})",
                    ns / 2
                )
            },
        )?;
    }
    check(
        ilc.gain_v_per_rad.is_some() || !ilc.search_fine.is_empty(),
        "control.ilc.search_fine",
        || "must not be empty when control.ilc.gain_v_per_rad is not set".into(),
    )
}

/// `[metrics]`.
pub(super) fn check_metrics(s: &Scene) -> Result<(), Invalid> {
    let m = &s.metrics;
    check(m.cycles >= 1, "metrics.cycles", || "must be >= 1".into())?;
    check(
        m.averaged_cycles >= 1 && m.averaged_cycles <= m.cycles,
        "metrics.averaged_cycles",
        || {
            format!(
                "must be in 1..=metrics.cycles = {} (got {})",
                m.cycles, m.averaged_cycles
            )
        },
    )?;
    fraction(m.min_speed_fraction, "metrics.min_speed_fraction")?;
    fraction(m.min_separation_fraction, "metrics.min_separation_fraction")
}

/// The `[[case]]` tables: at least one, ids that name folders, each once.
pub(super) fn check_cases(s: &Scene) -> Result<(), Invalid> {
    check(!s.cases.is_empty(), "case", || {
        "at least one [[case]] is required".into()
    })?;
    let ilc = &s.control.ilc;
    let mut ids = BTreeSet::new();
    for (i, c) in s.cases.iter().enumerate() {
        let key = |k: &str| format!("case[{i}].{k}");
        check(
            !c.id.is_empty()
                && c.id
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_'),
            &key("id"),
            || {
                format!(
                    "must be non-empty and use only A-Z a-z 0-9 - _ (it names a folder; got {:?})",
                    c.id
                )
            },
        )?;
        check(ids.insert(c.id.clone()), &key("id"), || {
            format!("case id {:?} is repeated", c.id)
        })?;
        check(
            c.analog_gain_error.is_finite() && c.analog_gain_error > -1.0,
            &key("analog_gain_error"),
            || format!("must be finite and > -1 (got {})", c.analog_gain_error),
        )?;
        if c.control == ControlKind::Ilc {
            check(
                ilc.gain_v_per_rad.is_some() || !ilc.search_fine.is_empty(),
                &key("control"),
                || "ILC needs control.ilc.gain_v_per_rad or a search grid".into(),
            )?;
        }
    }
    Ok(())
}
