#!/usr/bin/env python3
"""Faulty capacitive threshold sensing (issue 16): how the estimate and the
calibration degrade with dropped, doubled and spurious pulses.

Runs `twin run scenes/twin/calibrate.toml` with the fault keys of
`[thresholds.capacitive]` set (`fault_drop_fraction`, `fault_double_fraction`,
`fault_spurious_per_s`; drawn from their own seeded stream), with the filter's
event gate on (`event_gate_nis = 100`: 10 sigma; at 16, 4 sigma, it also drops
genuine capacitive events, whose sub-tick timing error the perfect update ignores) and off, and
prints a markdown table for case 2 (no control, perturbed C) with the smoother:
the held-out rate error of the chosen phases [ppm] (and the selected best,
+- its std over seeds), the WLS gyro gain error [ppm], and the events
delivered per run;
and the analog-only (no thresholds) row of the same runs as the reference.
Usage: python3 scenes/twin/faults.py [--seeds N] [--twin PATH]
"""
import argparse, json, os, subprocess, tempfile

SETTINGS = [
    ("none", []),
    ("drop 10 %", ["fault_drop_fraction=0.1"]),
    ("drop 50 %", ["fault_drop_fraction=0.5"]),
    ("double 10 %", ["fault_double_fraction=0.1"]),
    ("double 50 %", ["fault_double_fraction=0.5"]),
    ("spurious 20 /s", ["fault_spurious_per_s=20"]),
    ("spurious 200 /s", ["fault_spurious_per_s=200"]),
    ("all: 10 %, 10 %, 20 /s", ["fault_drop_fraction=0.1", "fault_double_fraction=0.1",
                                "fault_spurious_per_s=20"]),
]
GATE = 100.0


def run(twin, seeds, setting, gate, d):
    cmd = [twin, "run", "scenes/twin/calibrate.toml", "--out", d, "--seeds", str(seeds),
           "--no-record"]
    # The gate is set either way: off is 0 (the default is 100).
    for s in setting + [f"event_gate_nis={gate or 0}"]:
        cmd += ["--set", "thresholds.capacitive." + s]
    r = subprocess.run(cmd, capture_output=True, text=True,
                       env={**os.environ, "RUST_BACKTRACE": "0"})
    if r.returncode != 0:
        # The innermost cause: the last line of anyhow's report.
        lines = [l.strip() for l in r.stderr.splitlines() if l.strip()]
        return None, lines[-1] if lines else "failed"
    return json.load(open(os.path.join(d, "summary.json"))), None


def cell(summary, update):
    row = next(r for r in summary["rows"] if r["case"] == "2" and r["update"] == update
               and r["estimator"] == "smoother")
    cal = next(c for c in summary["calibration"] if c["case"] == "2" and c["update"] == update
               and c["estimator"] == "smoother" and c["method"] == "wls")
    return (f"{row['heldout_best_ppm']:.0f} ({row['best_ppm']:.0f} ± {row['best_std_ppm']:.0f})",
            f"{cal['gain_error_ppm']:.0f}", f"{row['capacitive_events_per_run']:.0f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--twin", default="target/release/twin")
    a = ap.parse_args()
    print(f"case 2, smoother, {a.seeds} seeds (+{a.seeds} held-out): held-out rate error [ppm] "
          "(in brackets the selected best, ± its std over seeds), WLS gain error [ppm], "
          "events delivered per run (perfect / timing-aware)")
    print()
    print("| faults | gate | perfect: held-out | perfect: WLS gain | timing-aware: held-out "
          "| timing-aware: WLS gain | events/run |")
    print("|---|---|---|---|---|---|---|")
    ref = None
    for name, setting in SETTINGS:
        for gate in (GATE, None):
            with tempfile.TemporaryDirectory() as d:
                s, err = run(a.twin, a.seeds, setting, gate, d)
            g = f"NIS {gate:g}" if gate else "off"
            if s is None:
                print(f"| {name} | {g} | abort: {err} | | | | |")
                continue
            p, t = cell(s, "perfect"), cell(s, "timing_aware")
            print(f"| {name} | {g} | {p[0]} | {p[1]} | {t[0]} | {t[1]} | {p[2]} / {t[2]} |")
            if ref is None:
                ref = cell(s, "none")
    print()
    print(f"analog only (no thresholds, same runs): held-out {ref[0]} ppm, WLS gain {ref[1]} ppm")


if __name__ == "__main__":
    main()
