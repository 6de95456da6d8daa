"""Faults real sweeps meet: a full disk at each write site (exit 4, one line, the last good
checkpoint intact, an exact resume once space is back)."""

import errno

import pytest

from ermrl.cli import main
from ermrl.core import results
from ermrl.core.damage import damage
from ermrl.core.folder import Folder
from ermrl.training import checkpoint
from test_reliability import RUN, without_speed

ARGS = ["train", "--algo", "td3", *RUN]


def full_disk_at(monkeypatch, module, name: str, after: int, file: str | None = None) -> None:
    """The `after`+1-th call of module.name (with `file`: of Folder.write on that file) fails as
    a full disk would."""
    real, calls = getattr(module, name), [0]

    def failing(*a, **k):
        if file is not None and a[1] != file:
            return real(*a, **k)
        calls[0] += 1
        if calls[0] > after:
            where = str(a[0] / a[1]) if file is not None else str(a[0]) if a else None
            raise OSError(errno.ENOSPC, "No space left on device", where)
        return real(*a, **k)

    monkeypatch.setattr(module, name, failing)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    ref = tmp_path_factory.mktemp("ref") / "run"
    assert main([*ARGS, "--out", str(ref)]) == 0
    return ref


def test_full_disk_at_a_checkpoint_keeps_the_last_and_resumes_exactly(tmp_path, capsys,
                                                                      monkeypatch, reference):
    cut = tmp_path / "cut"
    with monkeypatch.context() as m:
        full_disk_at(m, Folder, "write", after=2, file=checkpoint.FILENAME)
        assert main([*ARGS, "--out", str(cut)]) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ermrl train: error: writing '")
    assert "No space left on device (errno 28)" in err and f"ermrl resume {cut}" in err
    assert checkpoint.saved_step(cut) == "600" and not results.is_done(cut)
    assert not [p for p in cut.iterdir() if p.name.endswith(".tmp")]  # no partial file left
    assert main(["resume", str(cut)]) == 0
    assert (cut / "eval.csv").read_bytes() == (reference / "eval.csv").read_bytes()
    assert without_speed(cut / "train.csv") == without_speed(reference / "train.csv")


def test_full_disk_in_a_csv_row_resumes_exactly(tmp_path, capsys, monkeypatch, reference):
    cut = tmp_path / "cut"
    with monkeypatch.context() as m:
        full_disk_at(m, results.CsvLog, "row", after=9)
        assert main([*ARGS, "--out", str(cut)]) == 4
    assert "No space left on device" in capsys.readouterr().err
    assert main(["resume", str(cut)]) == 0
    assert (cut / "eval.csv").read_bytes() == (reference / "eval.csv").read_bytes()


@pytest.mark.parametrize("site", ["config", "policy"])
def test_full_disk_elsewhere_is_one_line_exit_4(tmp_path, capsys, monkeypatch, site):
    from ermrl.training import policy

    out = tmp_path / "run"
    file = results.CONFIG if site == "config" else policy.FILENAME
    with monkeypatch.context() as m:
        full_disk_at(m, Folder, "write", after=0, file=file)
        assert main([*ARGS, "--total-steps", "400", "--out", str(out)]) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device (errno 28)" in err
    assert not results.is_done(out)


def test_damaged_folders_are_reported_refused_and_redone_on_request(tmp_path, capsys):
    import json

    from test_sweep import write_grid

    grid = write_grid(tmp_path / "g.toml", algos=[], envs=["Pendulum-v1"], seeds=[0, 1, 2, 3],
                      random=True, overrides={"total_steps": 200, "eval_every": 100,
                                              "eval_episodes": 1})
    out = tmp_path / "runs"
    assert main(["sweep", "--file", str(grid), "--out", str(out), "--workers", "2"]) == 0
    runs = [out / f"random-Pendulum-v1-s{s}" for s in range(4)]
    runs[0].joinpath("config.json").write_text('{"config": {"algo": "rand')  # cut short
    lines = runs[1].joinpath("eval.csv").read_text().splitlines()
    runs[1].joinpath("eval.csv").write_text("\n".join([*lines[:2], "\x00garbage", *lines[3:]]))
    runs[2].joinpath("eval.csv").unlink()  # DONE without its evaluations
    capsys.readouterr()

    rep = tmp_path / "report"
    assert main(["report", str(out), "--out", str(rep), "--reps", "100"]) == 0
    said = capsys.readouterr().out
    assert "(1 runs done, 0 unfinished, 0 missing, 3 damaged)" in said
    assert f"damaged {runs[0]}: config.json cannot be read (JSONDecodeError" in said
    assert f"damaged {runs[1]}: eval.csv line 3 is garbled" in said
    assert f"damaged {runs[2]}: DONE but no eval.csv" in said
    status = (rep / "runs.csv").read_text()
    assert status.count(",damaged,") == 3 and "Random" in (rep / "table1_final.md").read_text()

    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != "LOCK"}
    assert main(["sweep", "--file", str(grid), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is damaged (" in err and "--redo-damaged" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != "LOCK"} == before

    for cmd in (["resume", str(runs[0])], ["evaluate", str(runs[0])]):
        assert main(cmd) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "is corrupt" in err

    assert main(["sweep", "--file", str(grid), "--out", str(out), "--redo-damaged"]) == 0
    said = capsys.readouterr().out
    assert "3 damaged to redo" in said and "3 done, 1 skipped" in said
    assert all(damage(r) is None and results.is_done(r) for r in runs)
    assert json.loads(runs[0].joinpath("config.json").read_text())["config"]["seed"] == 0
