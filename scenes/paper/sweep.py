#!/usr/bin/env python3
"""Sensitivity of Table I to the parameters the paper omits.

Runs `twin run scenes/paper/table1.toml --set KEY=VALUE` for each setting and
prints, per setting, the smoother's best / held-out best error [ppm] for
cases 2 and 5 without and with (perfect, timing-aware) thresholds.
Usage: python3 scenes/paper/sweep.py [--seeds N] [--twin PATH]
"""
import argparse, json, subprocess, sys, tempfile, os

SETTINGS = [
    [],
    ["plant.hysteresis_fraction=0.0"],
    ["plant.hysteresis_fraction=0.003"],
    ["disturbance.periodic_fraction=0.0"],
    ["filter.input_noise_fraction=0.01"],
    ["filter.input_noise_fraction=0.05"],
    ["filter.input_noise_fraction=0.1"],
    ["timing.ticks_per_sample=10"],
    ["timing.ticks_per_sample=200"],
    ["reference.samples_per_cycle=40"],
    ["reference.samples_per_cycle=100"],
    ["analog.noise_fraction=0.05"],
]

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=15)
    ap.add_argument("--twin", default="target/release/twin")
    a = ap.parse_args()
    print(f"{'setting':<36} {'case':<4} {'estimator':<9} " + " ".join(f"{u:>22}" for u in ["none", "perfect", "timing_aware"]))
    print(f"{'':<36} {'':<4} {'':<9} " + " ".join(f"{'best / held-out':>22}" for _ in range(3)))
    for setting in SETTINGS:
        with tempfile.TemporaryDirectory() as d:
            cmd = [a.twin, "run", "scenes/paper/table1.toml", "--out", d, "--seeds", str(a.seeds)]
            for s in setting:
                cmd += ["--set", s]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            rows = json.load(open(os.path.join(d, "summary.json")))["rows"]
        for case in ["1", "2", "3", "5"]:
            for est in ["filter", "smoother"]:
                cells = []
                for u in ["none", "perfect", "timing_aware"]:
                    r = [r for r in rows if r["case"] == case and r["update"] == u and r["estimator"] == est]
                    cells.append(f"{r[0]['best_ppm']:>10.0f} / {r[0]['heldout_best_ppm']:>9.0f}" if r else f"{'-':>22}")
                print(f"{' '.join(setting) or 'defaults':<36} {case:<4} {est:<9} " + " ".join(cells))
        sys.stdout.flush()

if __name__ == "__main__":
    main()
