"""Scenarios: small TOML files in this folder, each also an importable function.

A scenario file holds (every key but ``[parameters]`` optional)::

    description = "..."
    system = "fmus/ExoSystem.ssp"            # SSP, relative to the repository root
    record = ["plant.*.qM", "supervisor.*"]   # the outputs results.csv holds (shell-style
                                              #   patterns; default every output): only what
                                              #   something reads is got (cosim/core/reads.py)
    [experiment]
    start_time = 0.0                          # s
    stop_time = 3.0                           # s
    step = 0.001                              # communicationStepSize, s
    algorithm = "gauss-seidel"                # or "jacobi"
    [components]
    controller = "fmus/FuzzyPDController.fmu" # replaces the SSP's FMU of that instance
    [parameters]
    "plant.m_load" = 5.0                      # INSTANCE.VARIABLE = value (numbers, true/false,
    "human.amplitude" = "pi/3"                #   or arithmetic of numbers and pi as a string)
    [[event]]                                 # timed events (cosim/core/manipulators.py):
    time = 1.5                                #   at the first communication point >= 1.5 s,
    set = "plant.m_load"                      #   a tunable parameter set
    value = 5.0
    [[event]]
    time = 2.0                                #   or an input held at a value
    override = "plant.elbow.U"                #   (instead of what its connection carries)
    value = 0.0
    end = 2.5                                 #   optional: released at 2.5 s
    [[fault]]                                 # faults over [start, stop) on an output (every
    kind = "bias"                             #   consumer sees it) or one connection
    target = "plant.shoulder.THM"             #   ("plant.shoulder.THM -> controller.shoulder.THM")
    start = 1.0
    stop = 2.0                                # optional: to the end of the run
    bias = 0.5                                # the kind's parameters: bias, gain, sigma + seed
                                              #   (noise), probability + seed (dropout), value

Functions: :func:`load` (name or path), :func:`run` (a loaded scenario, with command-line
style overrides), and one function per file (``default()``, ``jacobi()``, ...), which tests
call with ``plot=False``.
"""
from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

from cosim.core.errors import ScenarioError, check_keys
from cosim.core.manipulators import Event, Fault, events_from_tables, faults_from_tables
from cosim.core.master import Experiment, Master, RunResult
from cosim.core.reads import patterns
from cosim.core.settings import ALGORITHMS
from cosim.core.ssp import ROOT
from cosim.exo import story
from cosim.exo.system import read as read_ssp, replace_component
from cosim.exo.tracking import SUMMARY_COLUMNS

__all__ = ["Scenario", "SCENARIO_DIR", "names", "load", "of_system", "prepare", "run", "check_keys",
           "experiment_options", "default", "jacobi", "load10", "pd", "long", "pickup"]

SCENARIO_DIR = Path(__file__).resolve().parent
_TOP = {"description", "system", "experiment", "components", "parameters", "event", "fault",
        "record"}
#: what the run's summary and story read: got whatever is recorded (cosim/core/reads.py)
SUMMARY_READS = SUMMARY_COLUMNS + story.READS
_EXPERIMENT = {"start_time", "stop_time", "step", "algorithm"}


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    system: Path = ROOT / "fmus" / "ExoSystem.ssp"
    experiment: Experiment = Experiment()
    components: Dict[str, Path] = field(default_factory=dict)
    parameters: Dict[str, object] = field(default_factory=dict)
    path: Optional[Path] = None
    #: timed events and faults (``[[event]]``, ``[[fault]]``; cosim/core/manipulators.py)
    events: Tuple[Event, ...] = ()
    faults: Tuple[Fault, ...] = ()
    #: the recorded columns' patterns (``record = [...]``, ``--record``); None: every output
    record: Optional[Tuple[str, ...]] = None

    def with_options(self, *, stop_time=None, step=None, algorithm=None, start_time=None,
                     controller=None, system=None, settings=None,
                     time_base=None, record=None) -> "Scenario":
        """Command-line overrides (``--stop-time``, ``--step``, ``--set`` ...)."""
        exp = self.experiment
        exp = replace(exp, **{k: v for k, v in dict(stop_time=stop_time, step=step,
                                                     algorithm=algorithm,
                                                     start_time=start_time,
                                                     time_base=time_base).items()
                              if v is not None})
        comps = dict(self.components)
        params = dict(self.parameters)
        if controller is not None:
            # the scenario's controller settings belong to the controller it names: a swapped
            # controller gets only what --set gives it
            comps["controller"] = Path(controller)
            params = {k: v for k, v in params.items() if not k.startswith("controller.")}
        params.update(settings or {})
        return replace(self, experiment=exp, components=comps, parameters=params,
                       system=Path(system) if system is not None else self.system,
                       record=self.record if record is None else patterns(record))


def names():
    """The scenarios in this folder (file stems)."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def toml_path(name_or_path, folder: Path, what: str, names_hint: str, known, error=ScenarioError,
              matches: int = 3, near: Sequence[str] = ()) -> Path:
    """The file a command names: a ``.toml`` path (or anything with a separator), else
    ``folder/NAME.toml``; refused (``error``) with the known names and close matches
    (``near``: names known too, suggested only when very close: another command's)."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text or "\\" in text:
        p = Path(text)
        if not p.is_file():
            raise error(f"{what} {p} not found; give an existing .toml file or {names_hint} "
                        f"({', '.join(sorted(p.stem for p in folder.glob('*.toml')))})")
        return p
    candidate = folder / f"{text}.toml"
    if candidate.is_file():
        return candidate
    close = difflib.get_close_matches(text, known, n=matches, cutoff=0.5)
    close += [x for x in near if difflib.SequenceMatcher(None, text, x).ratio() >= 0.8]
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    known = list(known) + list(near)
    raise error(f"unknown {what.replace(' file', '')} {text!r}{hint} (known: {', '.join(known)}; "
                "or give the path of a .toml file)")


def _path(name_or_path) -> Path:
    return toml_path(name_or_path, SCENARIO_DIR, "scenario file", "a scenario name",
                     names() + ["paper"], near=["faults"])


def experiment_options(where: str, data: dict, error=ScenarioError) -> Dict[str, object]:
    """The ``[experiment]`` table of a scenario or sweep file, checked, as keyword arguments
    of :class:`Experiment` (``start_time``, ``stop_time``, ``step`` in s, ``algorithm``)."""
    exp_table = data.get("experiment", {})
    if not isinstance(exp_table, dict):
        raise error(f"{where}: [experiment] must be a table")
    check_keys(f"{where} [experiment]", exp_table, _EXPERIMENT, error)
    kw: Dict[str, object] = {}
    for key in ("start_time", "stop_time", "step"):
        if key in exp_table:
            value = exp_table[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise error(f"{where}: experiment.{key} must be a number of seconds, "
                            f"got {value!r}")
            kw[key] = float(value)
    if "algorithm" in exp_table:
        if exp_table["algorithm"] not in ALGORITHMS:
            raise error(f"{where}: experiment.algorithm = {exp_table['algorithm']!r}; "
                        f"choose one of {', '.join(ALGORITHMS)}")
        kw["algorithm"] = exp_table["algorithm"]
    return kw


def load(name_or_path) -> Scenario:
    """Read a scenario by name (a file of this folder) or path; refuse what is malformed."""
    path = _path(name_or_path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: malformed TOML ({err}); fix the file") from None
    except OSError as err:
        raise ScenarioError(f"cannot read scenario {path}: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {err.object[err.start]:#04x} at "
                            f"offset {err.start}); TOML files are UTF-8: save it as UTF-8")\
            from None
    where = str(path)
    check_keys(where, data, _TOP)
    kw = experiment_options(where, data)
    params = data.get("parameters", {})
    comps = data.get("components", {})
    for table, label in ((params, "parameters"), (comps, "components")):
        if not isinstance(table, dict):
            raise ScenarioError(f"{where}: [{label}] must be a table")
    for key, value in params.items():
        if isinstance(value, dict):
            raise ScenarioError(f"{where}: parameter names must be quoted, e.g. "
                                f"\"plant.m_load\" = 5.0 (found a table at {key!r})")
    for key, value, e_g in [("system", data.get("system", ""), "fmus/ExoSystem.ssp")] + [
            (f"components.{k}", v, "fmus/FuzzyPDController.fmu") for k, v in comps.items()]:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: {key} must be a path in quotes, e.g. \"{e_g}\", "
                                f"got {value!r}")
    system = data.get("system")
    return Scenario(
        name=path.stem, description=str(data.get("description", "")),
        system=(ROOT / system) if system else ROOT / "fmus" / "ExoSystem.ssp",
        experiment=Experiment(**kw),
        components={k: ROOT / str(v) for k, v in comps.items()},
        parameters=dict(params), path=path,
        events=events_from_tables(data.get("event", []), where),
        faults=faults_from_tables(data.get("fault", []), where),
        record=_record(data, where))


def _record(data: dict, where: str):
    """The ``record`` key: a list of names or patterns of outputs (None when absent)."""
    if "record" not in data:
        return None
    value = data["record"]
    if not (isinstance(value, list) and value and all(isinstance(p, str) for p in value)):
        raise ScenarioError(f"{where}: record must be a list of output names or patterns in "
                            f"quotes, e.g. record = [\"plant.*.qM\", \"supervisor.tripped\"], "
                            f"got {value!r}")
    return patterns(value)


def of_system(path) -> Scenario:
    """Any system's SSP run as it is (``cosim/run.py --system SSP`` without a scenario): its
    FMUs' start values, its DefaultExperiment's start and stop times (else 0 to 3 s), 1 ms
    steps, Gauss-Seidel."""
    from cosim.core import ssp
    path = Path(path)
    spec = ssp.read(path)
    times = {k: v for k, v in (("start_time", spec.start_time), ("stop_time", spec.stop_time))
             if v is not None}
    return Scenario(name=path.stem, description=f"the system {spec.name} as its SSP gives it",
                    system=path, experiment=Experiment(**times))


def prepare(scenario: Scenario, progress: bool | None = False, realtime: float | None = None,
            on_overrun=None, time_limit: float | None = None,
            time_limit_since: float | None = None, should_stop=None, reads=(),
            **scheduling) -> Master:
    """The master for a scenario: SSP read, component replacements, settings checked;
    ``realtime`` paces the communication steps to wall-clock time (factor 1: 1 ms per 1 ms);
    ``scheduling``: ``scheduling=cosim.core.rtsched.Request(...)`` and ``on_scheduling_refused``
    for the paced loop (:class:`Master`); ``reads``: patterns of columns read besides the
    recorded ones and :data:`SUMMARY_READS` (the live view's)."""
    scenario.experiment.steps()            # a bad step/stop time before touching any file
    system = read_ssp(scenario.system)
    for inst, fmu in scenario.components.items():
        replace_component(system, inst, fmu)
    return Master(system, scenario.parameters, scenario.experiment, progress=progress,
                  realtime=realtime, on_overrun=on_overrun, time_limit=time_limit,
                  time_limit_since=time_limit_since, should_stop=should_stop,
                  events=scenario.events, faults=scenario.faults, record=scenario.record,
                  reads=SUMMARY_READS + tuple(reads), **scheduling)


def run(scenario, out_dir=None, plot: bool = False, progress: bool | None = False,
        **options) -> RunResult:
    """Run a scenario (a :class:`Scenario`, name or path); ``options`` as
    :meth:`Scenario.with_options`. With ``out_dir``, write results.csv, metrics.json and
    (with ``plot``) plots.png there."""
    if not isinstance(scenario, Scenario):
        scenario = load(scenario)
    if options:
        scenario = scenario.with_options(**options)
    result = prepare(scenario, progress).run()
    if out_dir is not None:
        from cosim.exo.plots import write_all
        write_all(result, out_dir, plot=plot, title=f"{scenario.name}: {scenario.description}")
    return result


def _scenario_function(name: str, doc: str):
    """The function of the scenario file ``name``: ``fn(out_dir=None, plot=False, **options)``
    is :func:`run` of that file."""
    def fn(out_dir=None, plot: bool = False, **options) -> RunResult:
        return run(name, out_dir, plot, **options)
    fn.__name__ = fn.__qualname__ = name
    fn.__doc__ = doc
    return fn


default = _scenario_function(
    "default", "Fuzzy-PD, no load, f = 1/3 Hz, A = pi/3, 3 s at 1 ms (docs/MODEL.md section 4).")
jacobi = _scenario_function("jacobi", "The default scenario in Jacobi order.")
load10 = _scenario_function("load10", "Fuzzy-PD with 10 kg.")
pd = _scenario_function("pd", "Conventional PD with the initial gains.")
long = _scenario_function("long", "The default case for 30 s.")
pickup = _scenario_function(
    "pickup", "The default case with the load picked up: m_load 0 -> 5 kg at 1.5 s (a timed "
    "event).")
