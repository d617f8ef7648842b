//! Range checks of a parsed scene, one function per section, and locating
//! a key's line in the source.
//!
//! [`validate`] runs the section checks in a fixed order and reports the
//! first bad value only, so the order is part of the behaviour: a later
//! section may assume an earlier one holds (the threshold levels lie inside
//! the checked reference range, the plant's frequency is compared with the
//! checked sample period).

mod axis;
mod control;
mod filter;
mod sensors;
mod six_axis;
mod stage;

use crate::scene::Scene;
pub use crate::scene::invalid::Invalid;

/// Check every value of a scene against its allowed range.
///
/// # Errors
/// The key and message of the first bad value, in the order of the checks
/// below.
pub fn validate(s: &Scene) -> Result<(), Invalid> {
    axis::check_document(s)?;
    axis::check_timing(s)?;
    axis::check_plant(s)?;
    axis::check_reference(s)?;
    axis::check_disturbance(s)?;
    axis::check_analog(s)?;
    sensors::check_thresholds(s)?;
    sensors::check_gyro(s)?;
    sensors::check_calibration(s)?;
    filter::check_filter(s)?;
    control::check_control(s)?;
    control::check_metrics(s)?;
    stage::check_stage(s)?;
    stage::check_coupling(s)?;
    control::check_cases(s)?;
    six_axis::check_six_axis(s)?;
    filter::check_fault(s)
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
