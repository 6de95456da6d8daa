"""Provenance: which code made a run (config.json), so that a results folder can say how many code
versions made its runs."""

import json
import shutil
import subprocess

from ermrl.core import provenance, results


def test_source_hash_follows_the_package_files(tmp_path):
    pkg = tmp_path / "pkg"
    shutil.copytree(provenance.PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = provenance.source_sha256.__wrapped__(pkg)
    assert before == provenance.source_sha256.__wrapped__(pkg)  # deterministic
    (pkg / "__pycache__").mkdir(exist_ok=True)
    (pkg / "__pycache__" / "x.py").write_text("ignored")
    (pkg / "notes.txt").write_text("not source")
    assert provenance.source_sha256.__wrapped__(pkg) == before
    (pkg / "training/loop.py").write_text((pkg / "training/loop.py").read_text() + "\n# changed\n")
    assert provenance.source_sha256.__wrapped__(pkg) != before


def test_config_json_names_the_code_and_the_cpu(tmp_path):
    # git's state is read once per process (what was checked out when the code was loaded);
    # read it now, as a run started now would
    provenance.git_state.cache_clear()
    results.write_config(tmp_path, {"algo": "td3"}, "n", "base", 3, 1)
    info = json.loads((tmp_path / results.CONFIG).read_text())
    prov = info["provenance"]
    assert prov["source_sha256"] == provenance.source_sha256()
    assert len(prov["source_sha256"]) == 64 and prov["cpu"] and prov["python"]
    assert provenance.code_id(info) == prov["source_sha256"]
    assert provenance.code_id({"config": {}}) is None  # a run from before provenance
    inside = subprocess.run(["git", "-C", str(provenance.PACKAGE), "rev-parse", "HEAD"],
                            capture_output=True, text=True)
    if inside.returncode == 0:  # the tests run from a checkout: the commit is recorded
        assert prov["git"]["commit"] == inside.stdout.strip()
        assert isinstance(prov["git"]["dirty"], bool)
    results.record_resume(tmp_path, 1234)
    info = json.loads((tmp_path / results.CONFIG).read_text())
    assert info["resumes"][0]["step"] == 1234
    assert info["resumes"][0]["source_sha256"] == prov["source_sha256"]
