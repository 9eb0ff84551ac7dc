"""A sweep's spec: the TOML file (format in :mod:`cosim.studies.sweep`), the ``--grid`` and
``--set`` options, and the tuned-gains file each run's controller settings come from."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from cosim.core.master import Experiment
from cosim.core.settings import parse_value
from cosim.core.ssp import ROOT
from cosim.studies.errors import SweepError
from cosim.studies.scenarios import check_keys, experiment_options, toml_path

__all__ = ["SweepSpec", "SWEEP_DIR", "CONTROLLERS", "JOINTS", "LOAD", "FREQ", "DEFAULT_GAINS",
           "spec_names", "load_spec", "spec_from_dict", "controllers_option",
           "parse_grid_option", "parse_set_option", "load_gains", "pd_gains",
           "controller_settings"]

SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"
CONTROLLERS = ("pd", "fuzzy")
JOINTS = ("shoulder", "elbow")
LOAD, FREQ = "plant.m_load", "human.frequency"
DEFAULT_GAINS = ROOT / "controller_fmu" / "tuned_gains.toml"

_TOP = {"description", "system", "controllers", "gains", "experiment", "fixed", "grid", "sample",
        "tune", "ablation"}


# ============================================================================ the spec
@dataclass(frozen=True)
class SweepSpec:
    name: str
    description: str = ""
    system: Optional[Path] = None             # None: fmus/ExoSystem.ssp (built if needed)
    controllers: Tuple[str, ...] = CONTROLLERS
    gains: Path = DEFAULT_GAINS
    experiment: Experiment = Experiment()
    fixed: Dict[str, object] = field(default_factory=dict)
    grid: Dict[str, List[object]] = field(default_factory=dict)
    sample: Optional[Dict[str, object]] = None     # {"n", "seed", "ranges": {name: (lo, hi)}}
    tune: Dict[str, object] = field(default_factory=dict)
    path: Optional[Path] = None
    #: beside every fuzzy run its scheduler frozen, at the initial and at the run-mean gains
    ablation: bool = False

    @property
    def parameters(self) -> List[str]:
        """The swept parameters (runs.csv columns), sorted."""
        names = self.sample["ranges"] if self.sample else self.grid
        return sorted(names)


def spec_names() -> List[str]:
    return sorted(p.stem for p in SWEEP_DIR.glob("*.toml"))


def _spec_path(name_or_path) -> Path:
    return toml_path(name_or_path, SWEEP_DIR, "sweep spec", "a name of cosim/studies/sweeps/",
                     spec_names(), SweepError, matches=2)


def _keys(where, table, allowed):
    check_keys(where, table, allowed, SweepError)


def _value(where: str, raw) -> object:
    if isinstance(raw, (dict, list)):
        raise SweepError(f"{where}: expected a number, true/false or an expression such as "
                         f"\"1/3\", got {raw!r}")
    v = parse_value(raw)
    return float(v) if isinstance(v, int) and not isinstance(v, bool) else v


def controllers_option(where: str, raw) -> Tuple[str, ...]:
    items = [c.strip() for c in (raw.split(",") if isinstance(raw, str) else raw)]
    if not items or any(c not in CONTROLLERS for c in items) or len(set(items)) != len(items):
        raise SweepError(f"{where}: controllers must be some of {', '.join(CONTROLLERS)} (each "
                         f"once), got {raw!r}")
    return tuple(items)


def load_spec(name_or_path) -> SweepSpec:
    """Read a sweep spec by name (cosim/studies/sweeps/NAME.toml) or path; refuse what is malformed."""
    path = _spec_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{path}: malformed TOML ({err}); fix the file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SweepError(f"cannot read sweep spec {path}: {err}") from None
    return spec_from_dict(data, path.stem, path)


def spec_from_dict(data: dict, name: str = "sweep", path: Optional[Path] = None) -> SweepSpec:
    where = str(path) if path else name
    _keys(where, data, _TOP)
    for table in ("experiment", "fixed", "grid", "sample", "tune"):
        if table in data and not isinstance(data[table], dict):
            raise SweepError(f"{where}: [{table}] must be a table")
    kw = experiment_options(where, data, SweepError)
    fixed = {str(k): _value(f"{where} [fixed] {k}", v) for k, v in data.get("fixed", {}).items()}
    grid = {}
    for k, values in data.get("grid", {}).items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: [grid] {k} must be a non-empty list of values, got "
                             f"{values!r}")
        grid[str(k)] = [_value(f"{where} [grid] {k}", v) for v in values]
    sample = None
    if "sample" in data:
        s = dict(data["sample"])
        if grid:
            raise SweepError(f"{where}: give [grid] or [sample], not both")
        n, seed = s.pop("n", None), s.pop("seed", None)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SweepError(f"{where}: sample.n must be a whole number >= 1, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise SweepError(f"{where}: sample.seed must be a whole number (the sample is "
                             f"reproducible), got {seed!r}")
        ranges = {}
        for k, r in s.items():
            if not (isinstance(r, list) and len(r) == 2):
                raise SweepError(f"{where}: sample {k} must be [low, high], got {r!r}")
            lo, hi = (_value(f"{where} [sample] {k}", v) for v in r)
            if not all(isinstance(v, float) and math.isfinite(v) for v in (lo, hi)) or hi < lo:
                raise SweepError(f"{where}: sample {k} = {r!r} is not a range [low, high] of "
                                 "finite numbers")
            ranges[str(k)] = (lo, hi)
        if not ranges:
            raise SweepError(f"{where}: [sample] names no parameter range")
        sample = dict(n=n, seed=seed, ranges=ranges)
    system = data.get("system")
    gains = data.get("gains")
    if not isinstance(data.get("ablation", False), bool):
        raise SweepError(f"{where}: ablation must be true or false, got "
                         f"{data['ablation']!r}")
    return SweepSpec(
        name=name, description=str(data.get("description", "")),
        system=(ROOT / system) if system else None,
        controllers=controllers_option(f"{where}: controllers", data.get("controllers", CONTROLLERS)),
        gains=(ROOT / gains) if gains else DEFAULT_GAINS,
        experiment=Experiment(**kw), fixed=fixed, grid=grid, sample=sample,
        tune=dict(data.get("tune", {})), path=path, ablation=data.get("ablation", False))


def parse_grid_option(item: str) -> Tuple[str, List[object]]:
    """``--grid INSTANCE.VARIABLE=V1,V2,...``"""
    name, sep, values = item.partition("=")
    vals = [v.strip() for v in values.split(",")]
    if not sep or not name.strip() or "." not in name or not all(vals):
        raise SweepError(f"--grid {item!r}: expected INSTANCE.VARIABLE=V1,V2,... (e.g. --grid "
                         "plant.m_load=0,5,10)")
    return name.strip(), [_value("--grid", v) for v in vals]


def parse_set_option(item: str) -> Tuple[str, object]:
    name, sep, value = item.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise SweepError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE, e.g. --set "
                         "human.amplitude=3/pi")
    return name.strip(), _value("--set", value.strip())


# ============================================================================ gains
def load_gains(path: Path) -> dict:
    """The tuned-gains file (format of controller_fmu/tuned_gains.toml)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SweepError(f"gains file {path} not found; give --gains FILE or regenerate "
                         "controller_fmu/tuned_gains.toml (tools/tune_controller.py)") from None
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError) as err:
        raise SweepError(f"gains file {path}: cannot be read ({err})") from None
    try:
        for j in JOINTS:
            data["inner_loop"][j]["Kp2"], data["inner_loop"][j]["Ki2"]
            for k in ("Kp_star", "Kd_star"):
                data["fuzzy_pd"][j][k]
    except (KeyError, TypeError) as err:
        raise SweepError(f"gains file {path} lacks {err}; it must have [inner_loop.shoulder], "
                         "[inner_loop.elbow], [fuzzy_pd.shoulder], [fuzzy_pd.elbow] as "
                         "controller_fmu/tuned_gains.toml") from None
    return data


_FUZZY_KEYS = ("Kp_star", "Kd_star", "Te_scale", "dTe_scale", "dKp_scale", "dKd_scale")


def pd_gains(gains: dict, m_load: float, frequency: float) -> Tuple[Dict[str, float], str]:
    """``({"shoulder.Kp_star": ...}, note)``: the PD tuned for the case, or the nearest tuned
    case (``|dm|/10 kg + |ln(f/f_c)|/ln 3``), or the fuzzy initial gains if none is tuned."""
    cases = gains.get("conventional_pd") or []

    def dist(c):
        fc = float(c["frequency"])
        df = abs(math.log(frequency / fc)) if frequency > 0 and fc > 0 else math.inf
        return abs(float(c["m_load"]) - m_load) / 10.0 + df / math.log(3.0)

    if not cases:
        src = {j: {"Kp": gains["fuzzy_pd"][j]["Kp_star"], "Kd": gains["fuzzy_pd"][j]["Kd_star"]}
               for j in JOINTS}
        note = "initial gains (no tuned PD in the gains file)"
    else:
        best = min(cases, key=dist)
        src = best
        case = f"{float(best['m_load']):g} kg, {float(best['frequency']):.4g} Hz"
        note = "tuned" if dist(best) < 1e-9 else f"nearest tuned case ({case})"
    return ({f"{j}.{g}_star": float(src[j][g]) for j in JOINTS for g in ("Kp", "Kd")}, note)


def controller_settings(gains: dict, controller: str, m_load: float,
                        frequency: float) -> Tuple[Dict[str, object], str]:
    """The controller's settings for one run and where its outer-loop gains came from."""
    s: Dict[str, object] = {}
    for j in JOINTS:
        for k in ("Kp2", "Ki2"):
            s[f"controller.{j}.{k}"] = float(gains["inner_loop"][j][k])
    if controller == "fuzzy":
        s["controller.fuzzy"] = True
        for j in JOINTS:
            for k in _FUZZY_KEYS:
                if k in gains["fuzzy_pd"][j]:
                    s[f"controller.{j}.{k}"] = float(gains["fuzzy_pd"][j][k])
        return s, "fixed fuzzy gains"
    s["controller.fuzzy"] = False
    g, note = pd_gains(gains, m_load, frequency)
    s.update({f"controller.{k}": v for k, v in g.items()})
    return s, note
