"""The testbed from Python: load a system, set parameters, run, get a result.

    from cosim import api

    sim = api.load()                         # fmus/ExoSystem.ssp (or api.load("pickup"), a
                                             # scenario: its system, settings, events, faults)
    sim.set("plant.m_load", 5.0)             # checked at once against the model description
    sim.variables("plant.m_*")               # name, causality, unit, start, min, max, ...
    result = sim.run(stop_time=3.0)          # co-simulation, Gauss-Seidel, 1 ms
    sim.run(record=["plant.*.qM"])           # results.csv holds only these (and time); the
                                             # exchange gets only what something reads
    result["plant.shoulder.qM"]              # numpy array, one value per communication point
    result.metrics["rms_position_error"]     # what metrics.json holds
    result.save("out/api")                   # results.csv, metrics.json, plots.png

Everything the command line does goes through the same objects (:mod:`cosim.studies.scenarios`,
:class:`cosim.core.master.Master`); errors are :class:`cosim.core.errors.CosimError`
subclasses whose message says what to change.
"""
from __future__ import annotations

from dataclasses import replace
from functools import cached_property
from pathlib import Path
from typing import Dict, List, Sequence

from cosim.core.errors import ConfigurationError
from cosim.core.master import Experiment, RunResult
from cosim.core.settings import resolve_settings
from cosim.exo.system import DEFAULT_SSP, read as read_ssp, replace_component
from cosim.core.variables import Variable, variables as _variables
from cosim.studies import scenarios

__all__ = ["load", "Simulation", "Result"]


def load(scenario: str | Path | None = None, *, system: str | Path | None = None,
         controller: str | Path | None = None) -> "Simulation":
    """A simulation of ``scenario`` (a name of ``cosim/run.py --list`` or a .toml path; by
    default the plain system), on ``system`` (an SSP, default fmus/ExoSystem.ssp) with
    ``controller`` (an FMU) replacing the system's controller."""
    sc = (scenarios.load(scenario) if scenario is not None
          else scenarios.Scenario(name="api", description="Python API run"))
    sc = sc.with_options(system=system, controller=controller)
    return Simulation(sc)


class Simulation:
    """A scenario being prepared: :meth:`set` parameters, then :meth:`run` (as often as
    wanted; each run starts from the FMUs' initial state)."""

    def __init__(self, scenario: scenarios.Scenario):
        self.scenario = scenario
        self._system = None

    @property
    def system(self):
        """The SSP system, read once (instances, their FMUs, the connections)."""
        if self._system is None:
            self._system = read_ssp(self.scenario.system if self.scenario.system else DEFAULT_SSP)
            for inst, fmu in self.scenario.components.items():
                replace_component(self._system, inst, fmu)
        return self._system

    @property
    def settings(self) -> Dict[str, object]:
        return dict(self.scenario.parameters)

    def set(self, name: str, value) -> "Simulation":
        """Set ``instance.variable`` (a parameter or an unconnected input) for the next runs;
        refused at once (ConfigurationError) for an unknown variable or a value out of range."""
        resolve_settings(self.system, {name: value})
        self.scenario = replace(self.scenario, parameters={**self.scenario.parameters,
                                                           name: value})
        return self

    def variables(self, *patterns: str, causality: Sequence[str] = ()) -> List[Variable]:
        """The system's variables matching the shell-style ``patterns`` (``exo-cosim vars``)."""
        return _variables(self.system, patterns, causality)

    def run(self, *, stop_time: float | None = None, step: float | None = None,
            start_time: float | None = None, algorithm: str | None = None,
            progress: bool = False, record: Sequence[str] | str | None = None) -> "Result":
        """One co-simulation run; a failed FMU does not raise: the result holds the rows up to
        the failure and says why in :attr:`Result.failure`. ``record``: names or shell-style
        patterns of the outputs :meth:`Result.save` writes (default: the scenario's, else
        all); only what something reads is got (:mod:`cosim.core.reads`)."""
        sc = self.scenario.with_options(stop_time=stop_time, step=step, start_time=start_time,
                                        algorithm=algorithm, record=record)
        sc.experiment.steps()
        from cosim.core.master import Master
        master = Master(self.system, sc.parameters, sc.experiment, progress=progress,
                        events=sc.events, faults=sc.faults, record=sc.record,
                        reads=scenarios.SUMMARY_READS)
        return Result(master.run(), sc)


class Result:
    """One run's rows and summary: ``result[column]``, :attr:`columns`, :attr:`time`,
    :attr:`metrics`, :attr:`failure`, :meth:`save`; :attr:`run` is the master's
    :class:`~cosim.core.master.RunResult`."""

    def __init__(self, run: RunResult, scenario: scenarios.Scenario):
        self.run, self.scenario = run, scenario

    def __getitem__(self, column: str):
        return self.run[column]

    @property
    def columns(self) -> List[str]:
        return list(self.run.columns)

    @property
    def time(self):
        return self.run.time

    @property
    def failure(self):
        return self.run.failure

    @property
    def experiment(self) -> Experiment:
        return self.run.experiment

    @cached_property
    def metrics(self) -> dict:
        """What metrics.json holds: RMS, timing, settings, and what happened (the
        supervisor's trip by name, the bridge's missed deadlines, the peak force:
        :mod:`cosim.exo.story`)."""
        from cosim.exo import story, tracking
        return tracking.metrics(self.run, observers=[story.Story(self.run.columns)])

    def save(self, folder: str | Path, plots: bool = True) -> Dict[str, Path]:
        """Write results.csv, metrics.json and (with ``plots``) plots.png (events, fault
        windows and a trip marked) into ``folder``; returns the files written."""
        from cosim.exo import story
        from cosim.exo.plots import write_all
        if not str(folder):
            raise ConfigurationError("give a folder to save the run in")
        return write_all(self.run, Path(folder), plot=plots,
                         title=f"{self.scenario.name}: {self.scenario.description}",
                         m=self.metrics, marks=story.plot_marks(self.metrics))["files"]
