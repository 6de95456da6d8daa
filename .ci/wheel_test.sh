#!/usr/bin/env bash
# The built package as a user gets it: `python -m build` makes an sdist and a wheel, the wheel
# goes into a fresh venv with no source tree beside it, and the commands a newcomer runs work
# from there. Package data missing from the wheel (the presets, the paper's table, the zoo's
# hyperparameter files) fails here. Run by .ci/run beside the suite; about 3-5 minutes, most of
# it pip installing jax, torch and the rest into the fresh venv.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d /tmp/ermrl-wheel.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
"$REPO/.venv/bin/python" -m build -q --outdir "$WORK/dist" "$REPO" > "$WORK/build.log" 2>&1 \
  || { cat "$WORK/build.log"; exit 1; }
ls "$WORK"/dist/ermrl-*.tar.gz > /dev/null
wheel=$(ls "$WORK"/dist/ermrl-*.whl)
python3 -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q --upgrade pip
"$WORK/venv/bin/python" -m pip install -q -c "$REPO/constraints.txt" "$wheel[report,sb3]"
cd "$WORK"  # no ermrl source here: what is imported is the wheel's
bin="$WORK/venv/bin"
"$bin/python" - <<'PY'
import importlib.metadata as m, pathlib, sys
import ermrl
p = ermrl.__file__
assert p.startswith(sys.prefix), f"ermrl imported from {p}, not the wheel's venv"
assert m.version("ermrl") == ermrl.__version__, (m.version("ermrl"), ermrl.__version__)
assert (pathlib.Path(p).parent / "py.typed").is_file(), "py.typed is not in the wheel"
assert any(f.name == "LICENSE" for f in m.files("ermrl")), "LICENSE is not in the wheel"
print("wheel: ermrl", ermrl.__version__, "from", p)
PY
"$bin/ermrl" --help > /dev/null
"$bin/ermrl" train --algo td3 --env Pendulum-v1 --total-steps 600 --warmup-steps 200 \
  --eval-every 300 --eval-episodes 2 --hidden-sizes 16 16 --out runs/td3 --no-progress
"$bin/ermrl" report runs --out report --reps 100 > /dev/null
test -s report/report.html
"$bin/ermrl" sweep --preset quick --dry-run --out runs/quick | sed -n 1p
"$bin/ermrl" sweep --preset paper --dry-run --out runs/paper | sed -n 1p
"$bin/python" -c "import ermrl.sb3, ermrl.sb3.zoo; print('wheel: ermrl.sb3 imports')"
echo "wheel test: passed"
