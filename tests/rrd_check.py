#!/usr/bin/env python3
"""Independent read-back of twin's Rerun recordings with the Python rerun-sdk.

Runs the `twin` binary on a reduced Table I scene, reads OUT/run.rrd with
`rerun.experimental.RrdReader`, and checks:
  * the documented entity paths exist;
  * the truth, estimate and smoothed series equal the run's trace CSVs to the
    last bit (the CSVs print floats in shortest round-trip form);
  * every other documented value, recomputed from the trace CSV: `error/rate`
    and `error/rate_smoothed` = estimate - truth exactly, `sigma/rate` =
    +-sqrt(p22), `events/threshold` and `events/log` at the event ticks with
    their sensor, direction and level, `control/rx/u`, `control/ilc/iteration`
    (completed periods), and `results/table` = the table printed on stdout;
  * `--record-seed 1` records seed 1 only (equal to its trace, not seed 0's);
  * `--no-record` writes no recording;
  * sensors (scenes/twin/calibrate.toml, reduced: gyro + capacitive thresholds):
    `gyro/{x,y,z}/vout` follows the gyro model (bias + K * true rate, fitted
    against the trace's true rate) and `sensors/electrodes/<i>/capacitance`
    holds one readout per tick of the averaged cycles;
  * stage plants (scenes/twin/stage.toml, reduced): `stage/pose/rx` equals
    the trace's true angle at every slow sample, bit for bit;
  * the 3D stage (same run): `stage/geometry/{frame,platform,leg<k>/segment<i>}`
    exist, each holds its boxes once (one static Boxes3D row, none on a
    timeline), the modal `stage/platform` is not drawn, the platform's
    Transform3D at every slow sample of the last averaged cycles is
    motion_scale x the recorded f64 pose (rotation vector from the quaternion,
    and translation, to f32 precision), for the default scale 100 (symmetric
    stage: rx only) and for `[record] motion_scale = 7` on a stage with one
    stiffer leg (all six axes move); and consecutive leg segments stay joined
    (at motion_scale = 1 the shared joint point, read from the boxes, lands
    at the same place through both segments' transforms);
  * the rapier plant (scenes/twin/stage.toml, reduced, 10 us ticks): every
    leg segment has a transform (rapier's true body pose) at each slow sample
    of the window, and at motion_scale = 1 the legs stay joined to each other
    (f32 rounding) and to the platform (f32 rounding + rapier's closure
    error, measured in twin_mechanics' `true_bodies_stay_joined`).
Usage: python3 tests/rrd_check.py [path/to/twin]
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import csv
import os
import re
import subprocess
import sys
import tempfile
import tomllib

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


def reduced(name, d, seeds, cycles, averaged, subs=(), suffix=""):
    text = open(os.path.join(ROOT, "scenes", "twin", name)).read()
    for key, v in (("seeds", seeds), ("cycles", cycles), ("averaged_cycles", averaged)):
        text, n = re.subn(rf"^{key} = \d+", f"{key} = {v}", text, flags=re.M)
        assert n == 1, (name, key)
    for pattern, line in subs:
        text, n = re.subn(pattern, line, text, flags=re.M)
        assert n == 1, (name, pattern)
    p = os.path.join(d, suffix + name)
    open(p, "w").write(text)
    return p


def timed_series(chunks, entity):
    """[(sim_time ns, tick, value)] of a Scalars entity."""
    import pyarrow as pa
    out = []
    for c in chunks:
        if c.entity_path != "/" + entity or c.is_static:
            continue
        rb = c.to_record_batch()
        ns = rb.column(rb.schema.get_field_index("sim_time")).cast(pa.int64()).to_pylist()
        ticks = rb.column(rb.schema.get_field_index("tick")).to_pylist()
        values = rb.column(rb.schema.get_field_index("Scalars:scalars")).to_pylist()
        for t, k, v in zip(ns, ticks, values):
            for x in v or []:
                out.append((int(t), int(k), float(x)))
    return sorted(out)


# The gyro of calibrate.toml as a point output behind a 1 MHz first-order
# bandwidth, whose samples are the rate at their instant: the gain fit below
# against the trace's true rates needs that (an integrating output is the
# window mean, which lags by half a window).
POINT_GYRO = ((r"^bandwidth_hz = .*$", "bandwidth_hz = 1.0e6"),
              (r"^output = \"integrating\".*$", 'output = "point"'))


def check_integrating_gyro_noise(d):
    """The scene's own integrating gyro: mean and noise of the axes without rate."""
    with open(os.path.join(ROOT, "scenes", "twin", "calibrate.toml"), "rb") as f:
        gyro = tomllib.load(f)["gyro"]
    check("calibrate.toml's gyro is integrating without low-pass",
          gyro.get("output") == "integrating" and gyro["bandwidth_hz"] == float("inf"))
    scene = reduced("calibrate.toml", d, seeds=2, cycles=20, averaged=5, suffix="int_")
    out = os.path.join(d, "cal_int")
    run(scene, "--out", out)
    store = load_chunks(os.path.join(out, "run.rrd"))
    # White noise of density N averaged over each 1/f_s window: N * sqrt(f_s / 2).
    sigma = gyro["noise_density_v_per_sqrt_hz"] * (gyro["sample_rate_hz"] / 2) ** 0.5
    for a in ("y", "z"):
        v = [x for _, _, x in timed_series(store, f"cases/2/perfect/gyro/{a}/vout")]
        m = sum(v) / len(v)
        sd = (sum((x - m) ** 2 for x in v) / len(v)) ** 0.5
        check(f"integrating gyro {a} (no rate): bias 1.35 V, window-mean noise "
              f"(mean {m:.5f} V, std {1e3 * sd:.2f} mV vs {1e3 * sigma:.2f} mV closed form)",
              abs(m - 1.35) < 4 * sigma / len(v) ** 0.5 and abs(sd / sigma - 1) < 0.12)


def check_sensors(d):
    scene = reduced("calibrate.toml", d, seeds=2, cycles=20, averaged=5, subs=POINT_GYRO)
    out = os.path.join(d, "cal")
    run(scene, "--out", out)
    store = load_chunks(os.path.join(out, "run.rrd"))
    paths = entity_paths(store)
    expected, absent = [], []
    for case in ["2", "3"]:
        for u in ["none", "perfect", "timing_aware"]:
            p = f"cases/{case}/{u}"
            expected += [f"{p}/gyro/{a}/vout" for a in ("x", "y", "z")]
            el = [f"{p}/sensors/electrodes/{i}/capacitance" for i in (0, 1)]
            (expected if u != "none" else absent).extend(el)
    missing = [e for e in expected if e not in paths]
    check("gyro and electrode entity paths exist", not missing, f"missing {missing[:5]}")
    check("no electrodes without thresholds", not any(a in paths for a in absent))
    # One readout per tick of the averaged cycles: 5 cycles x 20 samples x 50 ticks.
    per_cycle = 20 * 50
    for i in (0, 1):
        got = timed_series(store, f"cases/2/perfect/sensors/electrodes/{i}/capacitance")
        ticks = [k for _, k, _ in got]
        want = list(range(15 * per_cycle + 1, 20 * per_cycle + 1))
        check(f"electrode {i}: one readout per tick of the averaged cycles", ticks == want,
              f"{len(ticks)} readouts, first {ticks[:2]}, want {len(want)} from {want[0]}")
        check(f"electrode {i}: capacitances finite and > 0",
              all(0.0 < v < 1.0 for _, _, v in got))
    # The gyro: K = 0.091 V/(rad/s), bias 1.35 V on every axis, x sees the
    # rate; fit V_x against the trace's true rate at the common instants.
    trace = os.path.join(out, "2", "trace_perfect.csv")
    with open(trace) as f:
        truth = {round(float(r["time_s"]) * 1e9): float(r["v_true"])
                 for r in csv.DictReader(f) if r["kind"] == "sample"}
    gx = timed_series(store, "cases/2/perfect/gyro/x/vout")
    check("gyro samples at 40 kHz over the run", len(gx) == 20 * 20 * 2 + 1, f"{len(gx)} samples")
    pts = [(truth[t], v) for t, _, v in gx if t in truth]
    n = len(pts)
    mx = sum(p[0] for p in pts) / n
    my = sum(p[1] for p in pts) / n
    k = sum((p[0] - mx) * (p[1] - my) for p in pts) / sum((p[0] - mx) ** 2 for p in pts)
    b = my - k * mx
    # Output noise: white of density 2.2e-5 V/sqrt(Hz) through the first-order
    # 1 MHz bandwidth: sigma = density * sqrt(pi/2 * f_c) (independent samples at 40 kHz).
    sigma = 2.2e-5 * (3.141592653589793 / 2 * 1.0e6) ** 0.5
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    tol_k = 4 * sigma / sxx ** 0.5
    tol_b = 4 * sigma * (1 / n + mx * mx / sxx) ** 0.5
    check(f"gyro x follows K * rate + bias ({n} points: K = {k:.6f} +- {tol_k / 4:.6f}, "
          f"bias = {b:.5f} +- {tol_b / 4:.5f} V)",
          n > 300 and abs(k - 0.091) < tol_k and abs(b - 1.35) < tol_b, f"K {k}, bias {b}")
    for a in ("y", "z"):
        v = [x for _, _, x in timed_series(store, f"cases/2/perfect/gyro/{a}/vout")]
        m = sum(v) / len(v)
        sd = (sum((x - m) ** 2 for x in v) / len(v)) ** 0.5
        check(f"gyro {a} (no rate on the modal plant): bias 1.35 V, band-limited noise "
              f"(mean {m:.5f} V, std {1e3 * sd:.2f} mV vs {1e3 * sigma:.2f} mV closed form)",
              abs(m - 1.35) < 4 * sigma / len(v) ** 0.5 and abs(sd / sigma - 1) < 0.12)


def check_stage_pose(d):
    scene = reduced("stage.toml", d, seeds=1, cycles=10, averaged=5)
    out = os.path.join(d, "stage")
    run(scene, "--out", out)
    store = load_chunks(os.path.join(out, "run.rrd"))
    paths = entity_paths(store)
    expected = [f"cases/{c}/{u}/stage/pose/{a}" for c in ("1", "2", "3", "5")
                for u in ("none", "perfect", "timing_aware")
                for a in ("x", "y", "z", "rx", "ry", "rz")]
    missing = [e for e in expected if e not in paths]
    check("stage pose entity paths exist", not missing, f"missing {missing[:5]}")
    for c in ("1", "3"):
        got = scalar_series(store, f"cases/{c}/perfect/stage/pose/rx")
        want = trace_series(os.path.join(out, c, "trace_perfect.csv"), "x_true", kinds=("sample",))
        check(f"case {c} stage/pose/rx == trace.csv x_true at samples (bit-exact, {len(want)})",
              same_bits(got, want), f"{len(got)} recorded vs {len(want)}")
    check_stage_3d(d, store, 100.0, "default motion_scale")
    check_stage_scales(d)
    check_stage_rapier(d)


def static_rows(chunks, entity, component):
    """Rows holding `component` at `entity`: (static rows, timeline rows)."""
    st, tl = 0, 0
    for c in chunks:
        if c.entity_path != "/" + entity:
            continue
        rb = c.to_record_batch()
        if rb.schema.get_field_index(component) < 0:
            continue
        n = sum(1 for v in rb.column(rb.schema.get_field_index(component)).to_pylist() if v)
        if c.is_static:
            st += n
        else:
            tl += n
    return st, tl


def transforms(chunks, entity):
    """{tick: (translation, quaternion xyzw)} of an entity's Transform3D rows."""
    out = {}
    for c in chunks:
        if c.entity_path != "/" + entity or c.is_static:
            continue
        rb = c.to_record_batch()
        ticks = rb.column(rb.schema.get_field_index("tick")).to_pylist()
        tr = rb.column(rb.schema.get_field_index("Transform3D:translation")).to_pylist()
        qu = rb.column(rb.schema.get_field_index("Transform3D:quaternion")).to_pylist()
        for k, t, q in zip(ticks, tr, qu):
            out[int(k)] = (t[0], q[0])
    return out


def static_boxes(chunks, entity):
    """[(centre, half size, quaternion)] of an entity's static Boxes3D."""
    for c in chunks:
        if c.entity_path == "/" + entity and c.is_static:
            rb = c.to_record_batch()
            if rb.schema.get_field_index("Boxes3D:centers") < 0:
                continue
            col = lambda n: rb.column(rb.schema.get_field_index(n)).to_pylist()[0]
            return list(zip(col("Boxes3D:centers"), col("Boxes3D:half_sizes"), col("Boxes3D:quaternions")))
    return []


def rotvec(q):
    import math
    x, y, z, w = q
    s = math.sqrt(x * x + y * y + z * z)
    if s == 0.0:
        return [0.0, 0.0, 0.0]
    a = 2.0 * math.atan2(s, w)
    return [a * x / s, a * y / s, a * z / s]


def rotate(q, v):
    """Rotate v by the unit quaternion q = [x, y, z, w]."""
    x, y, z, w = q
    # v + 2 w (u x v) + 2 u x (u x v)
    u = (x, y, z)
    cross = lambda a, b: (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    t = [2 * c for c in cross(u, v)]
    ut = cross(u, t)
    return [v[i] + w * t[i] + ut[i] for i in range(3)]


def box_ends(b):
    """The two ends of a beam box along its own x axis (yaw about z)."""
    (cx, cy, cz), (hx, _, _), q = b
    d = rotate(q, (hx, 0.0, 0.0))
    return [cx - d[0], cy - d[1], cz - d[2]], [cx + d[0], cy + d[1], cz + d[2]]


def check_stage_3d(d, store, scale, label, coupled=False):
    """Platform Transform3D == scale x the recorded pose at every slow sample
    (coupled: an asymmetric stage, so translations and ry, rz are non-zero)."""
    geo = ["stage/geometry/frame", "stage/geometry/platform"] + [
        f"stage/geometry/leg{k}/segment{i}" for k in range(4) for i in range(3)]
    paths = entity_paths(store)
    missing = [e for e in geo if e not in paths]
    check(f"{label}: stage/geometry entity paths exist", not missing, f"missing {missing}")
    check(f"{label}: no modal stage/platform on a stage plant", "stage/platform" not in paths)
    once = [(e, static_rows(store, e, "Boxes3D:half_sizes")) for e in geo]
    bad = [(e, n) for e, n in once if n != (1, 0)]
    check(f"{label}: every part's boxes logged once, static", not bad, f"{bad[:3]}")
    moving = [e for e in geo[1:] if len(transforms(store, e)) == 0]
    check(f"{label}: platform and every leg segment move", not moving, f"static: {moving}")
    tf = transforms(store, "stage/geometry/platform")
    pose = {a: dict(scalar_series(store, f"cases/1/perfect/stage/pose/{a}"))
            for a in ("x", "y", "z", "rx", "ry", "rz")}
    # The last 5 averaged cycles x 20 samples of 50 ticks.
    want_ticks = list(range(5 * 1000 + 50, 10 * 1000 + 1, 50))
    check(f"{label}: platform transform at every slow sample of the averaged cycles",
          sorted(tf) == want_ticks, f"{len(tf)} transforms, first {sorted(tf)[:2]}")
    worst_r, worst_t, peak, peak_off, peak_t = 0.0, 0.0, 0.0, 0.0, 0.0
    for k in want_ticks:
        if k not in tf:
            continue
        t, q = tf[k]
        r = rotvec(q)
        for i, a in enumerate(("rx", "ry", "rz")):
            want = scale * pose[a][k]
            worst_r = max(worst_r, abs(r[i] - want) / (abs(want) + 1e-6))
            if a == "rx":
                peak = max(peak, abs(want))
            else:
                peak_off = max(peak_off, abs(want))
        for i, a in enumerate(("x", "y", "z")):
            want = scale * pose[a][k]
            worst_t = max(worst_t, abs(t[i] - want) / (abs(want) + 1e-12))
            peak_t = max(peak_t, abs(want))
    # f32: relative 6e-8 per component, a few roundings; the floors (1e-6 rad,
    # 1e-12 m) are far below the drawn motion (rx peak printed).
    check(f"{label}: platform rotation == {scale} x recorded (rx, ry, rz) "
          f"(peak drawn rx {peak:.4f} rad, ry/rz {peak_off:.1e} rad, worst rel. {worst_r:.1e})",
          worst_r < 1e-6 and peak > 1e-4 * scale and (not coupled or peak_off > 1e-6 * scale),
          f"worst {worst_r}, peak {peak}, off-axis {peak_off}")
    check(f"{label}: platform translation == {scale} x recorded (x, y, z) "
          f"(peak drawn {peak_t:.1e} m, worst rel. {worst_t:.1e})",
          worst_t < 1e-6 and (not coupled or peak_t > 1e-9 * scale), f"worst {worst_t}, peak {peak_t}")


def check_stage_joined(store):
    """At motion_scale 1: joint points shared by consecutive segments move alike."""
    worst, moved = 0.0, float("inf")
    for k in range(4):
        segs = [f"stage/geometry/leg{k}/segment{i}" for i in range(3)]
        tfs = [transforms(store, e) for e in segs]
        boxes = [static_boxes(store, e) for e in segs]
        for i in range(2):
            j = box_ends(boxes[i][-1])[1]
            j2 = box_ends(boxes[i + 1][0])[0]
            assert max(abs(a - b) for a, b in zip(j, j2)) < 1e-9, (k, i, j, j2)
            for tick in sorted(tfs[i])[::37]:
                p = []
                for tf in (tfs[i], tfs[i + 1]):
                    t, q = tf[tick]
                    r = rotate(q, j)
                    p.append([r[a] + t[a] for a in range(3)])
                worst = max(worst, max(abs(a - b) for a, b in zip(*p)))
                moved = max(0.0, min(moved, max(abs(a - b) for a, b in zip(p[0], j))))
    # f32 of positions ~3e-3 m: 2.3e-10 m per rounding; joints move ~1e-6 m.
    check(f"leg segments stay joined at motion_scale 1 (worst gap {worst:.1e} m, "
          f"smallest joint motion {moved:.1e} m)", worst < 2e-9 and moved > 20 * worst,
          f"gap {worst}, moved {moved}")


# Largest gap of rapier's leg-to-platform impulse joints per their peak
# motion, measured by twin_mechanics' `true_bodies_stay_joined` (1.10e-3 on a
# 20 V rx step; bound with a 2x margin, the same constant there).
RAPIER_CLOSURE_GAP_PER_MOTION = 2e-3
# f32 of positions ~3e-3 m: 2.3e-10 m per rounding, a few roundings per point.
F32_POINT_M = 2e-9


def check_stage_rapier(d):
    """The rapier plant at motion_scale 1: every leg body moves from rapier's
    true pose at every slow sample of the window, and the legs stay joined to
    each other (multibody joints: f32 rounding only) and to the platform
    (impulse joints: rounding + rapier's measured closure error)."""
    scene = reduced("stage.toml", d, seeds=1, cycles=4, averaged=2)
    out = os.path.join(d, "stage_rapier")
    # A tick of 10 us = one rapier step (stage.rapier.step_s).
    run(scene, "--out", out, "--set", "stage.plant=rapier", "--set", "timing.sample_period_s=50e-6",
        "--set", "timing.ticks_per_sample=5", "--set", "record.motion_scale=1")
    store = load_chunks(os.path.join(out, "run.rrd"))
    segs = [[f"stage/geometry/leg{k}/segment{i}" for i in range(3)] for k in range(4)]
    # The last 2 averaged cycles x 20 samples of 5 ticks.
    want_ticks = list(range(2 * 100 + 5, 4 * 100 + 1, 5))
    tfs = {e: transforms(store, e) for leg in segs for e in leg}
    tfs["stage/geometry/platform"] = transforms(store, "stage/geometry/platform")
    bad = [(e, len(tf)) for e, tf in tfs.items() if sorted(tf) != want_ticks]
    check(f"rapier: platform and every leg segment have a transform at each of the "
          f"{len(want_ticks)} slow samples of the window", not bad, f"{bad[:3]}")
    if bad:
        return
    # Not the linearised drawing: there every leg body's rotation vector is
    # its static shape times the platform pose, a linear map (to f32: ~1e-7
    # relative residual of a least-squares fit over the window); rapier's
    # legs have their own dynamics (fitted residual measured 3-16 %).
    import numpy as np
    ticks = want_ticks
    plat = tfs["stage/geometry/platform"]
    x = np.array([list(plat[t][0]) + rotvec(plat[t][1]) for t in ticks])
    fit = float("inf")
    for e in (e for leg in segs for e in leg):
        y = np.array([rotvec(tfs[e][t][1]) for t in ticks])
        c, *_ = np.linalg.lstsq(x, y, rcond=None)
        fit = min(fit, float(np.linalg.norm(y - x @ c) / np.linalg.norm(y)))
    check(f"rapier: leg rotations are not a linear map of the platform pose (least relative "
          f"residual of a linear fit {fit:.1e}; linearised legs: ~1e-7)", fit > 1e-4, f"{fit}")
    pbox = static_boxes(store, "stage/geometry/platform")
    chain, closure, moved, swing = 0.0, 0.0, float("inf"), 0.0
    for k in range(4):
        boxes = [static_boxes(store, e) for e in segs[k]]
        # (body 1, body 2, joint point at rest): consecutive segments share the
        # end of the first's last box; the last meets the platform at the
        # start of the platform's stub box 2 + k.
        joints = [(segs[k][i], segs[k][i + 1], box_ends(boxes[i][-1])[1]) for i in range(2)]
        j = box_ends(pbox[2 + k])[0]
        assert max(abs(a - b) for a, b in zip(j, box_ends(boxes[2][-1])[1])) < 1e-9, (k, j)
        joints.append((segs[k][2], "stage/geometry/platform", j))
        for b1, b2, j in joints:
            peak = 0.0
            for tick in want_ticks:
                p = []
                for e in (b1, b2):
                    t, q = tfs[e][tick]
                    r = rotate(q, j)
                    p.append([r[a] + t[a] for a in range(3)])
                gap = max(abs(a - b) for a, b in zip(*p))
                peak = max(peak, max(abs(a - b) for a, b in zip(p[0], j)))
                if b2.endswith("platform"):
                    closure = max(closure, gap)
                else:
                    chain = max(chain, gap)
            moved = min(moved, peak)
            if b2.endswith("platform"):
                swing = max(swing, peak)
    check(f"rapier: leg segments stay joined at motion_scale 1 (worst gap {chain:.1e} m, "
          f"every joint moves up to >= {moved:.1e} m)", chain < F32_POINT_M and moved > 20 * F32_POINT_M,
          f"gap {chain}, moved {moved}")
    tol = F32_POINT_M + RAPIER_CLOSURE_GAP_PER_MOTION * swing
    check(f"rapier: legs stay joined to the platform (worst gap {closure:.1e} m <= {tol:.1e} m: "
          f"f32 + {RAPIER_CLOSURE_GAP_PER_MOTION} x peak motion {swing:.1e} m)", closure < tol,
          f"gap {closure}, tolerance {tol}")


def check_stage_scales(d):
    for scale in (7.0, 1.0):
        text = open(os.path.join(d, "stage.toml")).read()
        # 7: leg 0 10 % stiffer, so every axis moves (translations included).
        stage = "[stage]\nleg_stiffness_scale = [1.1, 1.0, 1.0, 1.0]\n" if scale == 7.0 else "[stage]\n"
        text = text.replace("[stage]\n", f"[record]\nmotion_scale = {scale}\n\n{stage}", 1)
        p = os.path.join(d, f"stage_scale{scale}.toml")
        open(p, "w").write(text)
        out = os.path.join(d, f"stage_scale{scale}")
        run(p, "--out", out)
        store = load_chunks(os.path.join(out, "run.rrd"))
        if scale == 1.0:
            check_stage_joined(store)
        else:
            check_stage_3d(d, store, scale, f"motion_scale {scale}, leg 0 stiffer", coupled=True)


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


def trace_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def text_rows(chunks, entity, component):
    """[(tick or None for static, text)] of a text entity."""
    out = []
    for c in chunks:
        if c.entity_path != "/" + entity:
            continue
        rb = c.to_record_batch()
        i = rb.schema.get_field_index(component)
        if i < 0:
            continue
        ticks = ([None] * rb.num_rows if c.is_static
                 else rb.column(rb.schema.get_field_index("tick")).to_pylist())
        for k, v in zip(ticks, rb.column(i).to_pylist()):
            for x in v or []:
                out.append((None if k is None else int(k), x))
    return out


def check_derived_values(store, out, scene, stdout):
    """Every documented value that is not a trace column, recomputed from the
    trace CSV (the other output path) and compared bit for bit: the errors,
    the sigma band, the events and their log, the input, the ILC iteration,
    and the results table against the printed one."""
    import math
    text = open(scene).read()
    spc = int(re.search(r"^samples_per_cycle = (\d+)", text, re.M).group(1))
    tps = int(re.search(r"^ticks_per_sample = (\d+)", text, re.M).group(1))
    for case in ["1", "2", "3", "5"]:
        for u in ["none", "perfect", "timing_aware"]:
            p = f"cases/{case}/{u}"
            rows = trace_rows(os.path.join(out, case, f"trace_{u}.csv"))
            f = lambda r, k: float(r[k])
            tag = f"case {case} {u}"
            for ent, est in (("error/rate", "v_est"), ("error/rate_smoothed", "v_smooth")):
                want = [(int(r["tick"]), f(r, est) - f(r, "v_true")) for r in rows]
                got = scalar_series(store, f"{p}/axis/rx/{ent}")
                check(f"{tag} {ent} == {est} - v_true (bit-exact, {len(want)})", same_bits(got, want),
                      f"{len(got)} recorded vs {len(want)}")
            want = []
            for r in rows:
                s = math.sqrt(max(f(r, "p22"), 0.0))
                want += [(int(r["tick"]), s), (int(r["tick"]), -s)]
            got = scalar_series(store, f"{p}/axis/rx/sigma/rate")
            check(f"{tag} sigma/rate == +-sqrt(p22) (bit-exact, {len(want)})", same_bits(got, want),
                  f"{len(got)} recorded vs {len(want)}")
            samples = [r for r in rows if r["kind"] == "sample"]
            want = [(int(r["tick"]), f(r, "u")) for r in samples]
            got = scalar_series(store, f"{p}/control/rx/u")
            check(f"{tag} control/rx/u == trace u (bit-exact, {len(want)})", same_bits(got, want))
            events = [r for r in rows if r["kind"] == "event"]
            if u == "none":
                check(f"{tag}: no events without a threshold update",
                      not events and not scalar_series(store, f"{p}/events/threshold"))
                continue
            want = [(int(r["tick"]), f(r, "y")) for r in events]
            got = scalar_series(store, f"{p}/events/threshold")
            check(f"{tag} events/threshold at their ticks with their levels ({len(want)})",
                  len(want) > 0 and same_bits(got, want), f"{len(got)} recorded vs {len(want)}")
            logs = text_rows(store, f"{p}/events/log", "TextLog:text")
            parsed = []
            for k, line in logs:
                m = re.fullmatch(r"sensor (\d+) (rising|falling) level (\S+) rad", line)
                parsed.append(m and (k, m.group(1), 1 if m.group(2) == "rising" else -1, float(m.group(3)).hex()))
            want = [(int(r["tick"]), r["sensor"], int(r["direction"]), f(r, "y").hex()) for r in events]
            check(f"{tag} events/log: sensor, direction and level at each event tick ({len(want)})",
                  sorted(parsed, key=str) == sorted(want, key=str), f"{logs[:2]} vs {want[:2]}")
            # The ILC case (5): the iteration at each period start, k // (N_s N).
            it = f"{p}/control/ilc/iteration"
            got = scalar_series(store, it)
            if case == "5":
                per = spc * tps
                want = [(int(r["tick"]), float(int(r["tick"]) // per)) for r in samples
                        if int(r["tick"]) % per == 0]
                check(f"{tag} control/ilc/iteration == completed periods ({len(want)})",
                      len(want) > 0 and same_bits(got, want), f"{got[:3]} vs {want[:3]}")
            else:
                check(f"{tag}: no ILC iteration without ILC", not got)
    # The recorded table is the printed one (stdout up to the run line).
    table = stdout[:re.search(r"^\d+ seeds \(\+\d+ held-out\)", stdout, re.M).start()]
    name = re.search(r'^name = "([^"]+)"', text, re.M).group(1)
    want = f"# {name}\n\nrecorded seed 0\n\n```\n{table}```\n"
    docs = text_rows(store, "results/table", "TextDocument:text")
    check("results/table == the printed table (one static document)",
          len(docs) == 1 and docs[0] == (None, want) and "|" in table,
          f"{len(docs)} documents; {docs[0][1][:200] if docs else ''!r} vs {want[:200]!r}")


def main():
    with tempfile.TemporaryDirectory() as d:
        scene = small_scene(d)
        a = os.path.join(d, "a")
        first = run(scene, "--out", a)
        rrd = os.path.join(a, "run.rrd")
        check("default run writes OUT/run.rrd", os.path.getsize(rrd) > 0)
        store = load_chunks(rrd)
        paths = entity_paths(store)
        expected = ["stage/platform", "results/table"]
        for case in ["1", "2", "3", "5"]:
            for u in ["none", "perfect", "timing_aware"]:
                p = f"cases/{case}/{u}"
                expected += [f"{p}/axis/rx/{w}/{q}" for w in ("truth", "estimate", "smoothed") for q in ("angle", "rate")]
                expected += [f"{p}/axis/rx/error/rate", f"{p}/axis/rx/error/rate_smoothed", f"{p}/axis/rx/sigma/rate",
                             f"{p}/sensors/analog/rx", f"{p}/control/rx/u"]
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
        check_derived_values(store, a, scene, first.stdout)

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
        check_sensors(d)
        check_integrating_gyro_noise(d)
        check_stage_pose(d)
    print(f"{len(PASSED)} passed, {len(FAILED)} failed")
    sys.exit(1 if FAILED else 0)


if __name__ == "__main__":
    main()
