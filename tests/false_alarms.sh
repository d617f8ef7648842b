#!/usr/bin/env bash
# False alarms of `twin check` on fresh seeds (docs/regression.md): the same
# code re-run N times with base_seed = 1..N against every committed baseline
# (Welch's test; held-out metrics only where both runs chose the same
# phases). Prints one line per run and the count of runs that failed.
#
#   tests/false_alarms.sh [N] [BIN]     (N defaults to 20)
#   BASELINES="table1 stage" tests/false_alarms.sh   (a subset, in that order)
set -uo pipefail
cd "$(dirname "$0")/.."
N=${1:-20}
BIN=${2:-target/release/twin}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
alarms=0
runs=0
names=${BASELINES:-$(cd tests/baselines && ls *.json | sed 's/\.json$//')}
for name in $names; do
  file=tests/baselines/$name.json
  scene=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["scene_file"])' "$file")
  own=$(python3 -c 'import json,sys; print(" ".join("--set "+o for o in json.load(open(sys.argv[1]))["overrides"]))' "$file")
  for k in $(seq 1 "$N"); do
    # shellcheck disable=SC2086
    "$BIN" check "$scene" --baseline "$file" $own --set base_seed=$k --json "$OUT/c.json" >"$OUT/log" 2>&1
    rc=$?
    runs=$((runs + 1))
    summary=$(python3 -c '
import json,sys
r=json.load(open(sys.argv[1]))["report"]
ps=[c["p"] for c in r["rows"] if c["verdict"] in ("pass","regression")]
sk=sum(1 for c in r["rows"] if c["verdict"]=="skipped")
print("tested %d skipped %d failing %d min_p %.2e holm_min %.2e" % (r["tested"], sk, r["failures"], min(ps), r["alpha"]/max(r["tested"],1)))' "$OUT/c.json" 2>/dev/null || echo "no report")
    echo "$(basename "$file" .json) base_seed=$k rc=$rc $summary"
    if [ "$rc" != 0 ]; then alarms=$((alarms + 1)); fi
  done
done
echo "false alarms: $alarms of $runs runs"
[ "$alarms" = 0 ]
