#!/usr/bin/env bash
# Start, or continue, the two grids of docs/replication.md in the background: from a clone of
# this repository at the plan's commit (never the working tree), with its own venv, one sweep
# per grid with one worker each, each in a session of its own at autogroup nice 19 (plain nice
# does not reach across the kernel's autogroups). A sweep skips finished runs and resumes the
# others from their checkpoints, so running this again continues the study.
#   bash benchmarks/replication_study.sh [STUDY_DIR]      # default: ../study beside this repo
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
STUDY=$(realpath -m "${1:-$REPO/../study}")
PLAN=b9f0808   # the commit that fixed the plan (docs/replication.md)
mkdir -p "$STUDY/runs" "$STUDY/logs"
if [ ! -d "$STUDY/ermrl" ]; then
  git clone -q "$REPO" "$STUDY/ermrl"
  git -C "$STUDY/ermrl" checkout -q "$PLAN"
fi
if [ ! -x "$STUDY/ermrl/.venv/bin/ermrl" ]; then
  python3 -m venv "$STUDY/ermrl/.venv"
  (cd "$STUDY/ermrl" && .venv/bin/pip install -q -c constraints.txt -e '.[report]')
fi
hopper="$STUDY/runs/ablation-sac-100k-hopper15"
if [ ! -d "$hopper" ]; then  # the five committed seeds of three arms are reused as they are
  mkdir -p "$hopper"
  for v in base linear erm-var; do for s in 0 5 10 15 20; do
    cp -r "$REPO/benchmarks/results/ablation-sac-100k-hopper/sac-$v-Hopper-v5-s$s" "$hopper/"
  done; done
fi
for g in paper-td3-halfcheetah-1m ablation-sac-100k-hopper15; do
  setsid bash -c "echo 19 > /proc/\$\$/autogroup; cd '$STUDY/ermrl'; exec nice -n 19 \
    .venv/bin/ermrl sweep --file benchmarks/grids/$g.toml --out '$STUDY/runs/$g' --workers 1" \
    >> "$STUDY/logs/$g.log" 2>&1 < /dev/null &
done
echo "started: tail -f $STUDY/logs/*.log"
