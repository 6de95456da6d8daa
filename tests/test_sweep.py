"""Sweeps: grid files, expansion, planning (skip / restart / refuse), the local pool and Ray."""

import json
import os
import re
from pathlib import Path

import pytest

from ermrl.core import results
from ermrl.core.config import to_dict
from ermrl.core.errors import ConfigError, RunDirError
from ermrl.studies.grids import apply_settings, expand, load_grid, parse_grid
from ermrl.studies.ray_backend import ray_task
from ermrl.studies.sweep import plan
from ermrl.training import kinds
from helpers import ermrl, snapshot

TESTS = Path(__file__).parent
TINY = {"total_steps": 400, "warmup_steps": 200, "eval_every": 200, "eval_episodes": 2,
        "log_every": 100, "hidden_sizes": [16, 16]}


def write_grid(path: Path, **grid) -> Path:
    lines = [f"{k} = {json.dumps(v)}" for k, v in grid.items() if k != "overrides"]
    lines.append("[overrides]")
    lines += [f"{k} = {json.dumps(v)}" for k, v in grid.get("overrides", TINY).items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def env_with_tests() -> dict:
    return {"PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}


def test_presets_expand_to_the_grids_the_issue_names(tmp_path):
    paper = expand(load_grid("paper", None), tmp_path)
    assert len(paper) == 140  # 4 envs x 5 seeds x (3 algos x 2 variants + random)
    assert {c.seed for c in paper} == {0, 5, 10, 15, 20}
    assert {c.env for c in paper} == {"HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Swimmer-v5"}
    assert all(c.total_steps == 1_000_000 and c.eval_every == 4000 and c.eval_episodes == 10
               for c in paper)
    quick = expand(load_grid("quick", None), tmp_path)
    assert {c.algo for c in quick} == {"ddpg", "td3", "sac", "random"}
    assert {c.variant for c in quick} == {"base", "erm", "random"}
    assert len({c.env for c in quick}) >= 2 and len({c.seed for c in quick}) >= 2


def test_expand_names_orders_and_overrides(tmp_path):
    grid = parse_grid({"algos": ["td3", "sac"], "variants": ["base", "erm"], "envs": ["Hopper-v5"],
                       "seeds": [3, 1], "random": True,
                       "overrides": {"total_steps": 5000, "an2n": {"gate": "threshold"}}})
    cfgs = expand(apply_settings(grid, ["eval_every=500", "an2n.tau-sim=0.9"]), tmp_path)
    names = [c.name for c in cfgs]
    assert names[:2] == ["random-Hopper-v5-s3", "random-Hopper-v5-s1"]
    assert names[2:6] == ["td3-base-Hopper-v5-s3", "td3-erm-Hopper-v5-s3",
                          "sac-base-Hopper-v5-s3", "sac-erm-Hopper-v5-s3"]
    assert all(c.out == tmp_path / c.name and not c.progress for c in cfgs)
    erm = cfgs[3]
    assert (erm.replay, erm.explore, erm.total_steps, erm.eval_every) == ("erm", "an2n", 5000, 500)
    assert (erm.an2n.gate, erm.an2n.tau_sim) == ("threshold", 0.9)


def test_replay_baselines_are_variants_with_their_settings(tmp_path):
    grid = parse_grid({"algos": ["sac"], "variants": ["per", "lap", "pal", "ere", "cer"],
                       "envs": ["Hopper-v5"], "overrides": {"per": {"alpha": 0.7}}})
    cfgs = expand(apply_settings(grid, ["ere.mode=per_step"]), tmp_path)
    assert [(c.name, c.replay, c.explore) for c in cfgs] == [
        (f"sac-{v}-Hopper-v5-s0", v, "gaussian") for v in ("per", "lap", "pal", "ere", "cer")]
    assert cfgs[0].per.alpha == 0.7 and cfgs[3].ere.mode == "per_step"
    assert [kinds.td_loss(c) for c in cfgs] == ["mse", "huber", "pal", "mse", "mse"]


@pytest.mark.parametrize("raw, message", [
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "colour": 1}, "unknown key(s) colour"),
    ({"algos": ["ppo"], "envs": ["Hopper-v5"]}, "unknown algorithm(s) ppo"),
    ({"algos": ["td3"], "variants": ["rainbow"], "envs": ["Hopper-v5"]},
     "unknown variant(s) rainbow"),
    ({"algos": ["td3"], "envs": []}, "needs at least one env"),
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "seeds": ["a"]}, "seeds must be a list of integers"),
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "seeds": [0, -3]},
     "seeds must be integers in [0, 2**63 - 1], got [0, -3]"),
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "overrides": {"lr_actor": 1}},
     "unknown setting 'lr_actor'"),
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "overrides": {"seed": 1}}, "may not set seed"),
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "overrides": {"cpu": 1}}, "may not set cpu"),
    ({"algos": ["td3"], "envs": ["Hopper-v5"], "overrides": {"total_steps": -5}},
     "--total-steps must be a positive integer"),
    ({"algos": ["td3"], "envs": ["NoSuchEnv-v0"]}, "unknown env 'NoSuchEnv-v0'"),
])
def test_bad_grids_are_refused_with_a_reason(tmp_path, raw, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        expand(parse_grid(raw), tmp_path)


def test_bad_set_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="--set needs KEY=VALUE"):
        apply_settings(parse_grid({"algos": ["td3"], "envs": ["Hopper-v5"]}), ["total_steps"])
    (tmp_path / "g.toml").write_text("algos = [td3\n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_grid(None, tmp_path / "g.toml")
    with pytest.raises(ConfigError, match="exactly one of"):
        load_grid(None, None)


def test_plan_skips_done_restarts_unfinished_refuses_others(tmp_path):
    grid = parse_grid({"algos": ["td3"], "envs": ["Pendulum-v1"], "seeds": [0, 1, 2, 3],
                       "overrides": TINY})
    cfgs = expand(grid, tmp_path)
    for cfg in cfgs[:2]:  # seed 0 done, seed 1 unfinished
        cfg.run_dir().mkdir()
        results.write_config(cfg.run_dir(), to_dict(cfg), cfg.name, cfg.variant, 3, 1)
    (cfgs[0].run_dir() / results.EVAL).write_text("step,mean_return\n0,-1.0\n")
    results.mark_done(cfgs[0].run_dir())
    p = plan(cfgs)
    assert [c.name for c in p.done] == [cfgs[0].name]
    assert [c.name for c in p.restart] == [cfgs[1].name]
    assert [c.seed for c in p.todo] == [1, 2, 3] and p.todo[0].overwrite
    cfgs[3].run_dir().mkdir()
    (cfgs[3].run_dir() / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError, match="not empty and holds no ermrl run"):
        plan(cfgs)
    changed = expand(apply_settings(grid, ["total_steps=800"]), tmp_path)
    with pytest.raises(RunDirError, match=r"holds a run with other settings \(total_steps\)"):
        plan(changed)
    # a default the run never reads (AN2N's gate, for plain TD3) changed since: still done
    unread = expand(apply_settings(grid, ["an2n.gate=quantile", "sac.init_alpha=0.5"]), tmp_path)
    assert [c.name for c in plan(unread[:2]).done] == [cfgs[0].name]


def test_sweep_then_report_end_to_end_with_two_workers(tmp_path):
    grid = write_grid(tmp_path / "grid.toml", algos=["td3"], variants=["base", "erm"],
                      envs=["Pendulum-v1"], seeds=[0], random=True)
    out = tmp_path / "runs"
    r = ermrl("sweep", "--file", str(grid), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 runs, 0 already done" in r.stdout
    assert "3 done, 0 skipped (already done), 0 failed, 0 retried" in r.stdout
    assert all(results.is_done(out / n) for n in json.loads((out / "sweep.json").read_text())["runs"])
    before = snapshot(out)
    again = ermrl("sweep", "--file", str(grid), "--out", str(out), "--workers", "2")
    assert again.returncode == 0
    assert "0 done, 3 skipped (already done), 0 failed, 0 retried" in again.stdout
    assert snapshot(out).keys() == before.keys()

    rep = tmp_path / "report"
    code = ("import sys; from ermrl.cli import main; rc = main(sys.argv[1:]); "
            "assert 'jax' not in sys.modules, 'report imported jax'; sys.exit(rc)")
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-c", code, "report", str(out), "--out", str(rep),
                        "--reps", "200"], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    html = (rep / "report.html").read_text()
    pngs = sorted(f.name for f in rep.glob("*.png"))
    assert {"curves_td3.png", "all_Pendulum-v1.png", "iqm.png", "fig2_sampler.png"} <= set(pngs)
    for png in pngs:
        assert f'alt="{png}"' in html and (rep / png.replace(".png", ".svg")).is_file()
    for name in ("table1_final", "table1_mean_all"):
        for ext in ("md", "csv", "tex"):
            assert (rep / f"{name}.{ext}").is_file()
    assert "TD3+ERM" in (rep / "table1_final.md").read_text()
    assert "TD3+ERM &gt; TD3" in html or "TD3+ERM > TD3" in html


def test_a_run_that_raises_is_reported_and_the_others_finish(tmp_path):
    grid = write_grid(tmp_path / "grid.toml", algos=[], envs=["custom_env:Exploding",
                      "Pendulum-v1"], seeds=[0], random=True,
                      overrides={"total_steps": 200, "eval_every": 100, "eval_episodes": 1})
    out = tmp_path / "runs"
    import subprocess
    import sys
    exe = Path(sys.executable).with_name("ermrl")
    r = subprocess.run([str(exe), "sweep", "--file", str(grid), "--out", str(out)],
                       capture_output=True, text=True, env={**os.environ, **env_with_tests()})
    assert r.returncode == 1
    assert "1 done, 0 skipped (already done), 1 failed, 1 retried" in r.stdout
    assert "failed random-custom_env_Exploding-s0: error: RuntimeError: the env exploded on " \
           "purpose" in r.stdout
    assert "retried random-custom_env_Exploding-s0: 3 attempts, failed" in r.stdout
    assert results.is_done(out / "random-Pendulum-v1-s0")
    assert not results.is_done(out / "random-custom_env_Exploding-s0")


def test_a_worker_that_exits_0_without_a_finished_run_is_a_failure(tmp_path, monkeypatch):
    """The pool judges a run by its folder, not by the exit code alone: a worker that exits 0
    and leaves no DONE is retried, then reported failed (never counted done)."""
    import subprocess
    import sys

    from ermrl.studies import executors

    def quiet_exit(config, name, work, cores=None):
        work = work.make().path
        log = work / f"{name}.log"
        log.write_text("")
        return subprocess.Popen([sys.executable, "-c", "pass"]), log

    monkeypatch.setattr(executors, "start_worker", quiet_exit)
    grid = parse_grid({"algos": [], "envs": ["Pendulum-v1"], "random": True})
    (cfg,) = expand(grid, tmp_path / "runs")
    done, retried = [], []
    (o,) = executors.execute_local([cfg], tmp_path / "runs", 1, 1, done.append, retried.append,
                                   lambda running: None)
    assert not o.ok and o.code == 1 and o.attempts == 2 and len(retried) == 1
    assert "exited 0 but" in o.error and "holds no finished run" in o.error


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="needs CPU affinity")
def test_the_pool_announces_its_cores_while_it_runs(tmp_path, monkeypatch):
    """While a pool runs, the lock files of its slots' cores are held, so a `--cpu auto` run or
    a Ray task on the same machine looks elsewhere; they are let go when it ends."""
    import subprocess
    import sys

    from ermrl.core.threads import try_lock_core
    from ermrl.studies import executors

    free_while_running = []

    def probe(config, name, work, cores=None):
        free_while_running.append([try_lock_core(c) is not None for c in sorted(cores)])
        work = work.make().path
        (work / f"{name}.log").write_text("")
        return subprocess.Popen([sys.executable, "-c", "pass"]), work / f"{name}.log"

    monkeypatch.setattr(executors, "start_worker", probe)
    grid = parse_grid({"algos": [], "envs": ["Pendulum-v1"], "random": True})
    (cfg,) = expand(grid, tmp_path / "runs")
    executors.execute_local([cfg], tmp_path / "runs", 1, 0, lambda o: None, lambda o: None,
                            lambda running: None)
    assert free_while_running == [[False]]
    core = min(os.sched_getaffinity(0))
    f = try_lock_core(core)
    assert f is not None
    f.close()


def test_ray_task_ships_files_back_when_the_node_cannot_see_the_folder(tmp_path):
    grid = parse_grid({"algos": [], "envs": ["Pendulum-v1"], "random": True,
                       "overrides": {"total_steps": 100, "eval_every": 100, "eval_episodes": 1}})
    (cfg,) = expand(grid, tmp_path / "driver-only")
    rc, error, files = ray_task(to_dict(cfg), cfg.name, str(tmp_path / "elsewhere"), "token")
    assert (rc, error) == (0, "")
    assert {"config.json", "eval.csv", "DONE", "../_sweep/random-Pendulum-v1-s0.log"} <= set(files)


def test_ray_backend_on_a_local_two_cpu_instance(tmp_path):
    pytest.importorskip("ray")
    grid = write_grid(tmp_path / "grid.toml", algos=["td3"], variants=["base"],
                      envs=["Pendulum-v1"], seeds=[1], random=True)
    out = tmp_path / "runs"
    r = ermrl("sweep", "--file", str(grid), "--out", str(out), "--backend", "ray",
              "--workers", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 done, 0 skipped (already done), 0 failed, 0 retried" in r.stdout
    for name in ("td3-base-Pendulum-v1-s1", "random-Pendulum-v1-s1"):
        assert results.is_done(out / name)
        assert len(results.read_csv(out / name / "eval.csv")) == 3  # steps 0, 200, 400
    if hasattr(os, "sched_setaffinity"):  # each task held to one core it claimed
        log = (out / "_sweep" / "td3-base-Pendulum-v1-s1.log").read_text()
        assert len(json.loads(re.search(r"on cores (\[[0-9, ]+\])", log).group(1))) == 1


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs CPU affinity and two cores")
def test_pool_workers_land_on_distinct_cores_unless_told_not_to(tmp_path):
    import re

    from ermrl.core.threads import try_lock_core
    from ermrl.studies.executors import slot_cores

    cores = sorted(os.sched_getaffinity(0))
    assert slot_cores(len(cores) + 1) == [{c} for c in cores] + [{cores[0]}]
    held = try_lock_core(cores[0])  # another sweep's first worker: this pool starts elsewhere
    assert slot_cores(len(cores)) == [{c} for c in cores[1:]] + [{cores[0]}]
    held.close()
    grid = write_grid(tmp_path / "grid.toml", algos=[], envs=["Pendulum-v1"], seeds=[0, 1],
                      random=True, overrides={"total_steps": 200, "eval_every": 100,
                                              "eval_episodes": 1})
    for flag, expect in (("--pin-cores", "distinct"), ("--no-pin-cores", "all")):
        out = tmp_path / flag
        r = ermrl("sweep", "--file", str(grid), "--out", str(out), "--workers", "2", flag)
        assert r.returncode == 0, r.stdout + r.stderr
        seen = [re.search(r"on cores (\[[0-9, ]+\])", (out / "_sweep" / f"random-Pendulum-v1-s{s}.log")
                          .read_text()).group(1) for s in (0, 1)]
        placed = [json.loads(x) for x in seen]
        if expect == "distinct":
            assert all(len(p) == 1 for p in placed) and placed[0] != placed[1]
        else:
            assert placed == [cores, cores]


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs CPU affinity and two cores")
def test_ray_tasks_claim_distinct_free_cores_and_give_them_back(tmp_path):
    from ermrl.core.threads import claimed_core

    cores = sorted(os.sched_getaffinity(0))
    with claimed_core(tmp_path) as a, claimed_core(tmp_path) as b:
        assert (a, b) == ({cores[0]}, {cores[1]})
        if len(cores) == 2:
            with claimed_core(tmp_path) as c:
                assert c is None  # every core taken: free rather than share
    with claimed_core(tmp_path) as again:
        assert again == {cores[0]}


def test_a_second_sweep_on_a_running_sweeps_folder_is_refused(tmp_path):
    grid = write_grid(tmp_path / "grid.toml", algos=[], envs=["Pendulum-v1"], seeds=[0],
                      random=True, overrides={"total_steps": 200, "eval_every": 100,
                                              "eval_episodes": 1})
    out = tmp_path / "runs"
    from ermrl.studies.executors import WORK

    (out / WORK).mkdir(parents=True)
    held = results.RunLock(out / WORK, "swept").acquire()  # a sweep that is running
    before = snapshot(out)
    r = ermrl("sweep", "--file", str(grid), "--out", str(out))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert f"is being swept by ermrl pid {os.getpid()}" in r.stderr
    assert snapshot(out) == before
    held.release()
    again = ermrl("sweep", "--file", str(grid), "--out", str(out))  # the lock left is taken over
    assert again.returncode == 0, again.stderr
    assert "1 done" in again.stdout and not (out / WORK / results.LOCK).exists()


def test_dry_run_names_what_a_running_sweep_holds(tmp_path):
    import subprocess
    import sys

    from ermrl.studies.executors import WORK

    grid = write_grid(tmp_path / "grid.toml", algos=["td3"], envs=["Pendulum-v1"], seeds=[0, 1])
    out = tmp_path / "runs"
    cfgs = expand(load_grid(None, grid), out)
    for cfg in cfgs:  # both unfinished, before their first checkpoint
        cfg.run_dir().mkdir(parents=True)
        results.write_config(cfg.run_dir(), to_dict(cfg), cfg.name, cfg.variant, 3, 1)
    (out / WORK).mkdir()
    sweeper = results.RunLock(out / WORK, "swept").acquire()
    writer = results.RunLock(cfgs[0].run_dir()).acquire()  # seed 0 is being trained
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # seed 1: killed
    (cfgs[1].run_dir() / results.LOCK).write_text(f"ermrl pid {gone} on {os.uname()[1]} since x\n")
    before = snapshot(out)
    r = ermrl("sweep", "--file", str(grid), "--out", str(out), "--dry-run")
    assert r.returncode == 0, r.stderr
    assert f"a sweep is running here (ermrl pid {os.getpid()} on" in r.stdout
    assert re.search(rf"running +{cfgs[0].name}\n", r.stdout)
    assert re.search(rf"restart +{cfgs[1].name}\n", r.stdout)
    assert snapshot(out) == before
    writer.release()
    sweeper.release()
    assert results.holder(cfgs[0].run_dir()) is None and results.holder(out / WORK) is None
