//! The batched engine's counter-based generator: Philox4x32-10 (Salmon,
//! Moraes, Dror and Shaw 2011, "Parallel random numbers: as easy as 1, 2,
//! 3"; Random123's reference), and standard normals from it by Box–Muller
//! with the engine's own `ln`, `sin` and `cos` ([`super::math`]).
//!
//! A draw is a pure function of `(key, stream, counter)`: the key is the
//! seed's ([`seed_key`]), the stream names the noise (plant, analog), the
//! counter is the slow period. So seed `k` gets the same noise on every back
//! end and in any order of evaluation, and the WGSL kernel (`shader.wgsl`)
//! repeats exactly these integer and `+ − × ÷ sqrt` operations, giving the
//! same `f64` bits.

use crate::sim::batch::math::{ln_unit, sincos_quarter};
use crate::sim::streams::mix;

/// Philox4x32 round multipliers and Weyl key increments (Random123).
pub(crate) const M0: u32 = 0xD251_1F53;
pub(crate) const M1: u32 = 0xCD9E_8D57;
pub(crate) const W0: u32 = 0x9E37_79B9;
pub(crate) const W1: u32 = 0xBB67_AE85;

/// The batched engine's salt: its keys never meet the ChaCha seeds of
/// `twin run` (`sim::streams`).
pub const BATCH_SALT: u64 = 0xBA7C_0000;

/// The stream of the plant's white input noise (two normals a period).
pub const STREAM_PLANT: u32 = 1;
/// The stream of the analog sensor's noise (one normal a period).
pub const STREAM_ANALOG: u32 = 2;

/// `2⁻⁵²`.
const TWO_M52: f64 = 1.0 / 4_503_599_627_370_496.0;
/// `2³²`.
const TWO_32: f64 = 4_294_967_296.0;

/// Philox4x32 with 10 rounds of `counter` under `key`.
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let (mut c, mut k) = (counter, key);
    for r in 0..10 {
        if r > 0 {
            k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
        }
        let p0 = u64::from(M0) * u64::from(c[0]);
        let p1 = u64::from(M1) * u64::from(c[2]);
        c = [
            ((p1 >> 32) as u32) ^ c[1] ^ k[0],
            p1 as u32,
            ((p0 >> 32) as u32) ^ c[3] ^ k[1],
            p0 as u32,
        ];
    }
    c
}

/// The Philox key of seed `seed_index` under `base_seed`.
pub fn seed_key(base_seed: u64, seed_index: u64) -> [u32; 2] {
    let b = mix(base_seed ^ mix(seed_index ^ BATCH_SALT));
    [b as u32, (b >> 32) as u32]
}

/// Two independent standard normals: draw `counter` of `stream` under `key`.
pub fn normal_pair(key: [u32; 2], stream: u32, counter: u64) -> [f64; 2] {
    let w = philox4x32_10([counter as u32, (counter >> 32) as u32, stream, 0], key);
    box_muller(w)
}

/// Box–Muller on one Philox output: words 0–1 give `u₁ ∈ (0, 1)` (52 bits,
/// `(k + ½) 2⁻⁵²`, never 0), words 2–3 the angle `2π u₂` as a quarter turn
/// `q` and a remainder in `[−π/4, π/4]` (exact integer arithmetic), so only
/// `ln` on `[√½, √2)` and `sin`/`cos` on `[−π/4, π/4]` are approximated.
pub(crate) fn box_muller(w: [u32; 4]) -> [f64; 2] {
    let u1 = (f64::from(w[1] >> 12) * TWO_32 + f64::from(w[0]) + 0.5) * TWO_M52;
    let hi = w[3] >> 12;
    // q = round(4 u₂) = (k + 2⁴⁹) >> 50, with k = hi·2³² + w₂.
    let q = (hi + (1 << 17)) >> 18;
    let d_hi = hi as i32 - (q << 18) as i32;
    let turns = (f64::from(d_hi) * TWO_32 + f64::from(w[2]) + 0.5) * TWO_M52;
    let (s, c) = sincos_quarter(turns * std::f64::consts::TAU);
    let (cos, sin) = match q & 3 {
        0 => (c, s),
        1 => (-s, c),
        2 => (-c, -s),
        _ => (s, -c),
    };
    let r = (-2.0 * ln_unit(u1)).sqrt();
    [r * cos, r * sin]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random123's known-answer vectors (`kat_vectors`, philox4x32 10):
    /// counter, key, output.
    #[test]
    fn philox_known_answers() {
        let kat: [([u32; 4], [u32; 2], [u32; 4]); 3] = [
            (
                [0; 4],
                [0; 2],
                [0x6627_e8d5, 0xe169_c58d, 0xbc57_ac4c, 0x9b00_dbd8],
            ),
            (
                [u32::MAX; 4],
                [u32::MAX; 2],
                [0x408f_276d, 0x41c8_3b0e, 0xa20b_c7c6, 0x6d54_51fd],
            ),
            (
                [0x243f_6a88, 0x85a3_08d3, 0x1319_8a2e, 0x0370_7344],
                [0xa409_3822, 0x299f_31d0],
                [0xd16c_fe09, 0x94fd_cceb, 0x5001_e420, 0x2412_6ea1],
            ),
        ];
        for (c, k, out) in kat {
            assert_eq!(philox4x32_10(c, k), out, "counter {c:08x?} key {k:08x?}");
        }
    }

    /// The normals have mean 0, variance 1 and a normal 4th moment (3),
    /// within 5 standard errors over 200,000 draws; the quarter-turn
    /// reduction covers all four quadrants evenly.
    #[test]
    fn normals_have_standard_moments() {
        let key = seed_key(2015, 3);
        let n = 100_000_u64;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        let mut quadrants = [0_u32; 4];
        for i in 0..n {
            for z in normal_pair(key, STREAM_ANALOG, i) {
                s1 += z;
                s2 += z * z;
                s4 += z * z * z * z;
            }
            let a = normal_pair(key, STREAM_ANALOG, i);
            let q = usize::from(a[1] < 0.0) * 2 + usize::from((a[0] < 0.0) != (a[1] < 0.0));
            quadrants[q] += 1;
        }
        let m = 2.0 * n as f64;
        let (mean, var, kurt) = (s1 / m, s2 / m, s4 / m);
        assert!(mean.abs() < 5.0 / m.sqrt(), "mean {mean}");
        assert!(
            (var - 1.0).abs() < 5.0 * 2f64.sqrt() / m.sqrt(),
            "variance {var}"
        );
        assert!(
            (kurt - 3.0).abs() < 5.0 * 96f64.sqrt() / m.sqrt(),
            "4th moment {kurt}"
        );
        for q in quadrants {
            let f = f64::from(q) / n as f64;
            assert!(
                (f - 0.25).abs() < 5.0 * (0.1875 / n as f64).sqrt(),
                "{quadrants:?}"
            );
        }
    }

    /// Box–Muller's radius and angle against `std`'s `ln`, `cos`, `sin` at
    /// extreme and ordinary words (the own polynomials are within a few ulp).
    #[test]
    fn box_muller_matches_std_functions() {
        for w in [
            [0, 0, 0, 0],
            [u32::MAX; 4],
            [0x1234_5678, 0x9abc_def0, 0x0fed_cba9, 0x8765_4321],
            [7, 1 << 12, 0, 1 << 30],
        ] {
            let u1 = (f64::from(w[1] >> 12) * TWO_32 + f64::from(w[0]) + 0.5) * TWO_M52;
            let u2 = (f64::from(w[3] >> 12) * TWO_32 + f64::from(w[2]) + 0.5) * TWO_M52;
            let r = (-2.0 * u1.ln()).sqrt();
            let a = std::f64::consts::TAU * u2;
            let z = box_muller(w);
            let want = [r * a.cos(), r * a.sin()];
            for (g, e) in z.iter().zip(want) {
                assert!(
                    (g - e).abs() <= 1e-14 * r.max(1.0),
                    "{w:x?}: {z:?} vs {want:?}"
                );
            }
        }
    }
}
