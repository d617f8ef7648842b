#!/usr/bin/env bash
# Injected faults that `twin check` must flag against the committed baselines
# (docs/regression.md, "Injected faults"). Each line: the fault, the baseline,
# the exit code (1 = regression, required), the failing comparisons and the
# smallest p value. Exits 1 if any fault is not flagged.
#
#   tests/faults.sh [BIN]      (BIN defaults to target/release/twin)
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/twin}
B=tests/baselines
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
missed=0
# fault name | baseline | extra arguments (the baseline's own overrides are added)
faults=(
  "timing-aware update replaced by perfect|table1_coarse|--set fault.timing_aware_as_perfect=true"
  "smoother gain off by 10 %|table1|--set fault.smoother_gain_scale=1.1"
  "rising crossings ignored|table1|--set fault.ignored_direction=\"rising\""
  "Q 10x too large (input noise x sqrt 10)|table1|--set filter.input_noise_fraction=0.06324555320336758"
  "Q 10x too small (input noise / sqrt 10)|table1|--set filter.input_noise_fraction=0.006324555320336758"
  "linear gyro interpolation, 10 kHz gyro|calibrate_gyro10k|--set fault.gyro_linear_interpolation=true"
  "linear gyro interpolation|calibrate|--set fault.gyro_linear_interpolation=true"
  "analog noise 1.5x (0.17 -> 0.255)|table1|--set analog.noise_fraction=0.255"
  "Q 10x too large, batched engine|table1_batched|--set filter.input_noise_fraction=0.06324555320336758"
  "Q 10x too small, batched engine|table1_batched|--set filter.input_noise_fraction=0.006324555320336758"
  "analog noise 1.5x, batched engine|table1_batched|--set analog.noise_fraction=0.255"
  "analog noise 1.1x, batched engine|table1_batched|--set analog.noise_fraction=0.187"
)
printf '%-44s %-14s %3s %8s %10s\n' fault baseline rc failing min_p
for f in "${faults[@]}"; do
  IFS='|' read -r name base extra <<<"$f"
  file=$B/$base.json
  scene=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["scene_file"])' "$file")
  own=$(python3 -c 'import json,sys; print(" ".join("--set "+o for o in json.load(open(sys.argv[1]))["overrides"]))' "$file")
  # shellcheck disable=SC2086
  "$BIN" check "$scene" --baseline "$file" $own $extra --json "$OUT/c.json" >"$OUT/log" 2>&1
  rc=$?
  read -r failing minp < <(python3 -c '
import json,sys
r=json.load(open(sys.argv[1]))["report"]
ps=[c["p"] for c in r["rows"] if c["verdict"] in ("pass","regression","changed")]
print(r["failures"], "%.2e" % min(ps) if ps else "nan")' "$OUT/c.json" 2>/dev/null || echo "? ?")
  printf '%-44s %-14s %3s %8s %10s\n' "$name" "$base" "$rc" "$failing" "$minp"
  if [ "$rc" != 1 ]; then missed=1; tail -5 "$OUT/log"; fi
done
exit $missed
