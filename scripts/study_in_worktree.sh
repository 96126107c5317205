#!/usr/bin/env bash
# Train a publishing profile's runs from a clean worktree of HEAD while this checkout stays free for
# editing, and commit every finished run's record here as it lands (records, inputs.json, the README's
# progress; for the lead profile also figures/competence.*, refreshed by 08 from a clean worktree).
#
#   scripts/study_in_worktree.sh start paper       # worktree $RUNNER_TMP/paper at HEAD, 05_train there, then sync
#   scripts/study_in_worktree.sh sync paper [DIR]  # only the sync loop (the runs already training in DIR)
#
# The worktree uses this checkout's build folder (UARL_BUILD): its IL networks, calibration and the runs'
# checkpoints, so an interrupted run resumes. Never move or rename build/ while runs train from it.
# Its lock, logs and worktrees are this checkout's (UARL_RUNNER_TMP, by default /tmp/uarl-runner-<hash of the
# checkout's path>): two checkouts on one machine never share them, and the tests use their own.
set -euo pipefail
cmd=${1:?usage: $0 start|sync PROFILE [WORKTREE]}
profile=${2:?usage: $0 start|sync PROFILE [WORKTREE]}
main=$(cd "$(dirname "$0")/.." && pwd)
tmp=${UARL_RUNNER_TMP:-/tmp/uarl-runner-$(printf %s "$main" | sha1sum | cut -c1-8)}
mkdir -p "$tmp"
src=${3:-$tmp/$profile}
py=$main/.venv/bin/python
cd "$main"
[ -f "params/$profile.yaml" ] || { echo "$0: profile=$profile: no params/$profile.yaml" >&2; exit 2; }
publishing=$(PYTHONPATH="$main" "$py" -c "from uarl.paths import paths; print(int(paths('$profile').publish))")
[ "$publishing" = 1 ] || { echo "$0: profile=$profile: not a publishing profile (its records stay in build/, nothing to commit); allowed: a profile with publish: true (paper, paper_sac)" >&2; exit 2; }

[ "$cmd" = start ] || [ "$cmd" = sync ] || { echo "$0: command=$cmd: allowed start, sync" >&2; exit 2; }
# one runner per profile: a second one would remove the first one's worktree under its training
lock=$tmp/$profile.runner.lock
exec 9>"$lock"
flock -n 9 || { echo "$0: profile $profile already has a runner (pid $(cat "$lock.pid" 2>/dev/null || echo ?)); stop it first" >&2; exit 2; }
echo $$ > "$lock.pid"
train=
if [ "$cmd" = start ]; then
  git worktree remove --force "$src" 2>/dev/null || rm -rf "$src"
  git worktree add -f --detach "$src" HEAD >/dev/null 2>&1
  # fd 9 (the lock) closed in the training: the lock dies with this runner, never held by an orphaned child
  (exec 9>&-; cd "$src" && PYTHONPATH="$src" UARL_BUILD="$main/build" "$py" -m uarl.notebook 05_train --profile "$profile" \
     > "$tmp/$profile-05.log" 2>&1; echo $? > "$tmp/$profile-05.rc") &
  train=$!
  echo "training $profile in $src (log $tmp/$profile-05.log)"
fi

records=$(PYTHONPATH="$main" "$py" -c "from uarl.paths import paths, ROOT; print(paths('$profile').records.relative_to(ROOT))")
lead=$(PYTHONPATH="$main" "$py" -c "from uarl.paths import paths, ROOT; print(int(paths('$profile').figures == ROOT / 'figures'))")
while true; do
  new=()
  for d in "$src/$records"/*/; do
    [ -f "$d/manifest.json" ] || continue
    n=$(basename "$d")
    [ -d "$records/$n" ] && continue
    # to a staging name, verified (every file as its manifest lists), then renamed: a copy killed half-way
    # never leaves a folder under a record's name, and a record that does not verify is never committed
    mkdir -p "$records" && rm -rf "$records/.$n.partial" && cp -r "$d" "$records/.$n.partial"
    if PYTHONPATH="$main" "$py" -c "import sys; from pathlib import Path; from uarl import records; records.verify(Path(sys.argv[1]), sys.argv[2])" \
        "$records/.$n.partial" "${n##*-}"; then
      mv "$records/.$n.partial" "$records/$n" && new+=("$n")
    else echo "$(date -u +%FT%TZ) $n does not verify: not committed" >&2; rm -rf "$records/.$n.partial"; fi
  done
  if [ ${#new[@]} -gt 0 ]; then
    cp "$src/$(dirname "$records")/inputs.json" "$(dirname "$records")/inputs.json"
    if "$py" -m uarl.readme >/dev/null; then
      git add "$records" "$(dirname "$records")/inputs.json" README.md results/*/README.md
      git commit -q -m "Study ($profile): ${new[*]} recorded; README progress" -- "$(dirname "$records")" README.md results/*/README.md
      echo "$(date -u +%FT%TZ) committed ${new[*]}"
      if [ "$lead" = 1 ]; then  # the lead profile's competence table, from a clean worktree of that commit
        w=$tmp/$profile-08
        git worktree remove --force "$w" 2>/dev/null || rm -rf "$w"
        git worktree add -f --detach "$w" HEAD >/dev/null 2>&1
        if (exec 9>&-; cd "$w" && PYTHONPATH="$w" UARL_BUILD="$main/build" "$py" -m uarl.notebook 08_competence --profile "$profile" \
              > "$tmp/$profile-08.log" 2>&1); then
          cp "$w"/figures/competence.* figures/ && cp "$w/figures/manifests/08_competence.json" figures/manifests/
          "$py" -m uarl.readme >/dev/null
          git commit -q -m "Competence table with the study's runs recorded so far (08_competence)" -- \
            figures/competence.csv figures/competence.md figures/competence.png figures/manifests/08_competence.json README.md \
            results/*/README.md \
            && echo "$(date -u +%FT%TZ) competence refreshed" || true
        else echo "$(date -u +%FT%TZ) 08 failed: $tmp/$profile-08.log"; fi
        git worktree remove --force "$w" 2>/dev/null || true
      fi
    else echo "$(date -u +%FT%TZ) the README did not render: not committed"; fi
  fi
  if [ "$cmd" = sync ] && [ -n "${ONCE:-}" ]; then break; fi
  if [ -n "$train" ] && ! kill -0 "$train" 2>/dev/null; then  # training ended: one last sync, then say how
    rc=$(cat "$tmp/$profile-05.rc" 2>/dev/null || echo "?")
    if [ -z "${last:-}" ]; then last=1; continue; fi
    if [ "$rc" = 0 ]; then echo "$(date -u +%FT%TZ) training of $profile finished"; exit 0; fi
    echo "$(date -u +%FT%TZ) training of $profile FAILED (status $rc): $(grep -m1 '^error:' "$tmp/$profile-05.log" || tail -1 "$tmp/$profile-05.log")" >&2
    exit 1
  fi
  sleep 240
done
