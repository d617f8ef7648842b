#!/usr/bin/env bash
# tests/snapshot_cmp.sh A B: compare two snapshots written by tests/snapshot.sh.
# Output paths (each snapshot's own folder) are masked, and a file whose only
# differences are wall-clock figures ("0.70 s", "3.3 M rows/s") counts apart.
# Prints every file that differs otherwise, and a count line.
set -u
A=$(readlink -f "$1"); B=$(readlink -f "$2"); bad=0; timing=0; same=0
norm() { sed -E "s#$2#OUT#g; s#[0-9]+(\.[0-9]+)? ?(s|ms|µs|M rows/s|M scalars/s|x)\b#T#g; s#[0-9.]+ M input rows/s#T#g" "$1"; }
while IFS= read -r f; do
  rel=${f#"$A"/}
  if [ ! -e "$B/$rel" ]; then echo "MISSING in B: $rel"; bad=$((bad+1)); continue; fi
  if cmp -s "$f" "$B/$rel"; then same=$((same+1)); continue; fi
  if diff -q <(norm "$f" "$A") <(norm "$B/$rel" "$B") >/dev/null; then timing=$((timing+1)); continue; fi
  echo "DIFF: $rel"; bad=$((bad+1))
done < <(find "$A" -type f | sort)
while IFS= read -r f; do rel=${f#"$B"/}; [ -e "$A/$rel" ] || { echo "EXTRA in B: $rel"; bad=$((bad+1)); }; done < <(find "$B" -type f | sort)
echo "identical: $same, differing only in paths/timings: $timing, different: $bad"
