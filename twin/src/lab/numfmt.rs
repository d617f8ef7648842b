//! Fast number parsing for the streamed lab files, exactly what `str::parse`
//! reads (the fast number *formatting* of the outputs is shared with `twin
//! run`'s trace: [`crate::io::trace`]). The test `numfmt_equals_display`
//! checks both against the standard library.

/// Parse an unsigned integer exactly as `str::parse::<u64>` does (an
/// optional `+`, then one or more ASCII digits, no overflow).
pub fn parse_u64(s: &[u8]) -> Option<u64> {
    let s = match s.split_first() {
        Some((b'+', rest)) => rest,
        _ => s,
    };
    if s.is_empty() {
        return None;
    }
    let mut v: u64 = 0;
    for &c in s {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(u64::from(d))?;
    }
    Some(v)
}

/// Parse a float exactly as `str::parse::<f64>` does (same grammar, same
/// correctly rounded result: this is `str::parse` on the field).
pub fn parse_f64(s: &[u8]) -> Option<f64> {
    std::str::from_utf8(s).ok()?.parse().ok()
}
