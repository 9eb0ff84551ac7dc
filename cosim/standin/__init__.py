"""A controller stand-in FMU (docs/MODEL.md section 4): conventional PD + PI, for the master's tests.

    python -m cosim.standin [--dest DIR]      # writes DIR/CosimStandInController.fmu
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
NAME = "CosimStandInController"


def build(dest) -> Path:
    """Build ``dest/CosimStandInController.fmu`` with pythonfmu and return its path."""
    from pythonfmu.builder import FmuBuilder

    from fmu_common import fmu_frontend

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    fmu = Path(FmuBuilder.build_FMU(HERE / f"{NAME}.py", dest=dest,
                                    project_files=[HERE / "cosim_standin_model.py",
                                                   HERE / "cosim_standin_slave_base.py"]))
    return fmu_frontend.install(fmu)    # our front-end, as every FMU of the project


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.standin", description=__doc__)
    parser.add_argument("--dest", default="fmus", help="output folder")
    args = parser.parse_args(argv)
    print(f"built {build(args.dest)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
