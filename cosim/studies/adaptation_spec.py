"""The adaptation study's specification: what :mod:`cosim.studies.adaptation` tunes and
:mod:`cosim.studies.adaptation_report` judges by.

Its cells (:data:`CELLS`, :data:`SAFETY_CELLS`) and loads, the force limits (:data:`ISO_F_MAX`,
:data:`F_LIMIT`) and the span asked (:data:`MIN_SPAN`), the cost tiers of the constraints, the
optimiser's budget and the search bounds. Data only: no run, no report.
"""
from __future__ import annotations

__all__ = ["JOINTS", "CELLS", "EVAL_ORDER", "SAFETY_CELLS", "LOADS", "ISO_F_MAX",
           "SUPERVISOR_MARGIN", "F_LIMIT", "MIN_SPAN", "UNSTABLE", "UNSAFE", "SHORT", "BUDGET",
           "BOUNDS", "CORNER_BOUNDS", "ADAPTIVE_KEYS"]

JOINTS = ("shoulder", "elbow")
#: (name, m_load before, m_load after, time of the pick-up [s] or None)
CELLS = (("0 kg", 0.0, 0.0, None), ("5 kg", 5.0, 5.0, None), ("10 kg", 10.0, 10.0, None),
         ("pick-up 0 -> 5 kg at 1.5 s", 0.0, 5.0, 1.5))
#: the order a candidate's cells run in: the likeliest to exceed the force limit first, then
#: the 0 kg run (its span)
EVAL_ORDER = (2, 0, 1, 3)
#: the robustness map's fastest motion at its heaviest loads: each final design's peak force
#: there is reported; with ``map_corner`` (``--map-corner``) they are cells of the force
#: constraint too (not in J), so that no nominal run of the map trips the supervisor
#: (tools/supervisor_margins.py), run after the 10 kg cell. Their limit is the trip's itself,
#: :data:`ISO_F_MAX`, not :data:`F_LIMIT`: the elbow's reversal there (the kink of Eq. 9's
#: ``A |sin|``, a velocity step of ``2 A w`` = 6.6 rad/s at 1/2 Hz) costs every robustly stable
#: PD more than 120 N (the best fixed PD of the study: 133 N at 8 kg, 147 N at 10 kg)
SAFETY_CELLS = (("10 kg at 1/2 Hz", 10.0, 10.0, None, 0.5),
                ("8 kg at 1/2 Hz", 8.0, 8.0, None, 0.5))
LOADS = (0.0, 5.0, 10.0)


def _supervisor_f_max() -> float:
    from supervisor_fmu.safetysupervisor_model import SupervisorParameters
    return float(SupervisorParameters().F_max)


#: ISO/TS 15066 (Table A.2), quasi-static contact, upper arm (the cuff's region) [N]: the
#: supervisor's default F_max (supervisor_fmu/README.md), read from its parameters
ISO_F_MAX = _supervisor_f_max()
#: the supervisor's margins: a nominal run stays this far below each limit
SUPERVISOR_MARGIN = 1.25
F_LIMIT = ISO_F_MAX / SUPERVISOR_MARGIN        # 120 N: the peak |F_HM| a design may reach
MIN_SPAN = 2.0               # the scheduled Kp over the 0 kg run, max / min, per joint
#: the cost tiers of the constraints (J of a design that meets them all is its RMS, < 1)
UNSTABLE, UNSAFE, SHORT = 100.0, 10.0, 1.0
#: DE budget per design: screening points, population, generations
BUDGET = {"fixed": dict(screen=40, population=16, generations=12),
          "adaptive": dict(screen=400, population=30, generations=30)}
#: log10 bounds of the fixed design, around the thin robustly stable region (the delayed loop
#: tolerates a Kd of about 0.01-0.02 s over 0-10 kg with the gain margin)
BOUNDS = {"Kp": (0.5, 12.0), "Kd": (5e-3, 0.05), "Kp_ratio": (1.25, 3.0),
          "Kd_ratio": (1.01, 1.5), "input_scale": (0.2, 1.0)}
#: the adaptive design's upper corner, relative to the best fixed PD's (Kp, Kd) per joint
CORNER_BOUNDS = {"Kp_hi": (0.4, 2.0), "Kd_hi": (0.6, 1.3)}
ADAPTIVE_KEYS = ("Kp_hi", "Kp_ratio", "Kd_hi", "Kd_ratio", "input_scale")
