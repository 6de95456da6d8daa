"""Junk input, generated: whatever a user types into `ermrl train` flags, `--set` values or a TOML
grid, ermrl either accepts it or answers exit 2 with one line `ermrl <command>: error: ...`, and
writes nothing on refusal (hypothesis, fixed seed)."""

import contextlib
import io
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from ermrl.cli import main
from ermrl.core.checks import validate
from ermrl.training import loop
from ermrl.training.envs import make_env

FLAGS = ["--algo", "--env", "--total-steps", "--seed", "--replay", "--explore", "--batch-size",
         "--warmup-steps", "--lr", "--gamma", "--tau", "--hidden-sizes", "--eval-every",
         "--updates-per-step", "--an2n.tau-sim", "--an2n.gate", "--erm.prt-start", "--sac.alpha",
         "--per.alpha", "--ere.eta0", "--cpu", "--variant-name", "--record-states", "--bogus",
         "--td3.policy-delay", "--cer.total", "--max-episode-steps", "--erm"]
VALUES = st.one_of(
    st.integers(-10**12, 10**12).map(str), st.floats(allow_nan=True).map(str),
    st.sampled_from(["", "nan", "inf", "-inf", "erm", "uniform", "sac", "td3", "Hopper-v5",
                     "CartPole-v1", "mod:Nope", "threshold", "0", "-1", "1e999", "true", "a b",
                     "--", "[]", "{}", "\x00"]),
    st.text(max_size=12))
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def call(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:  # --help and friends
            rc = int(e.code or 0)
    return rc, err.getvalue()


def accepted(rc: int, err: str, command: str) -> bool:
    if rc == 0:
        return True
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and lines[0].startswith(f"ermrl {command}: error: "), err
    says = lines[0].removeprefix(f"ermrl {command}: error: ")
    assert len(says) > 25 and not says.startswith(("Invalid choice (", "Value error (")), err
    return False


@seed(0)
@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(FLAGS), VALUES), max_size=4))
def test_train_flags_run_or_refuse_in_one_line(monkeypatch_free_flags):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp, "run")
        argv = ["train", *[x for flag, v in monkeypatch_free_flags
                           for x in ((flag,) if flag == "--erm" else (flag, v))], "--out", str(out)]
        real = loop.run
        def check(cfg, resume=False):  # every check a run makes before it writes; no training
            validate(cfg)
            make_env(cfg.env, cfg.max_episode_steps).close()
            return out

        loop.run = check
        try:
            import ermrl.cli as cli

            done, cli._done = cli._done, lambda run_dir: 0
            try:
                rc, err = call(argv)
            finally:
                cli._done = done
        finally:
            loop.run = real
        if not accepted(rc, err, "train"):
            assert not out.exists()


GRID_KEYS = st.sampled_from(["algos", "variants", "envs", "seeds", "random", "overrides",
                             "colour", "variants.x"])
TOML_VALUES = st.sampled_from(['["sac"]', '["td3", "ppo"]', '["Pendulum-v1"]', '["Nope-v0"]',
                               "[0, 1]", '["a"]', "true", "3", '"erm"', "[]", "{}",
                               '{total_steps = -1}', '{an2n = {tau_sim = 9}}', '{seed = 1}',
                               '{x = {replay = "erm"}}', '{erm = {}}', "[[1]]", "nan", '"'])


@seed(0)
@SETTINGS
@given(st.lists(st.tuples(GRID_KEYS, TOML_VALUES), max_size=5),
       st.lists(st.tuples(st.sampled_from(["total_steps", "an2n.gate", "lr", "erm", "seed", "",
                                           "a.b.c", "sac.alpha"]), VALUES), max_size=2))
def test_grids_and_set_values_run_or_refuse_in_one_line(keys, sets):
    with tempfile.TemporaryDirectory() as tmp:
        grid, out = Path(tmp, "g.toml"), Path(tmp, "out")
        lines = {"algos": '["sac"]', "envs": '["Pendulum-v1"]', **dict(keys)}  # junk on a good grid
        grid.write_text("".join(f"{k} = {v}\n" for k, v in lines.items()))
        argv = ["sweep", "--file", str(grid), "--out", str(out), "--dry-run"]
        for k, v in sets:
            argv += ["--set", f"{k}={v}"]
        rc, err = call(argv)
        accepted(rc, err, "sweep")
        assert not out.exists()  # a dry run writes nothing, accepted or not
