"""The exoskeleton system as one SSP 1.0 archive: ``fmus/ExoSystem.ssp``.

    python -m cosim.exo.system build [--fmus fmus] [--controller FMU] [--out fmus/ExoSystem.ssp]
    python -m cosim.exo.system show [SSP]

The archive (written by the generic :func:`cosim.core.ssp.write`) holds
``SystemStructure.ssd`` and the four FMUs under ``resources/``. The SSD names the instances
``human``, ``plant``, ``controller`` and ``supervisor`` (docs/MODEL.md section 4) and joins
them by the connections below.

Connections (docs/MODEL.md section 4):

    human.{shoulder,elbow}.{qH,dqH}   -> plant.{shoulder,elbow}.{qH,dqH}
    plant.{shoulder,elbow}.THM        -> controller.{shoulder,elbow}.THM
    plant.{shoulder,elbow}.TL         -> controller.{shoulder,elbow}.TL
    controller.{shoulder,elbow}.U     -> plant.{shoulder,elbow}.U
    plant.{Fx,Fy,Tz}                  -> supervisor.{Fx,Fy,Tz}
    plant.{shoulder,elbow}.{THM,qM,dqM,iA} -> supervisor.{shoulder,elbow}.{THM,qM,dqM,iA}
    controller.{shoulder,elbow}.U     -> supervisor.{shoulder,elbow}.U
    supervisor.{shoulder,elbow}.{STO,fallback,U_fallback} -> plant.{shoulder,elbow}.{...}

The order of the exchange the master derives for it (:mod:`cosim.core.order`):
Gauss-Seidel: get human, controller U (no direct feedthrough: the law of the samples at
``t_{k-1}``) and supervisor STO, fallback, U_fallback (likewise) -> set plant qH, dqH -> get
plant (T_HM has direct feedthrough from qH) -> set plant U, STO, fallback, U_fallback -> set
controller THM, TL -> set supervisor (plant outputs, U) -> doStep human, plant, controller,
supervisor: every value at ``t_k`` consistent, the monolithic loop of
:mod:`cosim.exo.monolithic`. Jacobi: the one direct-feedthrough edge, the plant's T_HM at
``t_k``, is computed with ``q_H(t_{k-1})``.

``build(..., supervisor=False)`` (``--no-supervisor``) writes the system without the
supervisor and its connections (the plant's STO and selector inputs then keep their start
value 0: the controller's commands, drives enabled).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Tuple

from cosim.core import ssp
from cosim.core.errors import CosimError, FMUFileError
from cosim.core.ssp import ROOT, Connection, SystemSpec

__all__ = ["COMPONENTS", "CONNECTIONS", "JOINTS", "DEFAULT_SSP", "BUILD_HINT", "build", "read",
           "replace_component", "is_exo_system", "DESIGN_STEP"]

DEFAULT_SSP = ROOT / "fmus" / "ExoSystem.ssp"

#: what to do when the system's archive is missing
BUILD_HINT = "build it with 'python -m cosim.exo.system build' (make fmus/ExoSystem.ssp)"

#: instance name -> FMU file in fmus/ (docs/MODEL.md section 4), in system order
COMPONENTS = {"human": "HumanMotion.fmu", "plant": "ExoPlant.fmu",
              "controller": "FuzzyPDController.fmu", "supervisor": "SafetySupervisor.fmu"}

JOINTS = ("shoulder", "elbow")

#: the design's communication step [s] (the controller and the stiff interaction spring are
#: tuned for it); a step coarser by more than 10x is warned about
DESIGN_STEP = 1e-3

#: said after a connector a component lacks (the controller is the one meant to be swapped)
CONTRACT_HINT = ("; a controller must have inputs shoulder.THM, elbow.THM, shoulder.TL, "
                 "elbow.TL and outputs shoulder.U, elbow.U (docs/MODEL.md section 4)")

DESCRIPTION = ("2-DOF upper-limb exoskeleton under direct force control: wearer motion, plant, "
               "controller and safety supervisor (docs/MODEL.md section 4)")

CONNECTIONS: Tuple[Connection, ...] = tuple(
    [Connection("human", f"{j}.{v}", "plant", f"{j}.{v}") for v in ("qH", "dqH") for j in JOINTS]
    + [Connection("plant", f"{j}.{v}", "controller", f"{j}.{v}") for v in ("THM", "TL")
       for j in JOINTS]
    + [Connection("controller", f"{j}.U", "plant", f"{j}.U") for j in JOINTS]
    + [Connection("plant", v, "supervisor", v) for v in ("Fx", "Fy", "Tz")]
    + [Connection("plant", f"{j}.{v}", "supervisor", f"{j}.{v}")
       for v in ("THM", "qM", "dqM", "iA") for j in JOINTS]
    + [Connection("controller", f"{j}.U", "supervisor", f"{j}.U") for j in JOINTS]
    + [Connection("supervisor", f"{j}.{v}", "plant", f"{j}.{v}") for j in JOINTS
       for v in ("STO", "fallback", "U_fallback")])


def build(out=DEFAULT_SSP, fmu_dir=None, controller=None, name: str = "ExoSystem",
          start_time: float = 0.0, stop_time: float = 3.0, supervisor: bool = True) -> Path:
    """Write the SSP from the built FMUs (``fmu_dir``, default ``fmus/``).

    ``controller`` replaces ``fmus/FuzzyPDController.fmu`` (e.g. a stand-in); ``supervisor``
    False leaves the supervisor and its connections out."""
    fmu_dir = Path(fmu_dir) if fmu_dir else ROOT / "fmus"
    paths = {inst: fmu_dir / fname for inst, fname in COMPONENTS.items()
             if supervisor or inst != "supervisor"}
    connections = [c for c in CONNECTIONS if supervisor or "supervisor" not in
                   (c.start_element, c.end_element)]
    if controller is not None:
        paths["controller"] = Path(controller)
    for inst, path in paths.items():
        if not path.exists():
            raise FMUFileError(f"cannot build the SSP: the FMU of '{inst}' ({path}) does not "
                               "exist; run 'make fmus' first")
    return ssp.write(out, paths, connections, name, DESCRIPTION, start_time, stop_time,
                     CONTRACT_HINT)


def read(path=DEFAULT_SSP) -> SystemSpec:
    """:func:`cosim.core.ssp.read`, saying how to build the archive when it is missing."""
    return ssp.read(path, BUILD_HINT)


def replace_component(system: SystemSpec, instance: str, fmu_path) -> None:
    """Use ``fmu_path`` for ``instance``: the controller checked against its contract first
    (:func:`cosim.exo.contract.check_controller`), any instance against the connections."""
    from cosim.exo.contract import check_controller
    system.replace_component(instance, fmu_path,
                             check_controller if instance == "controller" else None)


def is_exo_system(columns) -> bool:
    """Whether the recorded ``columns`` are those of this system (the wearer's and the
    arm's angles of both joints): what the exoskeleton's summary, metrics and plots need."""
    cols = set(columns)
    return all(f"human.{j}.qH" in cols and f"plant.{j}.qM" in cols for j in JOINTS)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.exo.system",
                                     description="Build or show the system's SSP archive.")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="write the SSP from the built FMUs")
    b.add_argument("--fmus", default=str(ROOT / "fmus"), help="folder with the built FMUs")
    b.add_argument("--controller", help="controller FMU (default: FuzzyPDController.fmu)")
    b.add_argument("--out", default=str(DEFAULT_SSP), help="SSP file to write")
    b.add_argument("--no-supervisor", action="store_true",
                   help="leave the safety supervisor out (the plant's STO and selector inputs "
                   "stay 0)")
    s = sub.add_parser("show", help="print instances and connections")
    s.add_argument("ssp", nargs="?", default=str(DEFAULT_SSP))
    args = parser.parse_args(argv)
    try:
        if args.command == "build":
            out = build(args.out, args.fmus, args.controller,
                        supervisor=not args.no_supervisor)
            print(f"built {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")
        else:
            ssp.show(read(args.ssp))
    except CosimError as err:
        print(f"cosim.exo.system: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
