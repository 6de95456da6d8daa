"""`python -m ermrl.studies.worker CONFIG.json`: one run of a sweep, in its own process.

A run gets a process of its own so that a crash (or a kill) takes down that run only, and so that
its thread settings are fixed before JAX is imported. A run folder with a checkpoint is resumed
from it. Exit 0 when the run is done; otherwise the last line on stderr says why.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import traceback
from pathlib import Path

from ermrl.core.errors import ErmrlError


def main(argv: list[str]) -> int:
    from ermrl.core.importpath import drop_implicit_cwd

    drop_implicit_cwd()  # before anything imports a grid's env
    from ermrl.core import results
    from ermrl.training import checkpoint, plugins
    from ermrl.training.loop import resume, run

    if hasattr(os, "sched_getaffinity"):  # the pool's placement, for its log and its tests
        print(f"worker pid {os.getpid()} on cores {sorted(os.sched_getaffinity(0))}", flush=True)
    try:
        config = json.loads(Path(argv[0]).read_text())  # the sweep's, from the user's grid
        cfg = plugins.config_from_dict(config)
        d = cfg.run_dir()
        if results.is_done(d):
            return 0
        if (d / checkpoint.FILENAME).is_file():
            # an earlier attempt got this far: continue exactly from there. The env and the
            # kinds are the sweep's own (its grid, named by the user; plan() checked the folder
            # holds them).
            module = cfg.env.partition(":")[0] if ":" in cfg.env else None
            resume(d, allow_import=(*((module,) if module else ()), *plugins.modules(config)))
        else:  # new, or an earlier attempt died before its first checkpoint
            run(dataclasses.replace(cfg, overwrite=(d / results.CONFIG).is_file()))
    except ErmrlError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.exit_code
    except Exception as e:
        traceback.print_exc()
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
