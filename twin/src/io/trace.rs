//! The trace CSV, one format for both writers: `twin run`'s
//! `<case>/trace*.csv` ([`crate::io::output::trace_csv`]) and `twin estimate`'s
//! streamed `trace.csv` (`crate::lab::estimate`) share [`TRACE_HEADER`] and
//! [`push_trace_row`], so the two files cannot drift apart.
//!
//! One row per filter node. Numbers are written byte for byte as Rust's
//! `Display` (`{}`) writes them — the shortest round-trip form, so a field
//! parses back to the same bits — by a fast path ([`push_f64`]: `ryu`'s
//! shortest digits laid out as `Display` does; [`push_u64`], [`push_i64`]:
//! `itoa`). The test `numfmt_equals_display` (tests/lab.rs) compares
//! [`push_f64`] with `Display` on millions of values.

use std::ops::Range;

use twin_estimation::kalman::Gaussian;
use twin_estimation::{Node, NodeKind};

/// The header line of `trace.csv` (with its newline).
pub const TRACE_HEADER: &str = "tick,time_s,kind,sensor,direction,y,x_true,v_true,x_prior,v_prior,x_est,v_est,x_smooth,v_smooth,p11,p12,p22,s11,s12,s22,innovation,innovation_var,u\n";

/// What one row of `trace.csv` shows.
#[derive(Debug, Clone, Copy)]
pub struct TraceLine<'a> {
    /// The filter node (tick, kind, measurement, prior, posterior, innovation).
    pub node: &'a Node<2>,
    /// True `[θ, θ̇]` at the node; `None` (a recording) leaves `x_true`,
    /// `v_true` empty.
    pub truth: Option<[f64; 2]>,
    /// The smoothed estimate at the node.
    pub smoothed: &'a Gaussian<2>,
    /// Input held over the node's period [V].
    pub input_v: f64,
}

/// Byte ranges, in the buffer [`push_trace_row`] appended to, of the fields
/// that `twin estimate`'s `rates.csv` copies instead of formatting again.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TraceSpans {
    /// `tick`.
    pub tick: Range<usize>,
    /// `time_s`.
    pub time_s: Range<usize>,
    /// `v_est`.
    pub v_est: Range<usize>,
    /// `v_smooth`.
    pub v_smooth: Range<usize>,
}

/// Append one row of `trace.csv` (with its newline) to `out`; `tick_s` is
/// `T_t` [s] (`time_s = tick · T_t`). Returns where some fields landed.
pub fn push_trace_row(out: &mut Vec<u8>, row: &TraceLine<'_>, tick_s: f64) -> TraceSpans {
    let n = row.node;
    let s = row.smoothed;
    let mut spans = TraceSpans::default();
    let a = out.len();
    push_u64(out, n.tick);
    spans.tick = a..out.len();
    out.push(b',');
    let a = out.len();
    push_f64(out, n.tick as f64 * tick_s);
    spans.time_s = a..out.len();
    match n.kind {
        NodeKind::Sample => out.extend_from_slice(b",sample,,,"),
        NodeKind::Event { sensor, direction } => {
            out.extend_from_slice(b",event,");
            push_u64(out, u64::from(sensor));
            out.push(b',');
            push_i64(out, i64::from(direction));
            out.push(b',');
        }
    }
    push_f64(out, n.y);
    out.push(b',');
    if let Some([x, v]) = row.truth {
        push_f64(out, x);
        out.push(b',');
        push_f64(out, v);
    } else {
        out.push(b',');
    }
    for (k, v) in [
        n.prior.x[0],
        n.prior.x[1],
        n.posterior.x[0],
        n.posterior.x[1],
        s.x[0],
        s.x[1],
        n.posterior.p[(0, 0)],
        n.posterior.p[(0, 1)],
        n.posterior.p[(1, 1)],
        s.p[(0, 0)],
        s.p[(0, 1)],
        s.p[(1, 1)],
        n.innovation.residual,
        n.innovation.variance,
        row.input_v,
    ]
    .into_iter()
    .enumerate()
    {
        out.push(b',');
        let a = out.len();
        push_f64(out, v);
        match k {
            3 => spans.v_est = a..out.len(),
            5 => spans.v_smooth = a..out.len(),
            _ => {}
        }
    }
    out.push(b'\n');
    spans
}

/// Append `v` exactly as `format!("{v}")` would.
///
/// The shortest round-trip digits come from `ryu` (the same digits as
/// `Display`'s Grisu/Dragon: both are the shortest string that parses back
/// to the same bits, the closest one if several), laid out as `Display`
/// does: never an exponent, `-0` for negative zero, no trailing `.0` on
/// integers, `NaN`, `inf`, `-inf`. Where two shortest candidates can be
/// equally close (ryu rounds the tie to even, `Display` up: only for floats
/// with few significant mantissa bits or |v| ≥ 1e14, see `may_tie`) it uses
/// `Display` itself.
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
