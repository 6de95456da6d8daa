"""A real Ray cluster on this machine (benchmarks/ray_node_loss.py's, small): a head and one
worker node at a time, the sweep's runs held to the worker node. A node that does not see the
sweep's folder is SIGKILLed mid-run (its runs frozen from their first checkpoint until that
reached the driver, so that the kill falls mid-run at any speed), then its replacement, which
sees the folder, and a third finishes. Every eval.csv is byte for byte an undisturbed local
sweep's, and each run that had a checkpoint on the driver when its node died resumed from it,
not from step 0."""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytest.importorskip("ray")
sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))

import ray_node_loss as bench

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").is_file(),
                                reason="finds a node's processes by session in /proc")


@pytest.fixture
def cluster():
    """A head node; stopped (every process of every node's session killed) whatever happens."""
    root = Path(tempfile.mkdtemp(prefix="ermrl-ray-", dir="/tmp"))  # short: Ray's socket paths
    try:
        with bench.Cluster(root) as c:
            yield c
    finally:
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.slow  # 75-100 s on a 2-core machine shared with other work (load 10-15)
def test_runs_of_lost_nodes_resume_from_the_checkpoints_the_driver_holds(cluster, tmp_path):
    grid = bench.write_grid(tmp_path / "grid.toml", [0, 1], 2400, 400)
    calm, lost = tmp_path / "calm", tmp_path / "lost"
    # Side by side with the cluster's sweep: only the timing differs, never the numbers.
    ref = subprocess.Popen([*bench.EXE, "sweep", "--file", str(grid), "--out", str(calm),
                            "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        held, rc, log = bench.node_loss(cluster, grid, lost, [False, True, False])
    finally:
        ref_out = ref.communicate(timeout=600)[0].decode()
    assert ref.returncode == 0, ref_out
    assert rc == 0, log
    assert "2 done, 0 skipped (already done), 0 failed, 2 retried" in log
    assert len(held) == 2 and all(held), held  # each kill came after a checkpoint had arrived
    assert bench.compare(calm, lost) == (2, 2)
    for name in {n for steps in held for n in steps}:
        # After each kill that found its checkpoint on the driver, the run's next resume is from
        # that checkpoint or a later one; a start from step 0 records no resume, so it fails
        # `len(got) > before`. (A checkpoint still on its way to the driver at a kill lands
        # before the retry: a run may resume once where no kill found it.)
        got = bench.resumes(lost / name)
        assert got == sorted(got), (name, got, held, log)  # the driver's checkpoints only advance
        for step, before in (steps[name] for steps in held if name in steps):
            assert len(got) > before and got[before] >= step, (name, got, held, log)
        assert sorted(p.name for p in (lost / name).iterdir()) == [
            "DONE", "config.json", "eval.csv", "policy.safetensors", "train.csv"]
