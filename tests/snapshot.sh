#!/usr/bin/env bash
# tests/snapshot.sh BIN OUT: run every scene (with --no-record) and every
# subcommand of the twin binary BIN with fixed arguments, outputs under OUT.
# For a change that only moves code: snapshot the binary of the commit before
# and after (build each with `cargo build --release --bin twin`), then compare
# with tests/snapshot_cmp.sh OUT_BEFORE OUT_AFTER: every file must be identical
# but for output paths and wall-clock lines (recorded.stdout also prints the
# .rrd's byte size, which varies between runs of one binary). Run from the
# repository root (or set REPO). Takes about a minute.
set -u
BIN=$(readlink -f "$1"); OUT=$2
REPO=${REPO:-$(pwd)}
mkdir -p "$OUT"
cd "$REPO"
run() { name=$1; shift; "$BIN" "$@" > "$OUT/$name.stdout" 2> "$OUT/$name.stderr"; echo $? > "$OUT/$name.rc"; }
for f in scenes/paper/*.toml scenes/experiment/*.toml scenes/twin/*.toml; do
  n=$(echo "$f" | tr '/' '_' | sed 's/.toml$//')
  extra=()
  case "$f" in
    *sixaxis_rapier*|*calibrate_stage*|*prototype*|*stage.toml|*coupling*) extra=(--seeds ${SLOW_SEEDS:-2});;
  esac
  run "$n" run "$f" --no-record --out "$OUT/$n" "${extra[@]}"
done
# lab: export a reduced table1 recording, estimate it, synthetic recording, identify
run export run scenes/paper/table1.toml --no-record --seeds 1 --set metrics.cycles=20 --set metrics.averaged_cycles=5 --out "$OUT/export_run" --export-recording "$OUT/export"
for d in "$OUT"/export/*/*/; do
  rel=$(echo "${d#$OUT/export/}" | tr '/' '_')
  run "estimate_$rel" estimate --analog "$d/analog.csv" --events "$d/events.csv" --model "$d/model.toml" --out "$OUT/estimate_$rel"
done
run labrec lab-recording --rows 200000 --out "$OUT/labrec" --seed 3
run labest estimate --analog "$OUT/labrec/analog.csv" --events "$OUT/labrec/events.csv" --model "$OUT/labrec/model.toml" --out "$OUT/labest"
run labest_notrace estimate --analog "$OUT/labrec/analog.csv" --events "$OUT/labrec/events.csv" --model "$OUT/labrec/model.toml" --out "$OUT/labest_nt" --no-trace
run modes modes scenes/twin/stage.toml --json "$OUT/modes.json"
run modes_proto modes scenes/twin/prototype.toml --json "$OUT/modes_proto.json"
run electrodes electrodes scenes/twin/calibrate.toml --json "$OUT/electrodes.json" --points 201
# a recorded run for rrd_check (kept separately)
"$BIN" run scenes/paper/table1.toml --seeds 2 --out "$OUT/recorded" > "$OUT/recorded.stdout" 2>&1
rm -f "$OUT/recorded/run.rrd"
echo "snap done: $OUT"
