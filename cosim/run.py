"""Run a scenario or the paper's protocol: the command line of :mod:`cosim.cli`.

    python cosim/run.py --help
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path.pop(0)          # cosim/ itself must not shadow top-level module names
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
