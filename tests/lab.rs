//! The lab-data path: `twin estimate` on a scene's exported recording gives
//! the scene's own estimates bit for bit; every kind of bad data is an error
//! naming the file and line, with nothing written; irregular sample times and
//! times in seconds are handled; `twin identify` recovers a known axis.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use twin::lab::estimate::estimate;
use twin::study::experiment::run_scene;
use twin::study::runner::RunOptions;

/// Table I with 1 seed and 30 cycles (the round trip needs a run, not statistics).
fn export_table1(dir: &Path) -> PathBuf {
    let scene = twin::scene::load_with_overrides(
        Path::new("scenes/paper/table1.toml"),
        &[
            "metrics.cycles=30".to_owned(),
            "metrics.averaged_cycles=10".to_owned(),
        ],
    )
    .unwrap();
    let d = twin::model::derived::Derived::new(&scene).unwrap();
    let result = run_scene(
        &scene,
        &RunOptions {
            threads: 2,
            seeds: Some(1),
            record_seed: None,
        },
    )
    .unwrap();
    let run_dir = dir.join("run");
    twin::io::output::write_all(&run_dir, &scene, &d, &result).unwrap();
    let export = dir.join("export");
    twin::lab::export::export_recording(&export, &scene, &d, &result).unwrap();
    run_dir
}

/// Columns of `trace.csv` by name.
fn columns(text: &str, names: &[&str]) -> Vec<Vec<String>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| header.iter().position(|h| h == n).unwrap())
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            idx.iter().map(|&i| f[i].to_owned()).collect()
        })
        .collect()
}

#[test]
fn export_then_estimate_reproduces_the_scene_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = export_table1(tmp.path());
    let export = tmp.path().join("export");
    // Every estimate column and the node structure; floats are printed in
    // shortest round-trip form, so string equality is bit equality.
    let names = [
        "tick",
        "kind",
        "sensor",
        "direction",
        "y",
        "x_prior",
        "v_prior",
        "x_est",
        "v_est",
        "x_smooth",
        "v_smooth",
        "p11",
        "p12",
        "p22",
        "s11",
        "s12",
        "s22",
        "innovation",
        "innovation_var",
        "u",
    ];
    let mut compared = 0;
    for case in ["1", "2", "3", "5"] {
        for update in ["none", "perfect", "timing_aware"] {
            let rec = export.join(case).join(update);
            let out = tmp.path().join("est").join(case).join(update);
            let r = estimate(
                &rec.join("analog.csv"),
                &rec.join("events.csv"),
                &rec.join("model.toml"),
                &out,
            )
            .unwrap();
            let ours = std::fs::read_to_string(out.join("trace.csv")).unwrap();
            let theirs =
                std::fs::read_to_string(run_dir.join(case).join(format!("trace_{update}.csv")))
                    .unwrap();
            let (a, b) = (columns(&ours, &names), columns(&theirs, &names));
            assert_eq!(a.len(), b.len(), "case {case} {update}: node count");
            assert_eq!(
                r.nodes as usize,
                b.len(),
                "case {case} {update}: reported nodes"
            );
            for (i, (ra, rb)) in a.iter().zip(&b).enumerate() {
                assert_eq!(
                    ra,
                    rb,
                    "case {case} {update}: row {} differs (columns {names:?})",
                    i + 2
                );
            }
            if update != "none" {
                assert!(
                    a.iter().any(|r| r[1] == "event"),
                    "case {case} {update}: the export must contain threshold events"
                );
            }
            compared += 1;
        }
    }
    assert_eq!(compared, 12);
}

/// A small valid recording: 3 samples, one event, in ticks.
struct Fixture {
    dir: tempfile::TempDir,
}

const MODEL: &str = "natural_freq_hz = 1200.0\ndamping_ratio = 0.05\ngain_rad_per_v = 0.01\n\
sample_period_s = 1e-4\nticks_per_sample = 50\nanalog_noise_std_rad = 1e-4\n\
input_noise_psd_v2_s = 1e-6\nupdate = \"perfect\"\n\n[thresholds]\nlevels_rad = [0.0035, 0.0113]\n\n\
[initial]\nstate = [0.0, 0.0]\ncovariance = [[1e-6, 0.0], [0.0, 1e-2]]\n";

impl Fixture {
    fn new(analog: &str, events: &str) -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("analog.csv"), analog).unwrap();
        std::fs::write(dir.path().join("events.csv"), events).unwrap();
        std::fs::write(dir.path().join("model.toml"), MODEL).unwrap();
        Self { dir }
    }
    fn run(&self) -> Result<twin::lab::estimate::EstimateReport, twin::lab::LabError> {
        let p = self.dir.path();
        estimate(
            &p.join("analog.csv"),
            &p.join("events.csv"),
            &p.join("model.toml"),
            &p.join("out"),
        )
    }
}

const ANALOG_OK: &str = "tick,y_rad,u_v\n0,0,0.5\n50,0.001,0.5\n100,0.004,0.5\n150,0.008,0.5\n";
const EVENTS_OK: &str = "tick,sensor,level_rad,direction\n97,0,0.0035,1\n";

#[test]
fn the_fixture_is_valid() {
    let f = Fixture::new(ANALOG_OK, EVENTS_OK);
    let r = f.run().unwrap();
    assert_eq!(
        (r.analog_rows, r.event_rows, r.nodes),
        (4, 1, 4),
        "3 samples + 1 event"
    );
    let out = f.dir.path().join("out");
    for name in ["trace.csv", "rates.csv", "summary.json"] {
        assert!(out.join(name).exists(), "{name} written");
    }
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(
        leftovers.is_empty(),
        "no temporary files left: {leftovers:?}"
    );
}

/// Each bad input: which file, which line, and a fragment of what is allowed.
#[test]
fn bad_data_is_an_error_with_file_and_line_and_nothing_is_written() {
    let cases: &[(&str, &str, &str, &str, &str)] = &[
        // (what, analog, events, file:line expected, message fragment)
        (
            "missing column",
            "tick,y_rad,u_v\n0,0,0.5\n50,0.001\n",
            EVENTS_OK,
            "analog.csv:3:",
            "2 column(s), expected 3",
        ),
        (
            "extra column",
            "tick,y_rad,u_v\n0,0,0.5\n50,0.001,0.5,7\n",
            EVENTS_OK,
            "analog.csv:3:",
            "4 column(s), expected 3",
        ),
        (
            "missing header",
            "0,0,0.5\n50,0.001,0.5\n",
            EVENTS_OK,
            "analog.csv:1:",
            "a header line is required",
        ),
        (
            "non-monotonic analog",
            "tick,y_rad,u_v\n0,0,0.5\n100,0.001,0.5\n50,0.004,0.5\n",
            EVENTS_OK,
            "analog.csv:4:",
            "strictly increasing",
        ),
        (
            "repeated analog time",
            "tick,y_rad,u_v\n0,0,0.5\n50,0.001,0.5\n50,0.004,0.5\n",
            EVENTS_OK,
            "analog.csv:4:",
            "strictly increasing",
        ),
        (
            "NaN",
            "tick,y_rad,u_v\n0,0,0.5\n50,NaN,0.5\n100,0.004,0.5\n",
            EVENTS_OK,
            "analog.csv:3:",
            "column 2 `y_rad`: must be a finite number",
        ),
        (
            "not a number",
            "tick,y_rad,u_v\n0,0,0.5\n50,0.001,volts\n100,0.004,0.5\n",
            EVENTS_OK,
            "analog.csv:3:",
            "column 3 `u_v`",
        ),
        (
            "fractional tick",
            "tick,y_rad,u_v\n0,0,0.5\n50.5,0.001,0.5\n",
            EVENTS_OK,
            "analog.csv:3:",
            "integer tick",
        ),
        (
            "event before the recording",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n0,0,0.0035,1\n",
            "events.csv:2:",
            "outside the recording",
        ),
        (
            "event after the recording",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n97,0,0.0035,1\n151,1,0.0113,1\n",
            "events.csv:3:",
            "outside the recording",
        ),
        (
            "unknown sensor",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n97,2,0.0035,1\n",
            "events.csv:2:",
            "unknown sensor id 2",
        ),
        (
            "wrong level",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n97,0,0.004,1\n",
            "events.csv:2:",
            "must equal the model's level",
        ),
        (
            "bad direction",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n97,0,0.0035,0\n",
            "events.csv:2:",
            "must be 1 (rising) or -1 (falling)",
        ),
        (
            "non-monotonic events",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n120,1,0.0113,1\n97,0,0.0035,1\n",
            "events.csv:3:",
            "non-decreasing",
        ),
        (
            "event NaN level",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n97,0,nan,1\n",
            "events.csv:2:",
            "finite",
        ),
        (
            "event extra column",
            ANALOG_OK,
            "tick,sensor,level_rad,direction\n97,0,0.0035,1,x\n",
            "events.csv:2:",
            "expected 4",
        ),
    ];
    for (what, analog, events, at, fragment) in cases {
        let f = Fixture::new(analog, events);
        let err = f.run().expect_err(what).to_string();
        assert!(err.contains(at), "{what}: error must name {at}: {err}");
        assert!(
            err.contains(fragment),
            "{what}: error must say `{fragment}`: {err}"
        );
        let out = f.dir.path().join("out");
        let written: Vec<_> = std::fs::read_dir(&out)
            .map(|d| d.filter_map(|e| e.ok()).map(|e| e.file_name()).collect())
            .unwrap_or_default();
        assert!(
            written.is_empty(),
            "{what}: nothing may be written, found {written:?}"
        );
    }
}

#[test]
fn bad_model_is_an_error_with_key_and_line() {
    let f = Fixture::new(ANALOG_OK, EVENTS_OK);
    let p = f.dir.path().join("model.toml");
    std::fs::write(
        &p,
        MODEL.replace("damping_ratio = 0.05", "damping_ratio = -0.1"),
    )
    .unwrap();
    let err = f.run().unwrap_err().to_string();
    assert!(
        err.contains("model.toml:2: key `damping_ratio`: must be in (0, 1)"),
        "{err}"
    );
    std::fs::write(
        &p,
        MODEL.replace("update = \"perfect\"", "update = \"ideal\""),
    )
    .unwrap();
    let err = f.run().unwrap_err().to_string();
    assert!(
        err.contains("key `update`") && err.contains("timing_aware"),
        "{err}"
    );
    std::fs::write(&p, format!("{MODEL}\nunknown_key = 1\n")).unwrap();
    let err = f.run().unwrap_err().to_string();
    assert!(err.contains("unknown_key"), "{err}");
    // The offset states: a negative walk names its key and line; the
    // hysteresis state without the input bias is refused.
    let lines = MODEL.lines().count();
    let bias = "[input_bias]\nwalk_psd_v2_per_s = -1.0\ninitial_std_v = 0.1\n";
    std::fs::write(&p, format!("{MODEL}\n{bias}")).unwrap();
    let err = f.run().unwrap_err().to_string();
    let want = format!(
        "model.toml:{}: key `input_bias.walk_psd_v2_per_s`: must be finite and >= 0 (got -1)",
        lines + 3
    );
    assert!(err.contains(&want), "{err}\nwanted {want}");
    let hyst = "[hysteresis]\nwalk_psd_v2_per_s = 0.0\ninitial_std_v = 0.1\n";
    std::fs::write(&p, format!("{MODEL}\n{hyst}")).unwrap();
    let err = f.run().unwrap_err().to_string();
    assert!(
        err.contains(&format!(
            "model.toml:{}: key `hysteresis`: needs [input_bias]",
            lines + 2
        )),
        "{err}"
    );
    assert!(!f.dir.path().join("out").join("summary.json").exists());
    // Both, valid: the hysteresis filter runs on the fixture.
    let bias = bias.replace("-1.0", "0.0");
    std::fs::write(&p, format!("{MODEL}\n{bias}\n{hyst}")).unwrap();
    f.run().unwrap();
}

/// Irregular sample times: the same data in seconds and in ticks give the
/// same trace, and a jittered recording is propagated over each true
/// interval: its priors equal an independent exact discretisation over that
/// interval.
#[test]
fn seconds_and_jittered_intervals_are_handled() {
    let tick_s = 1e-4 / 50.0;
    let ticks = [0u64, 50, 97, 151, 200, 262, 300];
    let ys = [0.0, 0.0011, 0.0042, 0.0081, 0.0102, 0.0095, 0.007];
    let mut by_tick = String::from("tick,y_rad,u_v\n");
    let mut by_time = String::from("time_s,y_rad,u_v\n");
    for (t, y) in ticks.iter().zip(ys) {
        by_tick.push_str(&format!("{t},{y},0.5\n"));
        by_time.push_str(&format!("{},{y},0.5\n", *t as f64 * tick_s));
    }
    let events_t = "tick,sensor,level_rad,direction\n97,0,0.0035,1\n";
    let events_s = format!(
        "time_s,sensor,level_rad,direction\n{},0,0.0035,1\n",
        97.0 * tick_s
    );
    let a = Fixture::new(&by_tick, events_t);
    let b = Fixture::new(&by_time, &events_s);
    a.run().unwrap();
    b.run().unwrap();
    let ta = std::fs::read_to_string(a.dir.path().join("out/trace.csv")).unwrap();
    let tb = std::fs::read_to_string(b.dir.path().join("out/trace.csv")).unwrap();
    assert_eq!(ta, tb, "seconds convert to the same ticks");
    // Independent check of the propagation over the jittered 62-tick interval
    // (200 → 262): prior = e^{A_c τ} x̂ + ∫ e^{A_c σ} dσ B_c u with τ = 62 T_t,
    // the matrix exponential by a 40-term Taylor series (independent of the
    // crate's Van Loan/Padé path).
    let rows = columns(&ta, &["tick", "x_est", "v_est", "x_prior", "v_prior"]);
    let i = rows.iter().position(|r| r[0] == "262").unwrap();
    let prev: Vec<f64> = rows[i - 1][1..3]
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    let prior: Vec<f64> = rows[i][3..5].iter().map(|v| v.parse().unwrap()).collect();
    let w = 2.0 * std::f64::consts::PI * 1200.0;
    let (a21, a22, b2) = (-w * w, -2.0 * 0.05 * w, 0.01 * w * w);
    let tau = 62.0 * tick_s;
    // Augmented [[A, B u], [0, 0]] so one exponential gives A_d x + B_d u.
    let m = [[0.0, 1.0, 0.0], [a21, a22, b2 * 0.5], [0.0, 0.0, 0.0]];
    let mut term = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut e = term;
    for k in 1..40 {
        let mut next = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                for j in 0..3 {
                    next[r][c] += term[r][j] * m[j][c] * tau / k as f64;
                }
            }
        }
        term = next;
        for r in 0..3 {
            for c in 0..3 {
                e[r][c] += term[r][c];
            }
        }
    }
    let x = [prev[0], prev[1], 1.0];
    for s in 0..2 {
        let want: f64 = (0..3).map(|j| e[s][j] * x[j]).sum();
        // Two exact methods of the same exponential: agreement to ~1e-12
        // relative of the state's scale (|ωτ| ≈ 0.9, no cancellation).
        let scale = if s == 0 { 1e-2 } else { 1e-2 * w };
        assert!(
            (prior[s] - want).abs() < 1e-10 * scale,
            "state {s}: prior {} vs Taylor {want} over the jittered interval",
            prior[s]
        );
    }
}

#[test]
fn identify_recovers_a_synthetic_sweep_from_a_file() {
    let (f_n, zeta, gain) = (1200.0_f64, 0.05_f64, 0.0174_f64);
    let wn = 2.0 * std::f64::consts::PI * f_n;
    let mut csv = String::from("freq_hz,h_re_rad_per_v,h_im_rad_per_v\n");
    // Deterministic "noise": a fixed pseudo-random sequence of 0.5 % of the peak.
    let peak = gain / (2.0 * zeta);
    let mut state = 12345u64;
    let mut noise = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 0.005 * peak * 3f64.sqrt()
    };
    for i in 0..=300 {
        let f = 900.0 + 2.0 * i as f64;
        let h =
            twin_estimation::identify::receptance(wn, zeta, gain, 2.0 * std::f64::consts::PI * f);
        csv.push_str(&format!("{f},{},{}\n", h.re + noise(), h.im + noise()));
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sweep.csv");
    std::fs::write(&p, csv).unwrap();
    let ids = twin::lab::identify::identify(&p).unwrap();
    assert_eq!(ids.len(), 2, "circle fit and least squares");
    for id in &ids {
        let g = id.gain_rad_per_v.unwrap();
        for (what, est, std, truth) in [
            ("f_n", id.natural_freq_hz.value, id.natural_freq_hz.std, f_n),
            ("zeta", id.damping_ratio.value, id.damping_ratio.std, zeta),
            ("gain", g.value, g.std, gain),
        ] {
            // 4σ: a single record; the stated σ is the jackknife's.
            assert!(
                (est - truth).abs() < 4.0 * std,
                "{}: {what} {est} ± {std} vs {truth}",
                id.method
            );
        }
    }
    std::fs::write(
        &p,
        "freq_hz,h_re_rad_per_v,h_im_rad_per_v\n1000,1,2\n990,1,2\n",
    )
    .unwrap();
    let err = twin::lab::identify::identify(&p).unwrap_err().to_string();
    assert!(
        err.contains("sweep.csv:3:") && err.contains("strictly increasing"),
        "{err}"
    );
}

/// The fast formatter of the lab outputs writes exactly what `{}` writes, and
/// the fast parsers read exactly what `str::parse` reads: special values,
/// powers of ten and their neighbours, every exponent, and millions of
/// random bit patterns and realistic magnitudes.
#[test]
fn numfmt_equals_display() {
    use twin::io::trace::push_f64;
    use twin::lab::numfmt::{parse_f64, parse_u64};
    let mut buf = Vec::new();
    let mut check = |v: f64| {
        buf.clear();
        push_f64(&mut buf, v);
        let want = format!("{v}");
        assert_eq!(
            std::str::from_utf8(&buf).unwrap(),
            want,
            "bits {:#x}",
            v.to_bits()
        );
        if v.is_finite() {
            assert_eq!(
                parse_f64(want.as_bytes()).map(f64::to_bits),
                Some(v.to_bits())
            );
        }
    };
    for v in [
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.1,
        1e-5,
        1e-6,
        9.999999999999999e-6,
        1e15,
        1e16,
        1e17,
        123456789012345680.0,
        f64::MAX,
        f64::MIN,
        f64::MIN_POSITIVE,
        5e-324,
        -5e-324,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::EPSILON,
    ] {
        check(v);
    }
    for e in -324..=308 {
        let p = format!("1e{e}").parse::<f64>().unwrap();
        for v in [
            p,
            -p,
            f64::from_bits(p.to_bits() + 1),
            f64::from_bits(p.to_bits().saturating_sub(1)),
        ] {
            check(v);
        }
    }
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for _ in 0..2_000_000 {
        check(f64::from_bits(next()));
        // Realistic magnitudes: 1e-14 .. 1e6 with random mantissas.
        let r = next();
        let m = (r >> 11) as f64 / (1u64 << 53) as f64;
        check((m - 0.5) * 10f64.powi((r % 21) as i32 - 14));
        // Few significant mantissa bits (dyadic values, where ties live).
        let x = f64::from_bits(next());
        check(f64::from_bits(x.to_bits() & !((1u64 << (next() % 53)) - 1)));
    }
    for k in 0..60 {
        check(1.0 + 2f64.powi(-k));
        check(0.001 + 2f64.powi(-k));
    }
    for (text, want) in [
        ("0", Some(0)),
        ("+7", Some(7)),
        ("18446744073709551615", Some(u64::MAX)),
        ("18446744073709551616", None),
        ("", None),
        ("+", None),
        ("-1", None),
        ("1.0", None),
        (" 1", None),
    ] {
        assert_eq!(parse_u64(text.as_bytes()), want, "{text:?}");
        assert_eq!(text.parse::<u64>().ok(), want, "{text:?} (std)");
    }
}

/// `twin estimate`'s summary.json holds only what a recording gives, in the
/// schema of `twin run`'s: every key it writes (but `recording`, its own)
/// exists in the run's summary with the same JSON type, at the top level and
/// in the rows; the values it shares with the run that made the recording
/// (the seed count; each row's estimator, update and thresholds; the node
/// count of the trace) are equal; nothing it writes is null.
#[test]
fn estimate_summary_has_the_schema_of_run_summary() {
    use std::collections::BTreeSet;
    use std::mem::discriminant;
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = export_table1(tmp.path());
    let rec = tmp.path().join("export").join("1").join("perfect");
    let out = tmp.path().join("est");
    let report = estimate(
        &rec.join("analog.csv"),
        &rec.join("events.csv"),
        &rec.join("model.toml"),
        &out,
    )
    .unwrap();
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (run, est) = (
        read(&run_dir.join("summary.json")),
        read(&out.join("summary.json")),
    );
    let obj = |v: &serde_json::Value| v.as_object().unwrap().clone();
    let keys = |v: &serde_json::Value| -> BTreeSet<String> { obj(v).keys().cloned().collect() };
    // Every key of `a` (but `except`) is a key of `b` with the same JSON type.
    let subschema = |a: &serde_json::Value, b: &serde_json::Value, except: &[&str], what: &str| {
        for (k, v) in obj(a) {
            if except.contains(&k.as_str()) {
                continue;
            }
            let theirs = b
                .get(&k)
                .unwrap_or_else(|| panic!("{what}: `{k}` is not in twin run's"));
            assert_eq!(
                discriminant(&v),
                discriminant(theirs),
                "{what}: `{k}` has another JSON type ({v} vs {theirs})"
            );
            assert!(
                !v.is_null(),
                "{what}: `{k}` is null: write it or leave it out"
            );
        }
    };
    let want: BTreeSet<String> = ["scene", "seeds", "rows", "recording"]
        .map(str::to_owned)
        .into();
    assert_eq!(keys(&est), want, "top-level keys");
    subschema(&est, &run, &["recording"], "top level");
    assert_eq!(est["seeds"], run["seeds"], "one recording of a 1-seed run");
    assert_eq!(est["scene"], rec.join("analog.csv").display().to_string());
    let run_rows = run["rows"].as_array().unwrap();
    let est_rows = est["rows"].as_array().unwrap();
    assert_eq!(est_rows.len(), 2, "filter and smoother");
    for (r, estimator) in est_rows.iter().zip(["filter", "smoother"]) {
        let twin = run_rows
            .iter()
            .find(|t| t["case"] == "1" && t["update"] == "perfect" && t["estimator"] == estimator)
            .unwrap_or_else(|| panic!("twin run has a case 1, perfect, {estimator} row"));
        subschema(r, twin, &[], estimator);
        for k in ["estimator", "update", "thresholds"] {
            assert_eq!(r[k], twin[k], "{estimator}: `{k}` as in the run");
        }
        assert_eq!(r["case"], "recording");
        assert_eq!(r["label"], est["scene"], "the label is the analog file");
    }
    // The recording's own statistics: as many nodes as the run's trace.
    let trace = std::fs::read_to_string(run_dir.join("1").join("trace_perfect.csv")).unwrap();
    let nodes = trace.lines().count() as u64 - 1;
    assert_eq!(est["recording"]["nodes"].as_u64(), Some(nodes));
    assert_eq!(report.nodes, nodes);
    assert_eq!(est["recording"]["update"], "perfect");
    assert_eq!(
        est["recording"]["analog_rows"].as_u64(),
        Some(report.analog_rows)
    );
}

/// `twin lab-recording` writes a valid recording; `--no-trace` writes the
/// same rates.csv as the default run, no trace.csv, and removes a stale one.
#[test]
fn synthetic_recording_and_no_trace() {
    use twin::lab::estimate::{EstimateOptions, estimate_with};
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    let w = twin::lab::synth::write_recording(&rec, 5000, 7).unwrap();
    assert_eq!(w.analog_rows, 5000);
    assert!(w.event_rows > 100, "the drive crosses the levels: {w:?}");
    let run = |out: &Path, trace: bool| {
        estimate_with(
            &rec.join("analog.csv"),
            &rec.join("events.csv"),
            &rec.join("model.toml"),
            out,
            &EstimateOptions {
                trace,
                ..EstimateOptions::default()
            },
        )
        .unwrap()
    };
    let (full, lean) = (tmp.path().join("full"), tmp.path().join("lean"));
    let r = run(&full, true);
    assert_eq!((r.analog_rows, r.event_rows), (5000, w.event_rows));
    assert_eq!(r.nodes, 4999 + w.event_rows, "every event is a node");
    std::fs::create_dir_all(&lean).unwrap();
    std::fs::write(lean.join("trace.csv"), "stale").unwrap();
    run(&lean, false);
    assert!(!lean.join("trace.csv").exists(), "stale trace.csv removed");
    assert_eq!(
        std::fs::read(full.join("rates.csv")).unwrap(),
        std::fs::read(lean.join("rates.csv")).unwrap(),
        "rates.csv does not depend on --no-trace"
    );
    let trace = std::fs::read_to_string(full.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count() as u64, 1 + r.nodes);
}

/// The output sink (O_DIRECT where allowed, else buffered) writes exactly the
/// bytes given, across its 8 MiB staging blocks and for a short tail.
#[test]
fn sink_writes_exact_bytes() {
    // The temporary folder (direct on ext4/xfs) and, where there is one, a
    // tmpfs (which refuses O_DIRECT: the buffered fallback).
    let mut dirs = vec![tempfile::tempdir().unwrap()];
    if Path::new("/dev/shm").is_dir()
        && let Ok(d) = tempfile::tempdir_in("/dev/shm")
    {
        dirs.push(d);
    }
    for tmp in &dirs {
        for total in [0usize, 1, 4095, 4097, (8 << 20) + 12_345, 3 * (8 << 20)] {
            let data: Vec<u8> = (0..total).map(|i| (i * 31 % 251) as u8).collect();
            let p = tmp.path().join(format!("f{total}"));
            let mut s = twin::lab::sink::Sink::create(&p).unwrap();
            let mut rest = &data[..];
            let mut k = 1usize;
            while !rest.is_empty() {
                let n = rest.len().min(k * 7919 % 1_000_003 + 1);
                s.write_all(&rest[..n]).unwrap();
                rest = &rest[n..];
                k += 1;
            }
            s.finish().unwrap().sync_all().unwrap();
            assert_eq!(
                std::fs::read(&p).unwrap(),
                data,
                "{total} bytes in {:?}",
                tmp.path()
            );
        }
    }
}

/// One round trip of [`offset_filters_reproduce_the_scene_bit_for_bit`]:
/// the scene's run of filter `kind` (case `ci`, `update`, seed 0) with its
/// trace, its streams and lab model written under `dir`, `twin estimate` on
/// them; asserts every trace row equal and the summary's filter states.
/// Returns the node count.
fn offset_round_trip(
    scene: &twin::scene::Scene,
    d: &twin::model::derived::Derived,
    kind: twin::sim::run::FilterKind,
    (ci, gain): (usize, Option<f64>),
    update: twin::scene::UpdateModel,
    dir: &Path,
) -> usize {
    use twin::io::trace::{TraceLine, push_trace_row};
    use twin::sim::run::{FilterKind, RunSpec, run_with};
    let (filter, estimator) = match kind {
        FilterKind::InputBias => ("input_bias", "bias_smoother"),
        FilterKind::Hysteresis => ("hysteresis", "hyst_smoother"),
        _ => unreachable!("an offset filter"),
    };
    let case = &scene.cases[ci];
    let spec = RunSpec {
        update,
        seed_index: 0,
        ilc_gain_v_per_rad: gain,
        keep_trace: true,
        capacitive: None,
    };
    let run = run_with(scene, d, case, &spec, kind).unwrap();
    let rows = run.trace.unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let x0 = twin::model::filter::initial_estimate(d).x[0];
    let (analog, events) = twin::lab::export::streams(&rows, x0);
    let model = twin::lab::export::lab_model(scene, d, update, kind);
    std::fs::write(dir.join("analog.csv"), analog).unwrap();
    std::fs::write(dir.join("events.csv"), events).unwrap();
    std::fs::write(
        dir.join("model.toml"),
        twin::lab::formats::model_toml(&model),
    )
    .unwrap();
    let out = dir.join("est");
    estimate(
        &dir.join("analog.csv"),
        &dir.join("events.csv"),
        &dir.join("model.toml"),
        &out,
    )
    .unwrap();
    let ours = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut theirs = twin::io::trace::TRACE_HEADER.as_bytes().to_vec();
    for r in &rows {
        let line = TraceLine {
            node: &r.node,
            truth: None,
            smoothed: &r.smoothed,
            input_v: r.input_v,
        };
        push_trace_row(&mut theirs, &line, d.tick_s);
    }
    let theirs = String::from_utf8(theirs).unwrap();
    let what = format!("{filter}, case {}, {}", case.id, update.name());
    assert_eq!(ours.lines().count(), theirs.lines().count(), "{what}");
    for (i, (a, b)) in ours.lines().zip(theirs.lines()).enumerate() {
        assert_eq!(a, b, "{what}: row {} differs", i + 1);
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let states = &summary["recording"]["states"];
    assert_eq!(states["filter"], filter, "{what}");
    assert_eq!(summary["rows"][1]["estimator"], estimator, "{what}");
    assert!(states["input_bias_v"]["std"].as_f64().unwrap() > 0.0);
    if kind == FilterKind::Hysteresis {
        let truth = scene.plant.hysteresis_fraction * d.disturbance_scale_v;
        let h = &states["hysteresis_amplitude_v"];
        let (m, sd) = (h["mean"].as_f64().unwrap(), h["std"].as_f64().unwrap());
        eprintln!(
            "{what}: δu {m} ± {sd} V (plant {truth} V), {} nodes",
            rows.len()
        );
        assert!(
            (m - truth).abs() < 4.0 * sd,
            "{what}: δu {m} ± {sd} V vs {truth}"
        );
    }
    rows.len()
}

/// `twin estimate` with `[input_bias]` (and `[hysteresis]`) in the model
/// reproduces the scene's own input-bias and hysteresis runs bit for bit:
/// on the streams of that filter's run (Table I, 30 cycles, case 1 and the
/// ILC case 5, every update; and one run of 6,000 cycles, three chunks of
/// the streamed smoother), every trace row, smoothed values included,
/// equals the run's (the streamed smoother through `A J` against the run's
/// in-memory one); and `summary.json` names the filter and its rows as
/// `twin run` does, with the hysteresis amplitude within 4 σ of the plant's.
#[test]
fn offset_filters_reproduce_the_scene_bit_for_bit() {
    use twin::scene::UpdateModel;
    use twin::sim::run::FilterKind;
    let load = |cycles: u32| {
        let scene = twin::scene::load_with_overrides(
            Path::new("scenes/paper/table1.toml"),
            &[
                format!("metrics.cycles={cycles}"),
                "metrics.averaged_cycles=10".to_owned(),
            ],
        )
        .unwrap();
        let d = twin::model::derived::Derived::new(&scene).unwrap();
        (scene, d)
    };
    let (scene, d) = load(30);
    let tmp = tempfile::tempdir().unwrap();
    let mut compared = 0;
    for kind in [FilterKind::InputBias, FilterKind::Hysteresis] {
        for case in [(0, None), (3, Some(40.0))] {
            for update in [
                UpdateModel::None,
                UpdateModel::Perfect,
                UpdateModel::TimingAware,
            ] {
                let dir = tmp
                    .path()
                    .join(format!("{kind:?}-{}-{}", case.0, update.name()));
                offset_round_trip(&scene, &d, kind, case, update, &dir);
                compared += 1;
            }
        }
    }
    assert_eq!(compared, 12);
    let (long, d) = load(6000);
    let kind = FilterKind::Hysteresis;
    let nodes = offset_round_trip(
        &long,
        &d,
        kind,
        (0, None),
        UpdateModel::TimingAware,
        &tmp.path().join("long"),
    );
    let chunk = twin::lab::estimate::CHUNK;
    assert!(nodes > 2 * chunk, "{nodes} nodes: more than two chunks");
}
