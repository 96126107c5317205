#!/usr/bin/env bash
# Train a tuning round from a clean worktree of HEAD while this checkout stays free for editing, and
# commit each finished run's record here as it lands (results/tuning/runs/<run>/ and index.csv).
#
#   scripts/tuning_in_worktree.sh ROUND        # worktree /tmp/uarl-tune-<checkout>-ROUND at HEAD; tuning there; sync here
#
# The worktree uses this checkout's build folder (UARL_BUILD), so an interrupted run resumes from its
# checkpoint. A record is copied to a staging name, verified (every file as its manifest lists), then
# renamed: a killed copy never leaves a half record under a final name. One runner per round (a lock).
set -euo pipefail
round=${1:?usage: $0 ROUND}
main=$(cd "$(dirname "$0")/.." && pwd)
py=$main/.venv/bin/python
tag=$(printf %s "$main" | sha1sum | cut -c1-8)  # this checkout's: two checkouts never share a lock, log or worktree
src=/tmp/uarl-tune-$tag-$round
cd "$main"
[ -f "results/tuning/rounds/$round.yaml" ] || { echo "$0: round=$round: no results/tuning/rounds/$round.yaml" >&2; exit 2; }
exec 9>"$src.lock"
flock -n 9 || { echo "$0: round $round is being trained by another runner (pid $(cat "$src.pid" 2>/dev/null))" >&2; exit 2; }
echo $$ > "$src.pid"
git worktree remove --force "$src" 2>/dev/null || rm -rf "$src"
git worktree add -f --detach "$src" HEAD >/dev/null 2>&1
log=$src.log
# fd 9 (the lock) closed in the training: the lock dies with this runner, not with an orphaned child
(exec 9>&-; cd "$src" && PYTHONPATH="$src" UARL_BUILD="$main/build" "$py" -m uarl.procedures.tuning run "$round" > "$log" 2>&1; echo $? > "$log.rc") &
train=$!
echo "training round $round in $src (log $log)"

sync_records() {
  local new=()
  for d in "$src"/results/tuning/runs/*/; do
    [ -f "$d/manifest.json" ] || continue
    n=$(basename "$d")
    [ -d "results/tuning/runs/$n" ] && continue
    rm -rf "results/tuning/runs/.$n.partial"
    cp -r "$d" "results/tuning/runs/.$n.partial"
    if PYTHONPATH="$main" "$py" -c "import sys; from pathlib import Path; from uarl import records; records.verify(Path(sys.argv[1]), sys.argv[2])" \
        "results/tuning/runs/.$n.partial" "${n##*-}"; then
      mv "results/tuning/runs/.$n.partial" "results/tuning/runs/$n" && new+=("$n")
    else echo "$(date -u +%FT%TZ) $n does not verify: not committed" >&2; rm -rf "results/tuning/runs/.$n.partial"; fi
  done
  if [ ${#new[@]} -gt 0 ]; then
    # the committed index lists recorded runs only (the worktree's also lists those still to train)
    PYTHONPATH="$main" "$py" - "$src/results/tuning/index.csv" results/tuning/index.csv <<'PY'
import sys
from pathlib import Path

import pandas as pd

src, dst = pd.read_csv(sys.argv[1]), Path(sys.argv[2])
old = pd.read_csv(dst) if dst.exists() else src.iloc[:0]
recorded = src[[(Path("results/tuning/runs") / r / "manifest.json").exists() for r in src["run"]]]
new = pd.concat([old, recorded], ignore_index=True).drop_duplicates(["round", "config", "seed", "run"])
tmp = dst.with_name(".index.csv.partial")
new.to_csv(tmp, index=False)
tmp.replace(dst)
PY
    git add results/tuning/runs results/tuning/index.csv
    git commit -q -m "Tuning ($round): ${new[*]} recorded" -- results/tuning/runs results/tuning/index.csv
    echo "$(date -u +%FT%TZ) committed ${new[*]}"
  fi
}

while kill -0 $train 2>/dev/null; do sync_records; sleep 30; done
sync_records
rc=$(cat "$log.rc" 2>/dev/null || echo "?")
if [ "$rc" != 0 ]; then echo "$(date -u +%FT%TZ) training of round $round stopped with status $rc: $(tail -1 "$log")" >&2; exit 1; fi
echo "$(date -u +%FT%TZ) round $round done"
