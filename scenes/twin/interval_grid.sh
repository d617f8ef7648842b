#!/usr/bin/env bash
# The README's interval-calibration table: true K error against record length
# for every calibration method, over a grid of scene settings.
#   scenes/twin/interval_grid.sh BIN OUT [SEEDS [CONFIG...]]
# (CONFIG...: run only these configurations, by name; default all.)
# Every point is its own run of `metrics.cycles = T · 1000` drive periods with
# `calibration.record_s = [T]` (independent runs per length), SEEDS main seeds
# (default 15) plus as many held-out ones: the interval rows use all 2·SEEDS.
# Each configuration writes OUT/<config>/T<T>/calibration_record.{csv,png};
# OUT/grid.csv concatenates the CSVs with the configuration's name in front. A reduced grid (see scenes/twin/README.md):
# the 10 MHz clock, the linearised and the rapier plants on fewer lengths.
set -euo pipefail
BIN=${1:?usage: interval_grid.sh BIN OUT [SEEDS]}
OUT=${2:?usage: interval_grid.sh BIN OUT [SEEDS]}
SEEDS=${3:-15}
shift 2; [ $# -gt 0 ] && shift
ONLY=("$@")
mkdir -p "$OUT"
QUIET=(--set disturbance.random_fraction=0.0 --set disturbance.periodic_fraction=0.0 --set plant.hysteresis_fraction=0.0)
WIDE=(--set 'thresholds.levels_rad=[0.0017453292519943296,0.015707963267948967]')
IDEAL=(--set 'thresholds.sensor="ideal"')
TEN=(--set timing.ticks_per_sample=500)
one() { # name scene seeds lengths... -- overrides...
  local name=$1 scene=$2 seeds=$3; shift 3
  if [ ${#ONLY[@]} -gt 0 ] && [[ ! " ${ONLY[*]} " == *" $name "* ]]; then return 0; fi
  local lengths=()
  while [ "$1" != "--" ]; do lengths+=("$1"); shift; done
  shift
  for t in "${lengths[@]}"; do
    local cycles; cycles=$(python3 -c "print(round($t*1000))")
    local dir="$OUT/$name/T$t"
    mkdir -p "$OUT/$name"
    "$BIN" run "$scene" --no-record --out "$dir" --seeds "$seeds" \
      --set 'thresholds.updates=["timing_aware"]' \
      --set metrics.cycles="$cycles" --set "calibration.record_s=[$t]" "$@" > "$dir.txt" 2>&1 \
      || { echo "FAILED: $name T=$t (see $dir.txt)"; continue; }
    echo "$name T=$t: $(grep -E ' intervals +estimate ' "$dir.txt" | head -n 1)"
  done
}
C=scenes/twin/calibrate.toml
S=scenes/twin/calibrate_stage.toml
L="0.1 0.3 1 3"
one cap_dist   $C "$SEEDS" $L -- 
one ideal_dist $C "$SEEDS" $L -- "${IDEAL[@]}"
one cap_quiet  $C "$SEEDS" $L -- "${QUIET[@]}"
one ideal_quiet $C "$SEEDS" $L -- "${IDEAL[@]}" "${QUIET[@]}"
one ideal_wide $C "$SEEDS" $L -- "${IDEAL[@]}" "${WIDE[@]}"
one cap_wide   $C "$SEEDS" $L -- "${WIDE[@]}"
one ideal_10mhz $C "$SEEDS" 0.1 0.3 -- "${IDEAL[@]}" "${TEN[@]}"
# 10 MHz, 1 s: 8 + 8 seeds only (ten times the ticks of a 1 MHz run).
one ideal_10mhz_1s $C 8 1 -- "${IDEAL[@]}" "${TEN[@]}"
# The stage scene as is (S_xy = 2 % and a stiffer leg: the cross-axis rate is a true
# calibration error, docs/calibration.md), then without the cross-axis sensitivity.
one lin_ideal  $S "$SEEDS" 0.1 0.3 1 -- "${IDEAL[@]}" --set 'stage.plant="linearised"'
NOX=(--set 'gyro.cross_axis=[[0.0,0.0,0.0],[0.0,0.0,0.0],[0.0,0.0,0.0]]')
one lin_ideal_nox $S "$SEEDS" 0.1 0.3 -- "${IDEAL[@]}" "${NOX[@]}" --set 'stage.plant="linearised"'
# Rapier needs a tick that is a whole number of its 10 us steps: a 100 kHz threshold
# clock, 4 + 4 seeds, against the linearised stage at the same tick.
R10=(--set timing.sample_period_s=50e-6 --set timing.ticks_per_sample=5)
one rapier_ideal $S 4 0.1 -- "${IDEAL[@]}" "${NOX[@]}" "${R10[@]}" --set 'stage.plant="rapier"'
one lin_ideal_10us $S 4 0.1 -- "${IDEAL[@]}" "${NOX[@]}" "${R10[@]}" --set 'stage.plant="linearised"'
[ ${#ONLY[@]} -gt 0 ] && exit 0
first=1
for f in $(find "$OUT" -name calibration_record.csv | sort); do
  c=$(basename "$(dirname "$(dirname "$f")")")
  if [ $first = 1 ]; then echo "config,$(head -n 1 "$f")" > "$OUT/grid.csv.tmp"; first=0; fi
  tail -n +2 "$f" | sed "s/^/$c,/" >> "$OUT/grid.csv.tmp"
done
mv "$OUT/grid.csv.tmp" "$OUT/grid.csv"
echo "wrote $OUT/grid.csv (table: python3 scenes/twin/interval_table.py $OUT/grid.csv)"
