"""A run folder's `module:Class` env is code: it is imported only on the user's word (issue 43).
Each case ships an `evil.py` that would leave a marker file when imported, beside the folder and
in the current folder, and checks that nothing imported it and nothing in the folder changed."""

import os
import subprocess
import sys
from pathlib import Path

from ermrl.core.importpath import drop_implicit_cwd
from ermrl.reports.report import ReportArgs
from ermrl.reports.report_html import make_report
from helpers import ermrl, snapshot
from test_report import edit_config, fake_run

EVIL = "import pathlib\npathlib.Path(__file__).with_name('IMPORTED').write_text('ran')\n"


def _folder(tmp_path: Path, done: bool = False) -> Path:
    (tmp_path / "evil.py").write_text(EVIL)
    name = fake_run(tmp_path / "runs", "td3", "base", "Pendulum-v1", 0, [0.0, 1.0], done=done)
    run = tmp_path / "runs" / name
    edit_config(run, lambda info: info["config"].update(env="evil:X"))
    return run


def test_resume_and_evaluate_refuse_a_folders_import_and_change_nothing(tmp_path):
    run = _folder(tmp_path)
    before = snapshot(run)
    for cmd in (["resume", str(run)], ["evaluate", str(run)]):
        r = ermrl(*cmd, cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert "would import the module 'evil'" in r.stderr and "--allow-import evil" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    # the same through `python -m`, which puts the current folder first on sys.path, and with an
    # empty PYTHONPATH entry, which adds it too
    env = {**os.environ, "PYTHONPATH": os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, "-m", "ermrl.cli", "evaluate", str(run)], cwd=tmp_path,
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2 and "--allow-import evil" in r.stderr
    assert not (tmp_path / "IMPORTED").exists() and snapshot(run) == before


def test_allowed_the_import_comes_from_the_import_path_never_the_current_folder(tmp_path):
    run = _folder(tmp_path)
    r = subprocess.run([sys.executable, "-m", "ermrl.cli", "resume", str(run),
                        "--allow-import", "evil"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "cannot import module 'evil'" in r.stderr
    assert not (tmp_path / "IMPORTED").exists()
    # named on PYTHONPATH by the user, it is imported
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "ermrl.cli", "resume", str(run),
                        "--allow-import", "evil"], cwd=tmp_path, capture_output=True, text=True,
                       env=env, timeout=300)
    assert (tmp_path / "IMPORTED").exists(), r.stderr


def test_the_report_never_imports(tmp_path, monkeypatch):
    run = _folder(tmp_path, done=True)
    monkeypatch.syspath_prepend(str(tmp_path))  # importable, if anything tried
    make_report(ReportArgs(run.parent, out=tmp_path / "report", reps=100, videos=True))
    md = (tmp_path / "report" / "report.md").read_text()
    assert "not filmed (its env would import the module 'evil'; ermrl report never imports" in md
    assert not (tmp_path / "IMPORTED").exists()


def test_drop_implicit_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", ["", str(tmp_path), "/usr/lib/python3"])
    monkeypatch.setenv("PYTHONPATH", "")
    drop_implicit_cwd()
    assert sys.path == ["/usr/lib/python3"]
    monkeypatch.setattr(sys, "path", ["", str(tmp_path), "/usr/lib/python3"])
    monkeypatch.setenv("PYTHONPATH", ".")  # named by the user: kept
    drop_implicit_cwd()
    assert sys.path == ["", str(tmp_path), "/usr/lib/python3"]
