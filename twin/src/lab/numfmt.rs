//! Fast number formatting and parsing for the streamed lab files, byte for
//! byte what Rust's `Display` (`{}`) writes and what `str::parse` reads, so
//! `twin estimate`'s files equal `twin run`'s where their format is shared.
//!
//! [`push_f64`] takes the shortest round-trip digits from `ryu` (the same
//! digits as `Display`'s Grisu/Dragon: both are the shortest string that
//! parses back to the same bits, the closest one if several) and lays them
//! out as `Display` does: never an exponent, `-0` for negative zero, no
//! trailing `.0` on integers, `NaN`, `inf`, `-inf`; where two shortest
//! candidates can be equally close (ryu rounds the tie to even, `Display`
//! up: only for floats with few significant mantissa bits or |v| ≥ 1e14,
//! see `may_tie`) it uses `Display` itself. The test
//! `numfmt_equals_display` compares both on millions of values.

/// Append `v` exactly as `format!("{v}")` would.
pub fn push_f64(out: &mut Vec<u8>, v: f64) {
    if !v.is_finite() {
        out.extend_from_slice(if v.is_nan() {
            b"NaN"
        } else if v > 0.0 {
            b"inf"
        } else {
            b"-inf"
        });
        return;
    }
    if may_tie(v) {
        let _ = std::io::Write::write_fmt(out, format_args!("{v}"));
        return;
    }
    let mut buf = ryu::Buffer::new();
    let s = buf.format_finite(v).as_bytes();
    let (neg, s) = match s.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, s),
    };
    // ryu's exponent, if any, is in the last 5 bytes (`e-324`).
    let tail = s.len().saturating_sub(5);
    let (mant, exp) = match s[tail..].iter().position(|&c| c == b'e').map(|i| tail + i) {
        Some(i) => {
            let (mant, exp) = (&s[..i], parse_exp(&s[i + 1..]));
            // ryu's scientific form `d[.ddd]eN` (d ≠ 0, no trailing zeros)
            // for |v| < 1e-5: `Display` writes `0.` and -N-1 zeros first.
            if exp < 0
                && let Some((&d0, rest)) = mant.split_first()
                && d0 != b'0'
                && (rest.is_empty() || rest[0] == b'.')
            {
                if neg {
                    out.push(b'-');
                }
                out.extend_from_slice(b"0.");
                out.resize(out.len() + (-exp - 1) as usize, b'0');
                out.push(d0);
                out.extend_from_slice(rest.get(1..).unwrap_or(&[]));
                return;
            }
            (mant, exp)
        }
        None => {
            // ryu's plain decimal form is `Display`'s, except that it ends
            // integers in `.0` (and so writes zero as `0.0`).
            if neg {
                out.push(b'-');
            }
            out.extend_from_slice(s.strip_suffix(b".0").unwrap_or(s));
            return;
        }
    };
    // Digits without the point; `point` = digits before the decimal point.
    let mut digits = [0u8; 32];
    let (mut n, mut point, mut seen_point) = (0usize, 0i32, false);
    for &c in mant {
        if c == b'.' {
            seen_point = true;
        } else {
            if n < digits.len() {
                digits[n] = c;
                n += 1;
            }
            if !seen_point {
                point += 1;
            }
        }
    }
    point += exp;
    // Strip leading zeros (each moves the point left) and trailing zeros.
    let mut start = 0;
    while start < n && digits[start] == b'0' {
        start += 1;
        point -= 1;
    }
    while n > start && digits[n - 1] == b'0' {
        n -= 1;
    }
    if neg {
        out.push(b'-');
    }
    let d = &digits[start..n];
    if d.is_empty() {
        out.push(b'0');
        return;
    }
    let len = d.len() as i32;
    if point <= 0 {
        out.extend_from_slice(b"0.");
        out.resize(out.len() + (-point) as usize, b'0');
        out.extend_from_slice(d);
    } else if point < len {
        let p = point as usize;
        out.extend_from_slice(&d[..p]);
        out.push(b'.');
        out.extend_from_slice(&d[p..]);
    } else {
        out.extend_from_slice(d);
        out.resize(out.len() + (point - len) as usize, b'0');
    }
}

/// Whether two shortest decimal candidates of `v` could be equally close
/// (ryu rounds such a tie to even, `Display` up), so `Display` must be used.
/// A tie needs the exact decimal value to have at most 18 significant
/// digits. Write `v = m·2^-j`, `m` odd with `b` bits: for `j > 0` the exact
/// value is `m·5^j / 10^j` with at least `log10(2^(b-1)·5^j)` digits, so no
/// tie is possible when that exceeds 18 (true of every float with a
/// mantissa of more than a few significant bits below 1e14); integers below
/// 1e14 have at most 14 digits, written exactly. Conservative: 18.5.
fn may_tie(v: f64) -> bool {
    if v.abs() >= 1e14 {
        return true;
    }
    let bits = v.to_bits();
    let exp_field = ((bits >> 52) & 0x7ff) as i64;
    if exp_field == 0 {
        // Zero (written exactly) or subnormal (j > 1000: hundreds of digits).
        return false;
    }
    let m = (bits & ((1u64 << 52) - 1)) | (1u64 << 52);
    let tz = i64::from(m.trailing_zeros());
    let (b, j) = (53 - tz, 1075 - exp_field - tz);
    j > 0 && 30_103 * (b - 1) + 69_897 * j <= 1_850_000
}

fn parse_exp(s: &[u8]) -> i32 {
    let (neg, s) = match s.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, s),
    };
    let v = s
        .iter()
        .fold(0i32, |a, &c| a * 10 + i32::from(c.wrapping_sub(b'0')));
    if neg { -v } else { v }
}

/// Append an unsigned integer as `Display` does.
pub fn push_u64(out: &mut Vec<u8>, v: u64) {
    let mut b = itoa::Buffer::new();
    out.extend_from_slice(b.format(v).as_bytes());
}

/// Append a signed integer as `Display` does.
pub fn push_i64(out: &mut Vec<u8>, v: i64) {
    let mut b = itoa::Buffer::new();
    out.extend_from_slice(b.format(v).as_bytes());
}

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
