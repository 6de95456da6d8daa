#!/usr/bin/env bash
# Start, or continue, the two grids of docs/replication.md in the background: from a clone of
# this repository at the plan's commit (never the working tree), with its own venv, one sweep
# per grid, each in a session of its own at autogroup nice 19 (plain nice does not reach across
# the kernel's autogroups). A sweep skips finished runs and resumes the others from their
# checkpoints, so running this again continues the study. Once the Hopper grid has every run
# done, the TD3 grid gets both workers.
#   bash benchmarks/replication_study.sh [STUDY_DIR] [--stage2]   # default: ../study
# --stage2 (only when stage 1 did not decide, docs/replication.md): the TD3 grid is read from
# this repository, whose grid may differ from the plan's in its list of seeds alone (checked);
# the code that trains stays the clone's, at the plan's commit.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
STUDY="" STAGE2=0
for a in "$@"; do
  case "$a" in
    --stage2) STAGE2=1 ;;
    -*) echo "replication_study.sh: unknown option '$a'; the options are [STUDY_DIR] [--stage2]" >&2; exit 2 ;;
    *) STUDY=$a ;;
  esac
done
STUDY=$(realpath -m "${STUDY:-$REPO/../study}")
PLAN=b9f0808   # the commit that fixed the plan (docs/replication.md)
mkdir -p "$STUDY/runs" "$STUDY/logs"
if [ ! -d "$STUDY/ermrl" ]; then
  git clone -q "$REPO" "$STUDY/ermrl"
  git -C "$STUDY/ermrl" checkout -q "$PLAN"
fi
CLONE="$STUDY/ermrl"
if [ ! -x "$CLONE/.venv/bin/ermrl" ]; then
  python3 -m venv "$CLONE/.venv"
  (cd "$CLONE" && .venv/bin/pip install -q -c constraints.txt -e '.[report]')
fi
hopper="$STUDY/runs/ablation-sac-100k-hopper15"
# Checkpoints live on this machine only. On another machine (or after the run folders were lost)
# the finished runs committed under benchmarks/results/ are copied in, so the sweep counts them
# done and only the unfinished ones start again. (The Hopper grid's 15 reused runs, seeds 0-20 of
# base, linear and erm-var, are committed there too, identical to ablation-sac-100k-hopper's.)
for grid in ablation-sac-100k-hopper15 paper-td3-halfcheetah-1m; do
  for done in "$REPO/benchmarks/results/$grid"/*/DONE; do
    [ -e "$done" ] || continue
    run=$(dirname "$done")
    if [ ! -e "$STUDY/runs/$grid/$(basename "$run")" ]; then
      mkdir -p "$STUDY/runs/$grid" && cp -r "$run" "$STUDY/runs/$grid/"
      echo "$grid: copied the committed $(basename "$run")"
    fi
  done
done
td3="$CLONE/benchmarks/grids/paper-td3-halfcheetah-1m.toml"
if [ "$STAGE2" = 1 ]; then
  "$CLONE/.venv/bin/python" - "$td3" "$REPO/benchmarks/grids/paper-td3-halfcheetah-1m.toml" <<'EOF'
import sys, tomllib
try:
    plan, now = (tomllib.load(open(p, "rb")) for p in sys.argv[1:])
except (OSError, tomllib.TOMLDecodeError) as e:
    sys.exit(f"replication_study.sh --stage2: cannot read the grids: {e}")
old, seeds = plan["seeds"], now.get("seeds", [])
new = seeds[len(old):]
same = {k: v for k, v in plan.items() if k != "seeds"} == {k: v for k, v in now.items() if k != "seeds"}
if not (same and seeds[:len(old)] == old and new and new == sorted(set(new))
        and new[0] > max(old) and len(seeds) == plan["analysis"]["stages"][-1]):
    sys.exit(f"replication_study.sh --stage2: {sys.argv[2]} must be the plan's grid with "
             f"{plan['analysis']['stages'][-1] - len(old)} new seeds, each above {max(old)}, "
             f"added after its own and nothing else changed (the plan adds 25, 30, 35, 40, 45)")
EOF
  td3="$REPO/benchmarks/grids/paper-td3-halfcheetah-1m.toml"
fi
first_lines() {  # grid file, out folder: the first two lines of the sweep's --dry-run
  (cd "$CLONE" && .venv/bin/ermrl sweep --dry-run --file "$1" --out "$2" | sed -n 1,2p)
}
sweep() {  # grid file, out folder, workers[, its first_lines when read already]; not where a
           # sweep runs already (one per folder)
  if { [ $# -ge 4 ] && echo "$4" || first_lines "$1" "$2"; } | grep -q "a sweep is running here"; then
    echo "$(basename "$2"): a sweep is running there already; to change its workers, stop it" \
      "(it resumes from its last checkpoint) and run this again"
    return
  fi
  setsid bash -c "echo 19 > /proc/\$\$/autogroup; cd '$CLONE'; exec nice -n 19 \
    .venv/bin/ermrl sweep --file '$1' --out '$2' --workers $3" \
    >> "$STUDY/logs/$(basename "$2").log" 2>&1 < /dev/null &
  echo "$(basename "$2"): started with $3 worker(s)"
}
hopper_grid=benchmarks/grids/ablation-sac-100k-hopper15.toml
hopper_status=$(first_lines "$hopper_grid" "$hopper")
if [[ "$hopper_status" =~ ([0-9]+)\ runs,\ ([0-9]+)\ already\ done ]] \
    && [ "${BASH_REMATCH[1]}" = "${BASH_REMATCH[2]}" ]; then
  echo "the Hopper grid is done; the TD3 grid gets both workers"
  sweep "$td3" "$STUDY/runs/paper-td3-halfcheetah-1m" 2
else
  sweep "$td3" "$STUDY/runs/paper-td3-halfcheetah-1m" 1
  sweep "$hopper_grid" "$hopper" 1 "$hopper_status"
fi
echo "logs: tail -f $STUDY/logs/*.log"
