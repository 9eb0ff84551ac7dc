"""The fault campaign's catalogue: what :mod:`cosim.studies.faults` runs and
:mod:`cosim.studies.faults_report` writes about.

Every single fault (:data:`CATALOGUE`, an :class:`Entry` each: its joints, loads and the
master's faults and events that make it), the reference reaction :data:`SAFE_AT_ONSET`, the
campaign's timings (:class:`Timing`, :data:`FULL`, :data:`SHORT`) and the columns of
faults.csv (:data:`COLUMNS`). Data only: no run, no report.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, List, Tuple

from cosim.core.manipulators import Event, Fault
from cosim.studies.faults_physics import JOINTS

__all__ = ["COLUMNS", "SUPERVISOR", "LOADS", "THM_SCALE", "U_MAX", "NOISE_SEED", "Timing",
           "FULL", "SHORT", "Build", "Entry", "CATALOGUE", "SAFE_AT_ONSET"]

COLUMNS = ("fault", "joint", "m_load", "supervisor", "detected", "detect_ms", "safe_ms",
           "peak_force_run_N", "peak_force_N", "peak_THM_Nm", "peak_error_rad", "reason")
#: the instance the campaign runs with and removes (fmus/ExoSystem.ssp)
SUPERVISOR = "supervisor"
LOADS = (0.0, 10.0)
#: the size of the T_HM faults per joint [N.m]: the end of the fuzzy scheduler's T_e universe
#: (docs/MODEL.md section 2), the largest torque error the controller's rule base tells apart
THM_SCALE = {"shoulder": 5.0, "elbow": 2.0}
#: the controller's voltage limit [V] (its parameter U_max)
U_MAX = 48.0
NOISE_SEED = 1


@dataclass(frozen=True)
class Timing:
    """A campaign's runs: from 0 to ``stop_time`` [s], every fault from ``onset`` on."""

    stop_time: float
    onset: float


#: ``cosim/run.py faults``: 3 s runs (the paper's), the fault at 1 s
FULL = Timing(3.0, 1.0)
#: ``--short`` (make run): 1 s runs, the fault at 0.5 s (the same pose of the wearer)
SHORT = Timing(1.0, 0.5)

Build = Callable[[str, float, bool], Tuple[List[Fault], List[Event]]]


@dataclass(frozen=True)
class Entry:
    """One fault of the catalogue: ``build(joint, onset, supervised)`` gives its faults and
    events; ``torque_free``: the joints it leaves without motor torque whatever any
    supervisor does (for :func:`containment`)."""

    name: str
    what: str
    joints: Tuple[str, ...]
    loads: Tuple[float, ...]
    build: Build
    torque_free: Callable[[str], Tuple[str, ...]] = lambda joint: ()


def _on(kind: str, target: str, **params) -> Build:
    return lambda j, t, sup: ([Fault(kind, target.format(j=j), t, **params)], [])


def _sized(kind: str, key: str, factor: float) -> Build:
    return lambda j, t, sup: ([Fault(kind, f"plant.{j}.THM", t,
                                     **{key: factor * THM_SCALE[j],
                                        **({"seed": NOISE_SEED} if kind == "noise" else {})})],
                              [])


def _dead_motor(j: str, t: float, supervised: bool):
    """The joint's drive off: its STO input at 1 -- over the supervisor's command when the
    supervisor drives it, else held by the master (an unconnected input)."""
    if supervised:
        return [Fault("value", f"{SUPERVISOR}.{j}.STO -> plant.{j}.STO", t, value=1.0)], []
    return [], [Event.override(t, f"plant.{j}.STO", 1.0)]


def _load(to: float) -> Build:
    return lambda j, t, sup: ([], [Event.set(t, "plant.m_load", to)])


CATALOGUE: Tuple[Entry, ...] = (
    Entry("THM_stuck", "joint torque sensor T_HM stuck at its last value", JOINTS, LOADS,
          _on("stuck", "plant.{j}.THM")),
    Entry("THM_bias", "T_HM reads too high by the end of the T_e universe (5 N.m shoulder, "
          "2 N.m elbow)", JOINTS, LOADS, _sized("bias", "bias", 1.0)),
    Entry("THM_gain2", "T_HM reads twice the true torque", JOINTS, LOADS,
          _on("gain", "plant.{j}.THM", gain=2.0)),
    Entry("THM_noise", f"Gaussian noise on T_HM, sigma a fifth of the T_e universe (1 N.m "
          f"shoulder, 0.4 N.m elbow), seed {NOISE_SEED}", JOINTS, LOADS,
          _sized("noise", "sigma", 0.2)),
    Entry("THM_nan", "T_HM reads NaN", JOINTS, LOADS, _on("nan", "plant.{j}.THM")),
    Entry("qM_frozen", "encoder q_M frozen at its last value", JOINTS, LOADS,
          _on("stuck", "plant.{j}.qM")),
    Entry("U_frozen", "controller output frozen: a hung board, both joints' U held at their "
          "last value", ("both",), LOADS,
          lambda j, t, sup: ([Fault("stuck", f"controller.{x}.U", t) for x in JOINTS], [])),
    Entry("U_stuck_max", f"controller output stuck at +U_max ({U_MAX:g} V)", JOINTS, LOADS,
          _on("value", "controller.{j}.U", value=U_MAX)),
    Entry("motor_dead", "one motor dead: its drive's power stage off (STO held at 1: no motor "
          "torque, armature closed through the braking resistor)", JOINTS, LOADS, _dead_motor,
          torque_free=lambda joint: (joint,)),
    Entry("load_dropped", "the load dropped: m_load 10 -> 0 kg", ("-",), (10.0,), _load(0.0)),
    Entry("load_picked_up", "the load picked up: m_load 0 -> 10 kg", ("-",), (0.0,),
          _load(10.0)),
)
#: not a fault: both drives switched off at the onset, the best-timed reaction any supervisor
#: acting on the drives' STO inputs can have (what :func:`containment` weighs)
SAFE_AT_ONSET = Entry("safe_at_onset", "both drives off (STO) from the onset", ("both",), LOADS,
                      lambda j, t, sup: ([], [Event.override(t, f"plant.{x}.STO", 1.0)
                                              for x in JOINTS]))
_ENTRIES = {e.name: e for e in CATALOGUE + (SAFE_AT_ONSET,)}
