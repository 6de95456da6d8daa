"""`python -m ermrl.worker CONFIG.json`: one run of a sweep, in its own process.

A run gets a process of its own so that a crash (or a kill) takes down that run only, and so that
its thread settings are fixed before JAX is imported. Exit 0 when the run is done; otherwise the
last line on stderr says why.
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path

from ermrl.errors import ErmrlError


def main(argv: list[str]) -> int:
    from ermrl.config import from_dict
    from ermrl.loop import run

    try:
        cfg = from_dict(json.loads(Path(argv[0]).read_text()))
        run(cfg)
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
