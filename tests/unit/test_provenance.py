"""Provenance: which code and which kind of CPU made a run (config.json), so that a results folder
can say how many code versions and CPU kinds made its runs. XLA compiles for the CPU's features,
and a cloud VM's model name ('AMD EPYC') is the same for several generations, so the kind is the
vendor, family, model, stepping and flags."""

import json
import shutil
import subprocess
import sys

import pytest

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


ZEN4 = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 17
model name\t: AMD EPYC
stepping\t: 1
flags\t\t: fpu sse2 avx2 fma avx512f

processor\t: 1
vendor_id\t: AuthenticAMD
"""


def test_the_kind_is_the_id_and_the_set_of_flags():
    kind = provenance.parse_cpuinfo(ZEN4)
    assert kind["cpu_id"] == "AuthenticAMD family 25 model 17 stepping 1"
    assert len(kind["cpu_features"]) == 16
    reordered = ZEN4.replace("fpu sse2 avx2 fma avx512f", "avx512f fma fpu avx2 sse2")
    assert provenance.parse_cpuinfo(reordered) == kind  # the order of the flags is no kind
    no_avx512 = ZEN4.replace(" avx512f", "")  # the same name, another generation
    older = ZEN4.replace("model\t\t: 17", "model\t\t: 1")
    kinds = {provenance.parse_cpuinfo(t)["cpu_features"] for t in (ZEN4, no_avx512, older)}
    assert len(kinds) == 3
    assert provenance.parse_cpuinfo("processor\t: 0\nvendor_id\t: X\n") == {}  # no flags: unknown


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/cpuinfo")
def test_config_json_names_the_cpu_kind_at_the_start_and_at_each_resume(tmp_path):
    results.write_config(tmp_path, {"algo": "td3"}, "n", "base", 3, 1)
    results.record_resume(tmp_path, 100)
    info = results.read_config(tmp_path)
    here = provenance.cpu_kind()
    assert here and len(here["cpu_features"]) == 16
    for made in (info["provenance"], info["resumes"][0]):
        assert {k: made[k] for k in here} == here
        assert made["source_sha256"] == provenance.source_sha256()
    assert provenance.cpu_features(info) == here["cpu_features"]
    assert info["resumes"][0]["step"] == 100
