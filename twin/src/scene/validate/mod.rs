//! Range checks of a parsed scene, and locating a key's line in the source.

use std::collections::BTreeSet;

use crate::scene::six_axis::SixAxisDrive;
use crate::scene::{ControlKind, PlantKind, Scene, UpdateModel};

/// `(dotted key, message)` of the first invalid value.
pub type Invalid = (String, String);

fn check(ok: bool, key: &str, message: impl FnOnce() -> String) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err((key.to_owned(), message()))
    }
}

fn positive(v: f64, key: &str) -> Result<(), Invalid> {
    check(v.is_finite() && v > 0.0, key, || {
        format!("must be a finite number > 0 (got {v})")
    })
}

fn non_negative(v: f64, key: &str) -> Result<(), Invalid> {
    check(v.is_finite() && v >= 0.0, key, || {
        format!("must be a finite number >= 0 (got {v})")
    })
}

fn fraction(v: f64, key: &str) -> Result<(), Invalid> {
    check(v.is_finite() && (0.0..1.0).contains(&v), key, || {
        format!("must be in [0, 1) (got {v})")
    })
}

/// Check every value of a scene against its allowed range.
pub fn validate(s: &Scene) -> Result<(), Invalid> {
    check(!s.name.trim().is_empty(), "name", || {
        "must not be empty".into()
    })?;
    check(s.seeds >= 1, "seeds", || "must be >= 1".into())?;
    positive(s.record.motion_scale, "record.motion_scale")?;
    let t = &s.timing;
    positive(t.sample_period_s, "timing.sample_period_s")?;
    check(
        (1..=100_000).contains(&t.ticks_per_sample),
        "timing.ticks_per_sample",
        || {
            format!(
                "must be an integer in 1..=100000 (got {})",
                t.ticks_per_sample
            )
        },
    )?;
    let p = &s.plant;
    positive(p.natural_freq_hz, "plant.natural_freq_hz")?;
    check(
        p.damping_ratio.is_finite() && p.damping_ratio > 0.0 && p.damping_ratio < 1.0,
        "plant.damping_ratio",
        || {
            format!(
                "must be in (0, 1): the axis is underdamped (got {})",
                p.damping_ratio
            )
        },
    )?;
    check(
        p.gain_rad_per_v.is_finite() && p.gain_rad_per_v != 0.0,
        "plant.gain_rad_per_v",
        || format!("must be finite and non-zero (got {})", p.gain_rad_per_v),
    )?;
    fraction(p.hysteresis_fraction, "plant.hysteresis_fraction")?;
    let nyquist_hz = 0.5 / t.sample_period_s;
    check(
        p.natural_freq_hz < nyquist_hz,
        "plant.natural_freq_hz",
        || {
            format!(
                "must be below the slow Nyquist frequency {nyquist_hz} Hz (got {})",
                p.natural_freq_hz
            )
        },
    )?;
    let r = &s.reference;
    check(r.min_rad.is_finite(), "reference.min_rad", || {
        "must be finite".into()
    })?;
    check(
        r.max_rad.is_finite() && r.max_rad > r.min_rad,
        "reference.max_rad",
        || {
            format!(
                "must be finite and > reference.min_rad = {} (got {})",
                r.min_rad, r.max_rad
            )
        },
    )?;
    check(
        (r.max_rad - r.min_rad).is_finite(),
        "reference.max_rad",
        || "the range max_rad - min_rad must be finite".into(),
    )?;
    check(
        (4..=100_000).contains(&r.samples_per_cycle),
        "reference.samples_per_cycle",
        || {
            format!(
                "must be an integer in 4..=100000 (got {})",
                r.samples_per_cycle
            )
        },
    )?;
    let d = &s.disturbance;
    fraction(d.random_fraction, "disturbance.random_fraction")?;
    fraction(d.periodic_fraction, "disturbance.periodic_fraction")?;
    check(
        d.periodic_tones >= 1 || d.periodic_fraction == 0.0,
        "disturbance.periodic_tones",
        || "must be >= 1 when disturbance.periodic_fraction > 0".into(),
    )?;
    let [lo, hi] = d.periodic_band_hz;
    check(
        lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo,
        "disturbance.periodic_band_hz",
        || format!("must be [low, high] with 0 < low < high (got [{lo}, {hi}])"),
    )?;
    non_negative(s.analog.noise_fraction, "analog.noise_fraction")?;
    check(
        s.analog.noise_fraction > 0.0,
        "analog.noise_fraction",
        || "must be > 0: the Kalman filter needs R > 0".into(),
    )?;
    let th = &s.thresholds;
    let mut seen = BTreeSet::new();
    for (i, &y0) in th.levels_rad.iter().enumerate() {
        check(
            y0.is_finite() && y0 > r.min_rad && y0 < r.max_rad,
            "thresholds.levels_rad",
            || {
                format!(
                    "level {i} = {y0} rad is outside the motion range ({}, {}) rad of the reference: it would never be crossed",
                    r.min_rad, r.max_rad
                )
            },
        )?;
        check(seen.insert(y0.to_bits()), "thresholds.levels_rad", || {
            format!("level {y0} rad is repeated")
        })?;
    }
    check(
        !th.updates.is_empty() || th.levels_rad.is_empty(),
        "thresholds.updates",
        || "must list at least one of \"perfect\", \"timing_aware\" when levels are given".into(),
    )?;
    let mut seen_updates = BTreeSet::new();
    for u in &th.updates {
        check(*u != UpdateModel::None, "thresholds.updates", || {
            "\"none\" is not a threshold update: list \"perfect\" and/or \"timing_aware\" (the run without thresholds is always included)".into()
        })?;
        check(seen_updates.insert(*u), "thresholds.updates", || {
            format!("update {u:?} is repeated")
        })?;
    }
    let c = &th.capacitive;
    positive(c.readout_snr, "thresholds.capacitive.readout_snr")?;
    check(
        c.late_horizon_periods >= 1,
        "thresholds.capacitive.late_horizon_periods",
        || "must be >= 1".into(),
    )?;
    check(
        c.sector_count >= 1,
        "thresholds.capacitive.sector_count",
        || "must be >= 1".into(),
    )?;
    positive(c.sector_width_rad, "thresholds.capacitive.sector_width_rad")?;
    positive(c.inner_radius_m, "thresholds.capacitive.inner_radius_m")?;
    check(
        c.outer_radius_m.is_finite() && c.outer_radius_m > c.inner_radius_m,
        "thresholds.capacitive.outer_radius_m",
        || {
            format!(
                "must be finite and > inner_radius_m = {} (got {})",
                c.inner_radius_m, c.outer_radius_m
            )
        },
    )?;
    positive(c.gap_m, "thresholds.capacitive.gap_m")?;
    let g = &s.gyro;
    check(
        g.scale_v_per_rad_s.is_finite() && g.scale_v_per_rad_s != 0.0,
        "gyro.scale_v_per_rad_s",
        || "must be finite and non-zero".into(),
    )?;
    check(g.bias_v.is_finite(), "gyro.bias_v", || {
        "must be finite".into()
    })?;
    non_negative(
        g.noise_density_v_per_sqrt_hz,
        "gyro.noise_density_v_per_sqrt_hz",
    )?;
    check(
        g.bandwidth_hz > 0.0 && !g.bandwidth_hz.is_nan(),
        "gyro.bandwidth_hz",
        || {
            format!(
                "must be > 0, or inf for no low-pass (ideal anti-aliasing at Nyquist) (got {})",
                g.bandwidth_hz
            )
        },
    )?;
    positive(g.sample_rate_hz, "gyro.sample_rate_hz")?;
    check(
        g.clock_ppm.is_finite() && g.clock_ppm.abs() < 1e5,
        "gyro.clock_ppm",
        || "must be finite with |ppm| < 100000".into(),
    )?;
    for (i, row) in g.cross_axis.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            check(
                v.is_finite() && v.abs() < 0.5 && (i != j || v == 0.0),
                "gyro.cross_axis",
                || {
                    format!(
                        "entry [{i}][{j}] = {v}: must be finite with |S| < 0.5, and 0 on the diagonal (the scale is gyro.scale_v_per_rad_s)"
                    )
                },
            )?;
        }
    }
    check(
        g.misalignment_rad
            .iter()
            .all(|m| m.is_finite() && m.abs() < 0.5),
        "gyro.misalignment_rad",
        || {
            format!(
                "must be finite with |m| < 0.5 rad (got {:?})",
                g.misalignment_rad
            )
        },
    )?;
    let f = &s.filter;
    positive(f.input_noise_fraction, "filter.input_noise_fraction")?;
    positive(
        f.initial_angle_std_fraction,
        "filter.initial_angle_std_fraction",
    )?;
    positive(
        f.initial_rate_std_fraction,
        "filter.initial_rate_std_fraction",
    )?;
    for (key, v) in [
        (
            "filter.model_freq_error_fraction",
            f.model_freq_error_fraction,
        ),
        (
            "filter.model_damping_error_fraction",
            f.model_damping_error_fraction,
        ),
        (
            "filter.model_gain_error_fraction",
            f.model_gain_error_fraction,
        ),
    ] {
        check(v.is_finite() && v > -0.5 && v < 0.5, key, || {
            format!("must be in (-0.5, 0.5) (got {v})")
        })?;
    }
    if let Some(fc) = f.lowpass_hz {
        positive(fc, "filter.lowpass_hz")?;
    }
    positive(f.initial_gain_std, "filter.initial_gain_std")?;
    positive(
        f.initial_offset_std_fraction,
        "filter.initial_offset_std_fraction",
    )?;
    non_negative(f.gain_walk_psd_per_s, "filter.gain_walk_psd_per_s")?;
    non_negative(
        f.offset_walk_psd_rad2_per_s,
        "filter.offset_walk_psd_rad2_per_s",
    )?;
    check(
        !f.estimate_analog_gain || th.levels_rad.len() >= 2,
        "filter.estimate_analog_gain",
        || {
            format!(
                "needs at least two threshold levels in thresholds.levels_rad (got {}): one level pins the angle at one value only, so the analog gain and offset cannot be told apart",
                th.levels_rad.len()
            )
        },
    )?;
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
    check(
        ilc.gain_v_per_rad.is_some() || !ilc.search_fine.is_empty(),
        "control.ilc.search_fine",
        || "must not be empty when control.ilc.gain_v_per_rad is not set".into(),
    )?;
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
    fraction(m.min_separation_fraction, "metrics.min_separation_fraction")?;
    if let Some(st) = &s.stage {
        crate::scene::stage::check_section(st)?;
        if st.plant == PlantKind::Rapier {
            let tick_s = t.tick_s();
            check(
                crate::scene::stage::steps_per_tick(tick_s, st.rapier.step_s).is_some(),
                "stage.rapier.step_s",
                || {
                    format!(
                        "with plant = \"rapier\" the fast-clock tick T_t = timing.sample_period_s / timing.ticks_per_sample = {tick_s:e} s must be a whole number of rapier steps (got step_s = {:e} s): e.g. sample_period_s = 1e-4 with ticks_per_sample = 10 and step_s = 1e-5",
                        st.rapier.step_s
                    )
                },
            )?;
        }
    }
    if let Some(c) = &s.coupling {
        check(s.stage.is_some(), "coupling", || {
            "needs a [stage] table".into()
        })?;
        check(
            s.stage
                .as_ref()
                .is_some_and(|st| st.plant != PlantKind::Modal),
            "coupling",
            || {
                "needs stage.plant = \"linearised\" or \"rapier\" (the modal plant has no other axes)".into()
            },
        )?;
        check(
            !c.values.is_empty() && c.values.len() <= 64,
            "coupling.values",
            || "must list 1..=64 values".into(),
        )?;
        for (i, &v) in c.values.iter().enumerate() {
            check(v.is_finite(), "coupling.values", || {
                format!("value {i} = {v} must be finite")
            })?;
            if let Some(st) = &s.stage {
                let variant = crate::scene::stage::with_knob(st, c.knob, v);
                crate::scene::stage::check_section(&variant).map_err(|(_, m)| {
                    (
                        "coupling.values".to_owned(),
                        format!("value {i} = {v}: {m}"),
                    )
                })?;
            }
        }
    }
    check(!s.cases.is_empty(), "case", || {
        "at least one [[case]] is required".into()
    })?;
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
    check_six_axis(s)?;
    Ok(())
}

/// The 1-based line of a dotted key such as `plant.damping_ratio` or
/// `case[2].control` in TOML source, if the file spells it out.
pub fn locate(src: &str, key: &str) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(src).ok()?;
    let mut table = root.get_ref();
    let mut span = None;
    let parts: Vec<&str> = key.split('.').collect();
    for (n, part) in parts.iter().enumerate() {
        let (name, index) = match part.split_once('[') {
            Some((name, rest)) => (name, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (*part, None),
        };
        let value = table.get(name)?;
        span = Some(value.span());
        let mut v = value.get_ref();
        if let (Some(i), DeValue::Array(items)) = (index, v) {
            let item = items.get(i)?;
            span = Some(item.span());
            v = item.get_ref();
        }
        match v {
            DeValue::Table(t) => table = t,
            _ if n + 1 == parts.len() => {}
            _ => return None,
        }
    }
    let start = span?.start;
    Some(src.get(..start)?.matches('\n').count() + 1)
}

/// Checks `[six_axis]`: `(dotted key, message)` of the first bad value.
fn check_six_axis(s: &Scene) -> Result<(), Invalid> {
    let x = &s.six_axis;
    let bad = |key: &str, message: String| Err((format!("six_axis.{key}"), message));
    // The values are checked whether or not the study is enabled.
    if x.enabled
        && !s
            .stage
            .as_ref()
            .is_some_and(|st| st.plant != PlantKind::Modal)
    {
        return bad(
            "enabled",
            "needs a [stage] table with plant = \"linearised\" or \"rapier\"".into(),
        );
    }
    if x.enabled && s.coupling.is_some() {
        return bad(
            "enabled",
            "cannot be combined with [coupling]: set the stage's asymmetry in [stage]".into(),
        );
    }
    if (x.enabled && x.drive.is_empty()) || x.drive.len() > 4 {
        return bad(
            "drive",
            format!(
                "must list 1..=4 [[six_axis.drive]] tables (four leg voltages: at most four patterns; got {})",
                x.drive.len()
            ),
        );
    }
    let mut seen = Vec::new();
    for (i, d) in x.drive.iter().enumerate() {
        if seen.contains(&d.axis) {
            return bad(
                &format!("drive[{i}].axis"),
                format!("axis {:?} is driven twice", d.axis),
            );
        }
        seen.push(d.axis);
        if !(d.amplitude_rad.is_finite() && d.amplitude_rad > 0.0 && d.amplitude_rad < 0.1) {
            return bad(
                &format!("drive[{i}].amplitude_rad"),
                format!("must be in (0, 0.1) rad (got {})", d.amplitude_rad),
            );
        }
        if let Some(n) = d.samples_per_cycle
            && !(4..=100_000).contains(&n)
        {
            return bad(
                &format!("drive[{i}].samples_per_cycle"),
                format!("must be an integer in 4..=100000 (got {n})"),
            );
        }
        for (key, g) in [
            ("kp_v_per_rad", d.kp_v_per_rad),
            ("kd_v_s_per_rad", d.kd_v_s_per_rad),
        ] {
            if let Some(g) = g
                && !(g.is_finite() && g >= 0.0)
            {
                return bad(
                    &format!("drive[{i}].{key}"),
                    format!("must be finite and >= 0 (got {g})"),
                );
            }
        }
    }
    match x.control {
        Some(ControlKind::Ilc) => {
            return bad(
                "control",
                "\"ilc\" is not implemented for the six-axis study; allowed: \"none\", \"pd\""
                    .into(),
            );
        }
        Some(ControlKind::Pd) if x.enabled && s.gyro.enabled => {
            return bad(
                "control",
                "\"pd\" cannot be combined with [gyro] enabled (the calibration needs one recording shared by every update model; closed loop gives one per model)".into(),
            );
        }
        _ => {}
    }
    // The gyro calibration regresses on the driven rotation rates: at one
    // frequency (and the same feedforward phase) they are collinear.
    if x.enabled && s.gyro.enabled {
        let ns = |d: &SixAxisDrive| d.samples_per_cycle.unwrap_or(s.reference.samples_per_cycle);
        let rot: Vec<(usize, &SixAxisDrive)> = x
            .drive
            .iter()
            .enumerate()
            .filter(|(_, d)| d.axis.index() >= 3)
            .collect();
        for (k, (i, d)) in rot.iter().enumerate() {
            if let Some((i0, _)) = rot[..k].iter().find(|(_, e)| ns(e) == ns(d)) {
                return bad(
                    &format!("drive[{i}].samples_per_cycle"),
                    format!(
                        "with [gyro] enabled the driven rotation axes need distinct frequencies (drive[{i0}] also has {} samples per cycle): at one frequency their rates are collinear and the cross-axis terms cannot be separated",
                        ns(d)
                    ),
                );
            }
        }
    }
    if x.threshold_fractions.len() > 8 {
        return bad("threshold_fractions", "at most 8 levels".into());
    }
    for (i, f) in x.threshold_fractions.iter().enumerate() {
        if !(f.is_finite() && *f > 0.0 && *f < 1.0) {
            return bad(
                "threshold_fractions",
                format!("fraction {i} = {f} must be in (0, 1)"),
            );
        }
        if x.threshold_fractions[..i].contains(f) {
            return bad("threshold_fractions", format!("fraction {f} is repeated"));
        }
    }
    if !(x.analog_gain_error.is_finite() && x.analog_gain_error > -1.0) {
        return bad(
            "analog_gain_error",
            format!("must be finite and > -1 (got {})", x.analog_gain_error),
        );
    }
    if !(x.undriven_floor_fraction.is_finite()
        && x.undriven_floor_fraction > 0.0
        && x.undriven_floor_fraction <= 1.0)
    {
        return bad(
            "undriven_floor_fraction",
            format!("must be in (0, 1] (got {})", x.undriven_floor_fraction),
        );
    }
    Ok(())
}
