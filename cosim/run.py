"""Run a scenario or the paper's protocol: ``python cosim/run.py --help`` (cosim/cli.py).

    python cosim/run.py SCENARIO [--out DIR] [--controller FMU] [--algorithm jacobi|gauss-seidel]
                        [--stop-time S] [--step H] [--set INSTANCE.VARIABLE=VALUE ...]
    python cosim/run.py paper [--out DIR] [--jobs 2]
    python cosim/run.py --list

SCENARIO is a name in cosim/scenarios/ (default, jacobi, pd, load10, long) or a .toml path.
Writes DIR/results.csv, DIR/metrics.json and DIR/plots.png (default DIR: out/SCENARIO).

Exit status: 0 done; 2 refused before the first step (unknown scenario, malformed TOML,
unknown variable, value out of range, missing FMU, step <= 0, stop before start, a parameter
an FMU refused when initialization ended); 1 an FMU failed during the run (the rows computed
until then are written). Every error is one line on stderr, without a traceback.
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
    from cosim import procexit
    procexit.exit(main())       # os._exit after the Python clean-up: see cosim/procexit.py
