"""JAX's compilation cache for ermrl's runs (ermrl.core.jitcache): where it goes, when it is off, and
that a run served from it trains exactly as one that compiled everything."""

import json
import os
import re
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

from ermrl.core import jitcache
from ermrl.core.jitcache import MAX_BYTES, compile_cache_defaults, machine_tag
from ermrl.studies.executors import child_env
from helpers import snapshot
from test_options import TINY_TRAIN
from test_reliability import without_speed

JAX_CACHE_VARS = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                  "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "JAX_COMPILATION_CACHE_MAX_SIZE")


def test_the_default_folder_is_the_users_cache_and_this_cpus(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    folder = compile_cache_defaults(env)
    assert re.fullmatch(r"[0-9a-f]{12}", machine_tag()) and machine_tag() == machine_tag()
    assert folder == tmp_path / "ermrl" / "jax" / machine_tag() and folder.is_dir()
    assert env == {"XDG_CACHE_HOME": str(tmp_path), "JAX_COMPILATION_CACHE_DIR": str(folder),
                   "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
                   "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1",
                   "JAX_COMPILATION_CACHE_MAX_SIZE": str(MAX_BYTES)}


def test_the_users_own_settings_win(tmp_path):
    env = {"JAX_COMPILATION_CACHE_DIR": "/their/own", "ERMRL_COMPILE_CACHE": str(tmp_path)}
    assert str(compile_cache_defaults(env)) == "/their/own"
    assert env == {"JAX_COMPILATION_CACHE_DIR": "/their/own", "ERMRL_COMPILE_CACHE": str(tmp_path)}
    env = {"ERMRL_COMPILE_CACHE": str(tmp_path / "mine"),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "2"}
    assert compile_cache_defaults(env) == tmp_path / "mine" / machine_tag()
    assert env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] == "2"
    for off in ("off", "OFF", "0", "none"):
        env = {"ERMRL_COMPILE_CACHE": off}
        assert compile_cache_defaults(env) is None and env == {"ERMRL_COMPILE_CACHE": off}


def test_a_folder_that_cannot_be_written_turns_it_off_in_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("in the way")
    env = {"ERMRL_COMPILE_CACHE": str(tmp_path / "file" / "cache")}
    assert compile_cache_defaults(env) is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ermrl: compile cache off: cannot write to ")
    assert "set ERMRL_COMPILE_CACHE to a folder of yours, or to 'off'" in err
    assert env == {"ERMRL_COMPILE_CACHE": "off"}  # the workers started after it say nothing
    assert compile_cache_defaults(env) is None and capsys.readouterr().err == ""
    assert snapshot(tmp_path) == {"file": b"in the way"}


def test_a_sweep_worker_gets_the_cache(monkeypatch, tmp_path):
    for k in (*JAX_CACHE_VARS, "ERMRL_COMPILE_CACHE"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    env = child_env()
    assert env["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "ermrl" / "jax" / machine_tag())
    assert "JAX_COMPILATION_CACHE_DIR" not in os.environ  # the sweep's own process is left alone


def test_a_cached_run_trains_as_one_that_compiled_and_a_damaged_entry_is_mended(tmp_path):
    """The first run fills a fresh cache; the second finds every program in it (it adds no entry)
    and writes the same eval.csv and train.csv, byte for byte but for the speed column. Then an
    entry is cut short as a kill mid-write leaves it: the next run removes it, compiles that
    program and writes it again, and the one after reads every entry without a warning."""
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k not in JAX_CACHE_VARS}
    env["ERMRL_COMPILE_CACHE"] = str(cache)
    folder = cache / machine_tag()

    def train(name):
        exe = Path(sys.executable).with_name("ermrl")
        p = subprocess.run([str(exe), *TINY_TRAIN, "--out", str(tmp_path / name)],
                           capture_output=True, text=True, env=env, timeout=600)
        assert p.returncode == 0, p.stderr
        assert "Error reading persistent compilation cache" not in p.stderr
        return {f.name for f in folder.iterdir()} - {jitcache.INDEX}, p.stderr

    first, log = train("cold")
    assert "compile cache" not in log
    programs = {f.rsplit("-", 2)[0] for f in first if f.endswith("-cache")}
    assert {"jit_train_step", "jit_act", "jit_behaviour"} <= programs
    assert train("warm")[0] == first
    assert (tmp_path / "cold/eval.csv").read_bytes() == (tmp_path / "warm/eval.csv").read_bytes()
    cold, warm = (load_file(tmp_path / d / "policy.safetensors") for d in ("cold", "warm"))
    assert cold.keys() == warm.keys() and all(np.array_equal(cold[k], warm[k]) for k in cold)
    assert without_speed(tmp_path / "cold/train.csv") == without_speed(tmp_path / "warm/train.csv")

    (entry,) = folder.glob("jit_train_step-*-cache")
    data = entry.read_bytes()
    entry.write_bytes(data[:len(data) // 2])
    assert f"removed 1 unreadable entry from {folder}" in train("mended")[1]
    assert zlib.decompress(entry.read_bytes())  # written anew, whole
    assert "compile cache" not in train("after")[1]
    assert (tmp_path / "cold/eval.csv").read_bytes() == (tmp_path / "after/eval.csv").read_bytes()


def test_tilde_and_relative_folders_become_absolute(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    env = {"ERMRL_COMPILE_CACHE": "~/x"}
    assert compile_cache_defaults(env) == tmp_path / "home" / "x" / machine_tag()
    assert env["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "home" / "x" / machine_tag())
    monkeypatch.chdir(tmp_path)
    env = {"ERMRL_COMPILE_CACHE": "rel/../cache"}
    assert compile_cache_defaults(env) == tmp_path / "cache" / machine_tag()
    assert env["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "cache" / machine_tag())
    assert not (tmp_path / "~").exists()


def entries(folder: Path, **files: bytes) -> None:
    """JAX's files: <key>-cache and its <key>-atime (8 bytes, little-endian ns)."""
    folder.mkdir(parents=True, exist_ok=True)
    for key, data in files.items():
        (folder / f"{key}-cache").write_bytes(data)
        (folder / f"{key}-atime").write_bytes((1).to_bytes(8, "little"))


def test_an_entry_cut_short_is_removed_and_a_good_one_kept(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(jitcache, "_zstd", lambda: None)  # as where no zstd module is installed
    folder = tmp_path / machine_tag()
    good = zlib.compress(b"an executable" * 1000)
    entries(folder, jit_good=good, jit_cut=good[:len(good) // 2],
            jit_zstd=jitcache.ZSTD_MAGIC + b"a format this process cannot read")
    (folder / "jit_lost-cache").write_bytes(good)  # killed between JAX's two writes: no -atime
    env = {"ERMRL_COMPILE_CACHE": str(tmp_path)}
    assert compile_cache_defaults(env) == folder
    assert capsys.readouterr().err == (f"ermrl: compile cache: removed 1 unreadable entry from "
                                       f"{folder}; it is compiled and written anew\n")
    names = {p.name for p in folder.iterdir()}
    assert not {"jit_cut-cache", "jit_cut-atime"} & names
    assert {"jit_good-cache", "jit_zstd-cache", "jit_lost-cache", "jit_lost-atime"} <= names
    checked = json.loads((folder / jitcache.INDEX).read_text())["checked"]
    assert sorted(checked) == ["jit_good-cache", "jit_lost-cache"]  # the zstd one is undecided
    # Checked entries are not read again; an unchecked one is, and said nothing of.
    monkeypatch.setattr(jitcache, "readable", lambda p: pytest.fail(f"{p} read again")
                        if p.name in checked else None)
    assert compile_cache_defaults(env) == folder and capsys.readouterr().err == ""
    assert (folder / "jit_good-cache").read_bytes() == good


def test_a_users_own_cache_folder_is_left_alone(tmp_path, capsys):
    entries(tmp_path, jit_cut=zlib.compress(b"x" * 1000)[:10])
    before = snapshot(tmp_path)
    env = {"JAX_COMPILATION_CACHE_DIR": str(tmp_path)}
    assert compile_cache_defaults(env) == tmp_path
    assert snapshot(tmp_path) == before and capsys.readouterr().err == ""


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc/cpuinfo")
def test_the_machine_tag_follows_the_cpu_flags(monkeypatch):
    import builtins
    import io

    real_open, tags = builtins.open, []
    for flags in ("fpu sse avx2", "fpu sse avx2 avx512f"):
        text = f"processor\t: 0\nmodel name\t: Some CPU\nflags\t\t: {flags}\n\nprocessor\t: 1\n"
        monkeypatch.setattr(builtins, "open", lambda p, *a, t=text, **k: io.StringIO(t)
                            if p == "/proc/cpuinfo" else real_open(p, *a, **k))
        tags.append(machine_tag())
    assert tags[0] != tags[1]
