"""A sweep's plan: its parameter points (the grid's product or the seeded sample), every value
checked against the model descriptions before any run, the runs (points x controllers) and
the system they run on."""
from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Dict, List, Sequence

from cosim.core.errors import ConfigurationError
from cosim.core.settings import parse_value, resolve_settings
from cosim.core.ssp import ROOT
from cosim.exo.system import COMPONENTS, DEFAULT_SSP
from cosim.studies import batch
from cosim.studies.batch import Run
from cosim.studies.errors import SweepError
from cosim.studies.sweep_spec import FREQ, LOAD, SweepSpec, controller_settings

__all__ = ["points", "check_names", "check_values", "plan", "columns_for", "system_path"]


# ============================================================================ the plan
def points(spec: SweepSpec) -> List[Dict[str, object]]:
    """The parameter points: the grid's Cartesian product, or the seeded sample."""
    if spec.sample:
        import numpy as np
        rng = np.random.default_rng(spec.sample["seed"])
        names = sorted(spec.sample["ranges"])
        lo = np.array([spec.sample["ranges"][n][0] for n in names])
        hi = np.array([spec.sample["ranges"][n][1] for n in names])
        u = rng.random((spec.sample["n"], len(names)))
        return [{n: float(v) for n, v in zip(names, lo + (hi - lo) * row)} for row in u]
    names = sorted(spec.grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(spec.grid[n]
                                                                      for n in names))]


def _start(system, name: str):
    inst, _, var = name.partition(".")
    v = system.components[inst].variables.get(var) if inst in system.components else None
    return None if v is None or v.start is None else v.start


def check_names(system, names: Sequence[str]) -> None:
    """Refuse (ConfigurationError) a name the system cannot set; values are the runs'."""
    for name in names:
        if name == "controller.fuzzy":
            raise SweepError("controller.fuzzy is chosen by --controllers (pd = false, fuzzy = "
                             "true); do not sweep or set it")
        start = _start(system, name)
        resolve_settings(system, {name: start if start is not None else 0.0})


def check_values(spec: SweepSpec, system) -> None:
    """Every fixed value, grid value and sample bound parsed and checked against the model
    descriptions (type, ``min``/``max``) before any run: refused with the variable named."""
    for name, value in spec.fixed.items():
        resolve_settings(system, {name: value})
    for name, values in spec.grid.items():
        for value in values:
            try:
                resolve_settings(system, {name: value})
            except ConfigurationError as err:
                raise SweepError(f"grid value of {name}: {err}") from None
    for name, bounds in (spec.sample["ranges"].items() if spec.sample else ()):
        for value in bounds:
            try:
                resolve_settings(system, {name: value})
            except ConfigurationError as err:
                raise SweepError(f"sample range of {name}: {err}") from None


def plan(spec: SweepSpec, system, gains: dict) -> List[Run]:
    """Every run of the sweep: points x controllers, in that order (:func:`batch.plan`)."""
    check_names(system, list(spec.fixed) + spec.parameters)
    check_values(spec, system)

    def settings_for(ctrl, values):
        case = {}
        for name in (LOAD, FREQ):
            raw = values.get(name, _start(system, name))
            v = parse_value(raw) if raw is not None else math.nan
            case[name] = float(v) if isinstance(v, (int, float)) else math.nan
        s, note = controller_settings(gains, ctrl, case[LOAD], case[FREQ])
        grid_gains = [k for k in values if k.startswith("controller.")]
        if grid_gains:
            note += f"; {', '.join(grid_gains)} from the sweep"
        return s, note

    runs = batch.plan(points(spec), spec.controllers, spec.experiment, settings_for,
                      fixed=spec.fixed)
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        raise SweepError("the sweep has the same run twice (repeated values in a grid list?)")
    return runs


# ============================================================================ runs.csv
def columns_for(spec: SweepSpec) -> List[str]:
    return batch.columns_for(spec.parameters)


# ============================================================================ the system
def system_path(spec: SweepSpec, out: Path) -> Path:
    """The SSP: the spec's, else fmus/ExoSystem.ssp if current, else built into ``out``."""
    from cosim.exo import system as ssp
    if spec.system is not None:
        return spec.system
    fmus = [ROOT / "fmus" / n for n in COMPONENTS.values()]
    if DEFAULT_SSP.exists() and all(f.exists() and f.stat().st_mtime <= DEFAULT_SSP.stat().st_mtime
                                    for f in fmus):
        return DEFAULT_SSP
    missing = [f for f in fmus if not f.exists()]
    if missing:
        from cosim.core.errors import FMUFileError
        raise FMUFileError(f"{missing[0].relative_to(ROOT)} is not built; run 'make fmus'")
    out.mkdir(parents=True, exist_ok=True)
    return ssp.build(out / "ExoSystem.ssp")
