#!/usr/bin/env python3
"""Independent read-back of twin's Rerun recordings with the Python rerun-sdk.

Runs the `twin` binary on a reduced Table I scene, reads OUT/run.rrd with
`rerun.experimental.RrdReader`, and checks:
  * the documented entity paths exist;
  * the truth, estimate and smoothed series equal the run's trace CSVs to the
    last bit (the CSVs print floats in shortest round-trip form);
  * `--record-seed 1` records seed 1 only (equal to its trace, not seed 0's);
  * `--no-record` writes no recording.
Usage: python3 tests/rrd_check.py [path/to/twin]
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import csv
import os
import subprocess
import sys
import tempfile

import rerun.experimental as rrx

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TWIN = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "target", "release", "twin")
PASSED, FAILED = [], []


def check(name, ok, detail=""):
    (PASSED if ok else FAILED).append(name)
    print(f"{'ok  ' if ok else 'FAIL'} {name}{(': ' + detail) if detail and not ok else ''}")


def small_scene(d):
    text = open(os.path.join(ROOT, "scenes", "paper", "table1.toml")).read()
    text = (text.replace("seeds = 15", "seeds = 2")
                .replace("cycles = 100 ", "cycles = 20 ")
                .replace("averaged_cycles = 20 ", "averaged_cycles = 5 ")
                .replace("[control.ilc]\n", "[control.ilc]\ngain_v_per_rad = 40.0\n"))
    p = os.path.join(d, "small.toml")
    open(p, "w").write(text)
    return p


def run(*args):
    r = subprocess.run([TWIN, "run", *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        raise SystemExit(f"twin run {' '.join(args)} failed")
    return r


def load_chunks(path):
    return rrx.RrdReader(path).stream().to_chunks()


def entity_paths(chunks):
    return {c.entity_path.lstrip("/") for c in chunks}


def scalar_series(chunks, entity):
    """[(tick, value)] of every recorded row of a Scalars entity (raw chunks,
    so several nodes at one tick are all kept)."""
    out = []
    for c in chunks:
        if c.entity_path != "/" + entity or c.is_static:
            continue
        rb = c.to_record_batch()
        ticks = rb.column(rb.schema.get_field_index("tick")).to_pylist()
        values = rb.column(rb.schema.get_field_index("Scalars:scalars")).to_pylist()
        for t, v in zip(ticks, values):
            for x in v or []:
                out.append((int(t), float(x)))
    return out


def trace_series(path, column, kinds=("sample", "event")):
    with open(path) as f:
        return [(int(r["tick"]), float(r[column])) for r in csv.DictReader(f) if r["kind"] in kinds]


def same_bits(a, b):
    """Equal multisets of (tick, value), compared on the exact float bits."""
    key = lambda tv: (tv[0], tv[1].hex())
    return sorted(map(key, a)) == sorted(map(key, b))


def main():
    with tempfile.TemporaryDirectory() as d:
        scene = small_scene(d)
        a = os.path.join(d, "a")
        run(scene, "--out", a)
        rrd = os.path.join(a, "run.rrd")
        check("default run writes OUT/run.rrd", os.path.getsize(rrd) > 0)
        store = load_chunks(rrd)
        paths = entity_paths(store)
        expected = ["stage/platform", "results/table"]
        for case in ["1", "2", "3", "5"]:
            for u in ["none", "perfect", "timing_aware"]:
                p = f"cases/{case}/{u}"
                expected += [f"{p}/axis/rx/{w}/{q}" for w in ("truth", "estimate", "smoothed") for q in ("angle", "rate")]
                expected += [f"{p}/axis/rx/error/rate", f"{p}/axis/rx/sigma/rate", f"{p}/sensors/analog/rx", f"{p}/control/rx/u"]
                if u != "none":
                    expected += [f"{p}/events/threshold", f"{p}/events/log"]
        expected.append("cases/5/perfect/control/ilc/iteration")
        missing = [e for e in expected if e not in paths]
        check("documented entity paths exist", not missing, f"missing {missing[:5]} (have {sorted(paths)[:8]}...)")

        pairs = [("truth/angle", "x_true"), ("truth/rate", "v_true"), ("estimate/angle", "x_est"),
                 ("estimate/rate", "v_est"), ("smoothed/angle", "x_smooth"), ("smoothed/rate", "v_smooth")]
        for case in ["1", "5"]:
            for u in ["none", "perfect", "timing_aware"]:
                trace = os.path.join(a, case, f"trace_{u}.csv")
                for ent, col in pairs:
                    got = scalar_series(store, f"cases/{case}/{u}/axis/rx/{ent}")
                    want = trace_series(trace, col)
                    check(f"case {case} {u} {ent} == trace.csv {col} (bit-exact, {len(want)} nodes)",
                          same_bits(got, want), f"{len(got)} recorded vs {len(want)} in trace")
        got = scalar_series(store, "cases/2/perfect/sensors/analog/rx")
        want = trace_series(os.path.join(a, "2", "trace_perfect.csv"), "y", kinds=("sample",))
        check("analog samples == trace.csv y (bit-exact)", same_bits(got, want))

        b = os.path.join(d, "b")
        run(scene, "--out", b, "--record-seed", "1")
        store_b = load_chunks(os.path.join(b, "run.rrd"))
        got = scalar_series(store_b, "cases/1/perfect/axis/rx/estimate/rate")
        want1 = trace_series(os.path.join(b, "1", "trace_perfect_seed1.csv"), "v_est")
        want0 = trace_series(os.path.join(b, "1", "trace_perfect.csv"), "v_est")
        check("--record-seed 1 records seed 1 (bit-exact)", same_bits(got, want1))
        check("--record-seed 1 does not hold seed 0", not same_bits(got, want0) and len(got) == len(want1))

        c = os.path.join(d, "c")
        run(scene, "--out", c, "--no-record")
        check("--no-record writes no .rrd", not any(f.endswith(".rrd") or ".rrd." in f for f in os.listdir(c)))
    print(f"{len(PASSED)} passed, {len(FAILED)} failed")
    sys.exit(1 if FAILED else 0)


if __name__ == "__main__":
    main()
