"""Links in folders someone else made (issue 43): every path ermrl writes in a run, sweep or
report folder, replaced by a symbolic link (or a hard link) to a file or folder outside, is one
line naming it, a non-zero exit, and nothing outside or inside changed. And nothing under src/
writes or deletes a file except through core/folder.py."""

import ast
import os
import shutil
from pathlib import Path

import pytest

from ermrl.cli import main
from ermrl.core import results
from ermrl.core.folder import Folder, UnsafePath
from helpers import snapshot, tiny
from test_sweep import write_grid

SRC = Path(__file__).parents[1] / "src" / "ermrl"


@pytest.fixture(scope="module")
def unfinished(tmp_path_factory) -> Path:
    """A run stopped at its step-200 checkpoint (of 400): what `resume` continues."""
    from ermrl.training import loop

    run = loop.run(tiny(tmp_path_factory.mktemp("base") / "run", env="Pendulum-v1",
                        total_steps=400, checkpoint_every=200, keep_checkpoint=True,
                        record_states=(0, 300)))
    (run / results.DONE).unlink()
    return run


def _outside(tmp_path: Path, folder: bool) -> Path:
    out = tmp_path / "outside"
    if folder:
        (out / "d").mkdir(parents=True)
        (out / "d" / "keep.txt").write_text("mine\n")
        return out / "d"
    out.mkdir()
    (out / "keep.txt").write_text("mine\n")
    return out / "keep.txt"


def _one_line(capsys, *says: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert all(s in err for s in says), err
    return err


# every path a resume writes, and the folders above the files it writes
WRITTEN = [("LOCK", False), ("eval.csv", False), ("train.csv", False), ("config.json", False),
           ("DONE", False), ("policy.safetensors", False), ("checkpoint.safetensors", False),
           ("states", True), ("states/step_0.npz", False), ("tb", True)]


@pytest.mark.parametrize("name, is_dir", WRITTEN)
def test_resume_refuses_a_link_at_each_path_it_writes(tmp_path, capsys, unfinished, name, is_dir):
    run = tmp_path / "run"
    shutil.copytree(unfinished, run)
    target = _outside(tmp_path, is_dir)
    if (run / name).is_dir():
        shutil.copytree(run / name, target, dirs_exist_ok=True)
        shutil.rmtree(run / name)
    elif (run / name).exists():
        shutil.copy(run / name, target)
        (run / name).unlink()
    (run / name).symlink_to(target)
    before, outside = snapshot(run), snapshot(tmp_path / "outside")
    assert main(["resume", str(run)]) == 2
    _one_line(capsys, f"'{run / name}' is a symbolic link")
    assert snapshot(run) == before and snapshot(tmp_path / "outside") == outside
    assert (run / name).is_symlink()  # not removed either: it was not ermrl's


@pytest.mark.parametrize("name", ["eval.csv", "train.csv", "LOCK"])
def test_resume_refuses_a_hard_link_it_would_write_in_place(tmp_path, capsys, unfinished, name):
    run = tmp_path / "run"
    shutil.copytree(unfinished, run)
    target = _outside(tmp_path, False)
    if (run / name).exists():
        shutil.copy(run / name, target)
        (run / name).unlink()
    os.link(target, run / name)
    before = snapshot(tmp_path)
    assert main(["resume", str(run)]) == 2
    _one_line(capsys, f"'{run / name}' has 2 names")
    assert snapshot(tmp_path) == before


def test_overwrite_checks_the_whole_folder_before_it_removes_anything(tmp_path, capsys,
                                                                      unfinished):
    run = tmp_path / "run"
    shutil.copytree(unfinished, run)
    (run / "states" / "more").symlink_to(_outside(tmp_path, True), target_is_directory=True)
    before = snapshot(tmp_path)
    assert main(["train", "--env", "Pendulum-v1", "--total-steps", "400", "--overwrite",
                 "--out", str(run), "--no-progress"]) == 2
    _one_line(capsys, f"'{run / 'states' / 'more'}' is a symbolic link")
    assert snapshot(tmp_path) == before  # eval.csv and train.csv still there


@pytest.fixture
def sweep(tmp_path):
    grid = write_grid(tmp_path / "g.toml", algos=[], envs=["Pendulum-v1"], seeds=[0],
                      random=True, overrides={"total_steps": 100, "eval_every": 100,
                                              "eval_episodes": 1})
    return grid, tmp_path / "runs"


@pytest.mark.parametrize("name, is_dir", [("_sweep", True), ("_sweep/LOCK", False),
                                          ("_sweep/random-Pendulum-v1-s0.log", False),
                                          ("_sweep/random-Pendulum-v1-s0.json", False),
                                          ("random-Pendulum-v1-s0", True),
                                          ("sweep.json", False), ("analysis.json", False)])
def test_a_sweep_refuses_a_link_at_each_path_it_writes(tmp_path, capsys, sweep, name, is_dir):
    grid, out = sweep
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).symlink_to(_outside(tmp_path, is_dir))
    before = snapshot(tmp_path / "outside")
    assert main(["sweep", "--file", str(grid), "--out", str(out)]) != 0
    assert f"'{out / name}' is a symbolic link" in capsys.readouterr().err
    assert snapshot(tmp_path / "outside") == before


@pytest.mark.parametrize("name, is_dir", [("report", True), ("report/report.html", False),
                                          ("report/runs.csv", False)])
def test_a_report_refuses_a_link_where_it_writes(tmp_path, capsys, sweep, name, is_dir):
    grid, out = sweep
    assert main(["sweep", "--file", str(grid), "--out", str(out)]) == 0
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).symlink_to(_outside(tmp_path, is_dir))
    capsys.readouterr()
    before = snapshot(tmp_path / "outside")
    assert main(["report", str(out), "--reps", "100"]) == 2
    _one_line(capsys, f"'{out / name}' is a symbolic link")
    assert snapshot(tmp_path / "outside") == before


@pytest.mark.parametrize("how", ["write", "append", "remove", "lock", "make"])
def test_the_folder_module_never_follows_a_linked_parent(tmp_path, how):
    root, target = tmp_path / "root", _outside(tmp_path, True)
    root.mkdir()
    (root / "sub").symlink_to(target, target_is_directory=True)
    sub = Folder(root).sub("sub")
    act = {"write": lambda: sub.write("keep.txt", b"x"), "append": lambda: sub.append("keep.txt"),
           "remove": lambda: sub.remove("keep.txt"), "lock": lambda: sub.open_lock("LOCK"),
           "make": lambda: sub.sub("deeper").make()}[how]
    with pytest.raises(UnsafePath, match="is a symbolic link"):
        act()
    assert sorted(p.name for p in target.iterdir()) == ["keep.txt"]
    assert (target / "keep.txt").read_text() == "mine\n"


# What writes or deletes a file: os's and shutil's calls, a path's or a file's methods, open()
# with a mode that writes, and the writers of numpy, matplotlib and imageio. core/folder.py is the
# one module allowed; each other use is listed with the reason it touches no folder of a run.
OS = {"unlink", "remove", "replace", "rename", "rmdir", "removedirs", "mkdir", "makedirs",
      "ftruncate", "truncate", "pwrite", "write", "link", "symlink", "mkfifo"}
SHUTIL = {"rmtree", "move", "copy", "copy2", "copyfile", "copytree"}
METHODS = {"write_text", "write_bytes", "unlink", "rmdir", "mkdir", "touch", "rename",
           "symlink_to", "hardlink_to", "truncate", "savez", "save", "savefig", "imwrite",
           "imsave", "tofile"}
ALLOWED = {
    # the lock file's text, through a descriptor folder.open_lock opened and checked
    ("core/locks.py", "ftruncate"), ("core/locks.py", "pwrite"),
    # CsvLog's rows gathered in a StringIO, emptied after each is written
    ("core/results.py", "truncate"),
    # np.savez, savefig and imsave into an in-memory buffer, written whole by the folder module
    ("core/results.py", "savez"), ("reports/plots.py", "savefig"),
    ("training/video.py", "imsave"),
    # imageio encodes into a private temporary folder (it needs a path), then folder.write
    ("training/video.py", "imwrite"),
    # safetensors' save() returns bytes; the folder module writes them
    ("training/checkpoint.py", "save"), ("training/policy.py", "save"),
    # a DataFrame's rename of columns
    ("reports/plots.py", "rename"),
}


def _ours(tree: ast.Module) -> set[str]:
    """Names in the file that are ermrl's own (its modules and functions): they write, if at
    all, through the folder module, which is what is checked."""
    names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("ermrl"):
            names |= {a.asname or a.name for a in n.names}
    return names


def _writes(path: Path, root: Path = SRC) -> set[tuple[str, str, int]]:
    found, tree = set(), ast.parse(path.read_text())
    ours = _ours(tree)
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) \
            else None
        if (owner or name) in ours:
            continue
        writes = (_opens_to_write(node, owner) if name == "open" else name in OS
                  if owner == "os" else name in SHUTIL if owner == "shutil"
                  else isinstance(f, ast.Attribute) and name in METHODS)
        if writes:
            found.add((str(path.relative_to(root)), name, node.lineno))
    return found


def _opens_to_write(call: ast.Call, owner: str | None) -> bool:
    """open(p, mode), Path.open(mode) and os.open(p, flags), by their mode or flags."""
    at = 0 if owner not in (None, "os", "io") else 1  # a Path's open takes the mode first
    given = [*call.args[at:at + 1], *(k.value for k in call.keywords if k.arg in ("mode",
                                                                                  "flags"))]
    if not given:
        return False  # the default mode reads
    if isinstance(given[0], ast.Constant):
        return bool(set(str(given[0].value)) & set("wax+"))
    flags = ast.unparse(given[0])  # os.open's flags: anything beyond O_RDONLY writes
    return "O_RDONLY" not in flags or "O_CREAT" in flags or "O_TRUNC" in flags


def test_nothing_under_src_writes_a_file_but_the_folder_module():
    found = set()
    for path in SRC.rglob("*.py"):
        if path != SRC / "core" / "folder.py":
            found |= _writes(path)
    unexplained = sorted(f for f in found if f[:2] not in ALLOWED)
    assert not unexplained, f"writes outside core/folder.py: {unexplained}"


def test_the_scan_finds_what_it_looks_for(tmp_path):
    """The scan itself, on code that writes in each way it knows (it must not pass vacuously),
    and reads in ways it must let pass."""
    probe = tmp_path / "probe.py"
    probe.write_text("import os, shutil\nfrom pathlib import Path\np = Path('x')\n"
                     "p.write_text('a')\nopen('x', 'w')\nos.unlink('x')\nshutil.rmtree('x')\n"
                     "os.open('x', os.O_WRONLY)\nos.replace('a', 'b')\np.open('a')\n"
                     "open('x')\np.open('rb')\nos.open('x', os.O_RDONLY)\n's'.replace('a', 'b')\n")
    names = sorted(n for _, n, _ in _writes(probe, tmp_path))
    assert names == ["open", "open", "open", "replace", "rmtree", "unlink", "write_text"]


def test_a_fifo_where_a_log_goes_is_refused_without_waiting(tmp_path):
    os.mkfifo(tmp_path / "x.log")
    with pytest.raises(UnsafePath, match="is not a regular file"):
        Folder(tmp_path).append("x.log", truncate_to=0)


def test_a_log_shorter_than_its_cut_is_refused_never_padded(tmp_path):
    (tmp_path / "eval.csv").write_text("step\n")
    with pytest.raises(UnsafePath, match="is shorter than the 50 bytes"):
        Folder(tmp_path).append("eval.csv", truncate_to=50)
    assert (tmp_path / "eval.csv").read_text() == "step\n"


def test_overwrite_replaces_a_hard_linked_log_without_writing_into_it(tmp_path, unfinished):
    """The logs go whole under --overwrite (unlinked), so a hard link to them is no hazard."""
    run = tmp_path / "run"
    shutil.copytree(unfinished, run)
    target = _outside(tmp_path, False)
    shutil.copy(run / "eval.csv", target)
    (run / "eval.csv").unlink()
    os.link(target, run / "eval.csv")
    before = target.read_bytes()
    assert main(["train", "--env", "Pendulum-v1", "--total-steps", "200", "--warmup-steps",
                 "100", "--eval-every", "100", "--eval-episodes", "1", "--hidden-sizes", "8",
                 "8", "--overwrite", "--out", str(run), "--no-progress"]) == 0
    assert target.read_bytes() == before and os.stat(target).st_nlink == 1
