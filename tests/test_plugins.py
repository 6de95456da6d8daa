"""An algorithm and a sampler from the user's own package (examples/crossq.py, examples/fewest.py;
docs/extending.md), with nothing under src/ naming them: trained, killed and resumed byte for
byte, swept and reported; and each wrong import path refused in one line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from safetensors.numpy import load_file

from ermrl.cli import main
from ermrl.core import results
from ermrl.training import checkpoint, plugins
from helpers import snapshot, without_speed

EXAMPLES = Path(__file__).parents[1] / "examples"
EXE = str(Path(sys.executable).with_name("ermrl"))
ENV = {**os.environ, "PYTHONPATH": str(EXAMPLES)}
# CrossQ on ERM's two buffers, each drawing with the example sampler: both plugins, their
# settings groups and ERM's state in one checkpoint. Pendulum's episodes end every 200 steps.
RUN = ["train", "--algo", "crossq:CROSSQ", "--erm", "--erm.within-buffer", "fewest:FEWEST",
       "--fewest.choices", "3", "--crossq.critic-width", "32", "--hidden-sizes", "16", "16",
       "--env", "Pendulum-v1", "--total-steps", "800", "--warmup-steps", "200",
       "--eval-every", "400", "--eval-episodes", "2", "--checkpoint-every", "200",
       "--log-every", "100", "--no-progress"]


def test_plugins_train_and_a_killed_run_resumes_byte_for_byte(tmp_path):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    whole = subprocess.Popen([EXE, *RUN, "--out", str(ref)], env=ENV, stderr=subprocess.PIPE)
    proc = subprocess.Popen([EXE, *RUN, "--out", str(cut)], env=ENV, stderr=subprocess.PIPE)
    t0 = time.time()
    while not (cut / results.TRAIN).exists() or "\n500," not in (cut / results.TRAIN).read_text():
        assert proc.poll() is None and time.time() - t0 < 300, proc.stderr.read()
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert whole.wait() == 0, whole.stderr.read()
    assert not results.is_done(cut) and checkpoint.saved_step(cut) != "?"
    config = json.loads((cut / results.CONFIG).read_text())
    assert config["name"] == "crossq-erm-Pendulum-v1-s0"
    assert config["config"]["crossq"]["critic_width"] == 32
    assert config["config"]["fewest"] == {"choices": 3}
    # A folder's code is imported only on the user's word: refused, nothing written or imported.
    before = snapshot(cut)
    r = subprocess.run([EXE, "resume", str(cut)], env=ENV, capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--allow-import crossq fewest if you trust it" in r.stderr and snapshot(cut) == before
    allow = ["--allow-import", "crossq", "fewest"]
    # allowed, but the module is missing where the folder is resumed: one line, saying so
    r = subprocess.run([EXE, "resume", str(cut), *allow], capture_output=True, text=True,
                       env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "cannot import 'crossq'" in r.stderr and snapshot(cut) == before
    r = subprocess.run([EXE, "resume", str(cut), *allow], env=ENV, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert (cut / results.EVAL).read_bytes() == (ref / results.EVAL).read_bytes()
    assert without_speed(cut / results.TRAIN) == without_speed(ref / results.TRAIN)
    a, b = (load_file(str(d / "policy.safetensors")) for d in (cut, ref))  # the header's
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)  # order is the writer's


def test_a_sweep_of_plugins_runs_and_reports(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text('algos = ["crossq:CROSSQ", "td3"]\nenvs = ["Pendulum-v1"]\nseeds = [0]\n'
                    '[variants.fewest]\nreplay = "fewest:FEWEST"\n'
                    'explore = "gaussian"\nfewest = {choices = 2}\n'
                    "[overrides]\ntotal_steps = 400\nwarmup_steps = 200\neval_every = 200\n"
                    "eval_episodes = 1\nhidden_sizes = [16, 16]\n"
                    "[overrides.crossq]\ncritic_width = 16\n")
    out = tmp_path / "runs"
    r = subprocess.run([EXE, "sweep", "--file", str(grid), "--out", str(out), "--workers", "2"],
                       env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("_"))
    assert names == ["crossq-fewest-Pendulum-v1-s0", "td3-fewest-Pendulum-v1-s0"]
    td3 = json.loads((out / "td3-fewest-Pendulum-v1-s0" / results.CONFIG).read_text())["config"]
    assert "crossq" not in td3 and td3["fewest"] == {"choices": 2}  # its own kinds' groups only
    again = subprocess.run([EXE, "sweep", "--file", str(grid), "--out", str(out)], env=ENV,
                           capture_output=True, text=True)
    assert again.returncode == 0 and "2 already done" in again.stdout, again.stdout
    # the report reads the folders and imports nothing (no PYTHONPATH here)
    rep = subprocess.run([EXE, "report", str(out), "--reps", "100"], capture_output=True,
                         text=True, env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert rep.returncode == 0, rep.stderr
    table = (out / "report" / "table1_final.md").read_text()
    assert "CROSSQ+FEWEST" in table and "TD3+FEWEST" in table


@pytest.mark.parametrize("args, says", [
    (["--algo", "nosuchmodule:X"], "cannot import 'nosuchmodule'"),
    (["--algo", "crossq:NOPE"], "module 'crossq' has no 'NOPE'"),
    (["--algo", "fewest:FEWEST"], "is a SamplerSpec, not AlgoSpec"),
    (["--erm.within-buffer", "crossq:CROSSQ", "--erm"], "is a AlgoSpec, not SamplerSpec"),
    (["--algo", "crossq:make"], "is a function, not AlgoSpec"),
    (["--algo", "not a path"], "--algo must be one of ddpg, td3, sac, random or an import path"),
])
def test_a_wrong_import_path_is_one_line(tmp_path, capsys, monkeypatch, args, says):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    out = tmp_path / "run"
    code = main(["train", *args, "--env", "Pendulum-v1", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and says in err, err
    assert not out.exists()


def test_a_declaration_named_otherwise_is_refused(monkeypatch, tmp_path):
    import types

    from ermrl.core.errors import ConfigError
    from ermrl.replay import SAMPLERS, SamplerSpec

    mod = types.ModuleType("renamed")
    mod.OTHER = SamplerSpec("fewest", SAMPLERS["uniform"].make)
    mod.UNIFORM = SamplerSpec("uniform", SAMPLERS["uniform"].make)
    monkeypatch.setitem(sys.modules, "renamed", mod)
    with pytest.raises(ConfigError, match=r"declares the name 'fewest'.*call it 'other'"):
        plugins.load({"replay": "renamed:OTHER"})
    with pytest.raises(ConfigError, match="'uniform' is a built-in's name"):
        plugins.load({"replay": "renamed:UNIFORM"})


def test_sb3_learns_with_the_example_sampler(monkeypatch):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import TD3

    from ermrl.sb3 import SamplerReplayBuffer

    monkeypatch.syspath_prepend(str(EXAMPLES))
    model = TD3("MlpPolicy", "Pendulum-v1", learning_starts=100, batch_size=32, seed=0,
                policy_kwargs=dict(net_arch=[16, 16]), replay_buffer_class=SamplerReplayBuffer,
                replay_buffer_kwargs=dict(sampler="fewest:FEWEST", fewest=dict(choices=3)))
    model.learn(300)
    drawn = model.replay_buffer.replay.sampler
    assert drawn.choices == 3 and drawn.count.sum() == 200 * 32  # every row of every batch
    with pytest.raises(ValueError, match=r"fewest.choices must be in \[1, 64\], got 0"):
        TD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=SamplerReplayBuffer,
            replay_buffer_kwargs=dict(sampler="fewest:FEWEST", fewest=dict(choices=0)))


def test_a_sampler_loaded_for_erm_first_still_serves_replay_and_bad_modules_are_one_line(
        tmp_path, monkeypatch, capsys):
    from ermrl.core.errors import ConfigError
    from ermrl.studies.grids import expand, parse_grid

    monkeypatch.syspath_prepend(str(EXAMPLES))
    raw = {"algos": ["td3"], "envs": ["Pendulum-v1"], "variants": {
        "inerm": {"replay": "erm", "explore": "an2n", "erm": {"within_buffer": "fewest:FEWEST"}},
        "alone": {"replay": "fewest:FEWEST", "explore": "gaussian"}}}
    assert [c.variant for c in expand(parse_grid(raw), tmp_path)] == ["inerm", "alone"]
    (tmp_path / "crossq_copy.py").write_text((EXAMPLES / "crossq.py").read_text())
    for twin in ("twin_a", "twin_b"):  # two algorithms of one NAME, reading TD3's group
        (tmp_path / f"{twin}.py").write_text("from ermrl.algos import ALGOS, AlgoSpec\n"
                                             "TD3X = AlgoSpec('td3x', ALGOS['td3'].make, 'td3')\n")
    (tmp_path / "broken.py").write_text("raise RuntimeError('boom')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match="declares the settings group 'crossq', which another"):
        expand(parse_grid({"algos": ["crossq:CROSSQ", "crossq_copy:CROSSQ"],
                           "envs": ["Pendulum-v1"]}), tmp_path)
    with pytest.raises(ConfigError, match="two runs named 'td3x-base-Pendulum-v1-s0'"):
        expand(parse_grid({"algos": ["twin_a:TD3X", "twin_b:TD3X"], "envs": ["Pendulum-v1"]}),
               tmp_path)
    assert main(["train", "--algo", "broken:X", "--out", str(tmp_path / "r")]) == 2
    assert "importing 'broken' failed: RuntimeError: boom" in capsys.readouterr().err
