#!/usr/bin/env bash
# Start, or continue, the Table 1 study of docs/replication.md ("Table 1 at 1M", issue 42) in
# the background: from a clone of this repository at the plan's commit (never the working tree),
# with its own venv, one sweep with two workers in a session of its own at autogroup nice 19
# (plain nice does not reach across the kernel's autogroups). The sweep skips finished runs and
# resumes the others from their checkpoints, so running this again continues the study: run it
# first in every session.
#   bash benchmarks/table1_study.sh [STUDY_DIR]        # default: ../study-table1
# Then, as runs finish, commit them:
#   .venv/bin/python benchmarks/collect_results.py --with-policy STUDY_DIR/runs/paper-table1-1m \
#       benchmarks/results/paper-table1-1m
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
case "${1:-}" in -*) echo "table1_study.sh: unknown option '$1'; the only argument is" \
  "[STUDY_DIR]" >&2; exit 2 ;; esac
STUDY=$(realpath -m "${1:-$REPO/../study-table1}")
PLAN=10484a5   # the commit that fixed the plan (docs/replication.md)
GRID=paper-table1-1m
OUT="$STUDY/runs/$GRID"
mkdir -p "$OUT" "$STUDY/logs"
if [ ! -d "$STUDY/ermrl" ]; then
  git clone -q "$REPO" "$STUDY/ermrl"
  git -C "$STUDY/ermrl" checkout -q "$PLAN"
fi
CLONE="$STUDY/ermrl"
[ "$(git -C "$CLONE" rev-parse HEAD)" = "$(git -C "$REPO" rev-parse "$PLAN")" ] || {
  echo "table1_study.sh: $CLONE is not at the plan's commit $PLAN; move it away" >&2; exit 2; }
if [ ! -x "$CLONE/.venv/bin/ermrl" ]; then
  python3 -m venv "$CLONE/.venv"
  (cd "$CLONE" && .venv/bin/pip install -q -c constraints.txt -e '.[report]')
fi
# Checkpoints live on this machine only. On another machine (or after the run folders were lost)
# the committed finished runs are copied in, so the sweep counts them done and only the
# unfinished ones start again, from step 0. TD3 on HalfCheetah's ten runs of seeds 0-20 come
# from the earlier study's committed folder (reused, not rerun: the plan says so).
copy() {  # a committed run folder -> the study's, where the study lacks it
  if [ -e "$1/DONE" ] && [ ! -e "$OUT/$(basename "$1")" ]; then
    cp -r "$1" "$OUT/" && echo "copied the committed $(basename "$1")"
  fi
}
for run in "$REPO/benchmarks/results/$GRID"/*/; do [ -d "$run" ] && copy "${run%/}"; done
for s in 0 5 10 15 20; do for v in base erm; do
  copy "$REPO/benchmarks/results/paper-td3-halfcheetah-1m/td3-$v-HalfCheetah-v5-s$s"
done; done
status=$(cd "$CLONE" && .venv/bin/ermrl sweep --dry-run --file "benchmarks/grids/$GRID.toml" \
  --out "$OUT" | sed -n 1,2p)
echo "$status" | sed -n 1p
if echo "$status" | grep -q "a sweep is running here"; then
  echo "$GRID: a sweep is running there already"
  exit 0
fi
setsid bash -c "echo 19 > /proc/\$\$/autogroup; cd '$CLONE'; exec nice -n 19 \
  .venv/bin/ermrl sweep --file 'benchmarks/grids/$GRID.toml' --out '$OUT' --workers 2" \
  >> "$STUDY/logs/$GRID.log" 2>&1 < /dev/null &
echo "$GRID: started with 2 workers; log: tail -f $STUDY/logs/$GRID.log"
