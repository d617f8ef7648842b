#!/usr/bin/env bash
# Regenerate the baselines `twin check` tests against (tests/check.rs,
# tests/faults.sh; docs/regression.md). Run after a change that is meant to
# alter results (e.g. a new default gyro model in scenes/twin/calibrate.toml),
# review the diff of the printed tables, and commit the new files.
#
#   tests/baselines/regenerate.sh [BIN]     (BIN defaults to target/release/twin)
#
# Seed counts: enough for the paired check to flag the injected faults of
# tests/faults.sh, small enough that tests/check.rs runs in well under two
# minutes on two cores (docs/regression.md, "Seed counts").
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${1:-target/release/twin}
B=tests/baselines
# TWIN_GIT_COMMIT is read at build time; the baselines record what the binary knows.
"$BIN" baseline scenes/paper/table1.toml --seeds 60 --out "$B/table1.json"
# Table I on a 2-tick threshold clock (timing.ticks_per_sample = 2), where the
# timing-aware update matters (with the paper's 50 ticks it hardly does).
"$BIN" baseline scenes/paper/table1.toml --seeds 30 --set timing.ticks_per_sample=2 --out "$B/table1_coarse.json"
"$BIN" baseline scenes/twin/calibrate.toml --seeds 45 --out "$B/calibrate.json"
"$BIN" baseline scenes/twin/stage.toml --seeds 30 --out "$B/stage.json"
"$BIN" baseline scenes/twin/sixaxis.toml --seeds 16 --out "$B/sixaxis.json"
# Table I on the batched engine (--engine cpu: the 2-state rows of cases 1-3),
# 1000 + 1000 seeds in ~10 s: the seed count that gives the power target of
# docs/regression.md ("Seed counts"; tests/check.rs measures it).
"$BIN" baseline scenes/paper/table1.toml --engine cpu --seeds 1000 --out "$B/table1_batched.json"
# calibrate with a 10 kHz gyro clock: there linear interpolation of the gyro
# (a [fault]) is a large degradation; at the scene's 40 kHz it shrinks the
# readings by ~(ωh)²/12 = 2e-3 and partly cancels an opposite bias.
"$BIN" baseline scenes/twin/calibrate.toml --seeds 15 --set gyro.sample_rate_hz=10000.0 --out "$B/calibrate_gyro10k.json"
