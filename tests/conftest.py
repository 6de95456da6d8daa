import atexit
import os
import shutil
import tempfile

import pytest

from ermrl.core.jitcache import compile_cache_defaults
from ermrl.core.threads import single_thread_defaults

# One thread per test process keeps runs reproducible and CI's two cores shared fairly; the same
# defaults `ermrl train` sets.
single_thread_defaults()
# JAX's compilation cache as `ermrl train` has it, in a folder of this session's (the first
# process makes it and removes it at exit; pytest-xdist's workers and every run they start share
# it): the same programs compile once, not again in each training process the tests start.
if "ERMRL_COMPILE_CACHE" not in os.environ:
    os.environ["ERMRL_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="ermrl-test-jit-")
    atexit.register(shutil.rmtree, os.environ["ERMRL_COMPILE_CACHE"], True)
compile_cache_defaults()
os.environ.setdefault("JAX_PLATFORMS", "cpu")


@pytest.fixture(autouse=True)
def own_core_locks(tmp_path_factory, monkeypatch):
    """Each test claims and announces cores (executors, `--cpu auto`) in a lock folder of its own:
    tests side by side (pytest -n 2), or a sweep of the user's, never take each other's cores."""
    monkeypatch.setenv("ERMRL_CORE_LOCKS", str(tmp_path_factory.mktemp("core-locks")))


@pytest.fixture(autouse=True)
def sb3_logs_in_tmp(tmp_path_factory, monkeypatch):
    """SB3's learn() makes an empty SB3-<date> folder in the system's temp dir when it has no
    logger of its own: keep those inside pytest's temp folders, not the user's /tmp."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))
