"""The paper's protocol as data: what :mod:`cosim.studies.paper` runs and analyses and
:mod:`cosim.studies.paper_report` writes about.

Its cases (:data:`CASES`: loads and frequencies), both readings of the amplitude
(:data:`AMPLITUDES`), the PD baselines (:data:`BASELINES`), the controllers' labels, the
paper's own numbers (:data:`PAPER_TABLES`), the tables and figures as the paper numbers them,
the event window; and the gains each case's PD runs with, as the controller's gains files
record them (:func:`tuned_pd`, :func:`zn_lines`, :func:`delay_margin_lines`). No run, no report.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from cosim.core.ssp import ROOT
from cosim.studies import report

__all__ = ["JOINTS", "BASELINES", "CONTROLLER_LABELS", "Case", "CASES", "AMPLITUDES",
           "PAPER_TABLES", "TABLES", "FIGURES", "EVENT_WINDOW", "tuned_pd", "tuned_file_status",
           "delay_margin_lines", "zn_lines", "case_label"]

JOINTS = ("shoulder", "elbow")
#: baseline -> (its PD's controller key, label, what it is)
BASELINES = {
    "zn": ("pd_zn", "PD (Ziegler–Nichols)",
           "the paper's protocol: the PD tuned by Ziegler–Nichols (`controller_fmu/zn_gains.toml`)"),
    "optimised": ("pd", "PD (optimised)",
                  "the PD optimised for each case: least position RMS under a gain margin and "
                  "one step of extra delay (`controller_fmu/tuned_gains.toml`)"),
}
#: controller -> its name in the report's tables
CONTROLLER_LABELS = {"pd_zn": "PD (ZN)", "pd": "PD (optimised)", "fuzzy": "fuzzy (shipped)",
                     "fuzzy_init": "fuzzy frozen at Kp*, Kd*", "fuzzy_mean": "fuzzy frozen at mean",
                     "fuzzy_zn": "fuzzy (ZN-initialised)",
                     "fuzzy_zn_mean": "fuzzy (ZN-initialised) frozen at mean"}


@dataclass(frozen=True)
class Case:
    key: str
    m_load: float      # kg
    frequency: float   # Hz


CASES: Tuple[Case, ...] = (
    Case("0kg", 0.0, 1 / 3), Case("5kg", 5.0, 1 / 3), Case("10kg", 10.0, 1 / 3),
    Case("f1/2", 0.0, 1 / 2), Case("f1/6", 0.0, 1 / 6))

#: reading -> (value [rad], label)
AMPLITUDES = {"pi3": (math.pi / 3, "A = π/3 (1.047 rad)"), "3pi": (3 / math.pi, "A = 3/π (0.955 rad)")}

#: The paper's numbers (docs/MODEL.md section 5): per row (shoulder PD, shoulder fuzzy, elbow PD,
#: elbow fuzzy). Table 8 is not in the text.
PAPER_TABLES = {
    "table4": {"0kg": (0.0142, 0.0057, 0.0331, 0.0137), "5kg": (0.0195, 0.0087, 0.0444, 0.0207),
               "10kg": (0.0269, 0.0071, 0.0604, 0.0170)},
    "table5": {"0kg": (0.5824, 0.2003, 0.2113, 0.0607), "5kg": (0.0213, 0.0053, 0.0488, 0.0127),
               "10kg": (1.9038, 0.5822, 0.4775, 0.2307)},
    "table7": {"f1/2": (0.0132, 0.0034, 0.0314, 0.0081), "0kg": (0.0195, 0.0048, 0.0448, 0.0114),
               "f1/6": (0.0276, 0.0064, 0.0634, 0.0152)},
    "table8": None,
}

#: table -> (title, metric, unit, rows (case keys), row labels)
TABLES = {
    "table4": ("Table 4: RMS of q_H − q_M by load, f = 1/3 Hz", "rms_position_error", "rad",
               ("0kg", "5kg", "10kg"), ("0 kg", "5 kg", "10 kg")),
    "table5": ("Table 5: RMS of T_HM by load, f = 1/3 Hz", "rms_interaction_torque", "N·m",
               ("0kg", "5kg", "10kg"), ("0 kg", "5 kg", "10 kg")),
    "table7": ("Table 7: RMS of q_H − q_M by motion frequency, 0 kg", "rms_position_error", "rad",
               ("f1/2", "0kg", "f1/6"), ("1/2 Hz", "1/3 Hz", "1/6 Hz")),
    "table8": ("Table 8: RMS of T_HM by motion frequency, 0 kg", "rms_interaction_torque", "N·m",
               ("f1/2", "0kg", "f1/6"), ("1/2 Hz", "1/3 Hz", "1/6 Hz")),
}

#: figure number -> (case, title) as in the paper
FIGURES = {7: ("0kg", "no load"), 8: ("5kg", "5 kg load"), 9: ("10kg", "10 kg load"),
           10: ("f1/2", "high velocity, f = 1/2 Hz"), 11: ("0kg", "medium velocity, f = 1/3 Hz"),
           12: ("f1/6", "low velocity, f = 1/6 Hz")}

#: half-width of the windows around the motion start and the direction changes [s]
EVENT_WINDOW = 0.1


# =============================================================================== gains
def _controller_module():
    from controller_fmu import fuzzypd_model
    return fuzzypd_model


def tuned_pd(case: Case, baseline: str = "optimised") -> Tuple[Optional[Dict[str, object]], str]:
    """``(settings, note)``: the PD of ``baseline`` for ``case`` from its gains file, or
    ``(None, why)`` when the file has no entry for it."""
    m = _controller_module()
    path = m.ZN_GAINS_FILE if baseline == "zn" else None
    try:
        p = m.conventional_pd_parameters(case.m_load, case.frequency, path=path)
    except FileNotFoundError as err:
        return None, str(err)
    except KeyError as err:
        return None, str(err.args[0] if err.args else err)
    flat = p.flat()
    settings = {"controller.fuzzy": False}
    for j in JOINTS:
        for g in ("Kp_star", "Kd_star"):
            settings[f"controller.{j}.{g}"] = float(flat[f"{j}.{g}"])
    return settings, "tuned"


def tuned_file_status() -> Tuple[str, str]:
    """``(path, first comment line)`` of the tuned-values file."""
    m = _controller_module()
    path = Path(m.TUNED_GAINS_FILE)
    first = report.first_comment(path)
    return str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path), first


def delay_margin_lines() -> List[str]:
    """The delay margins of the tuned designs, as the tuned-gains file records them."""
    tuned = _controller_module().load_tuned_gains()
    dm = tuned.get("delay_margin_ms")
    if dm is None:
        return ["not recorded in the tuned-gains file (regenerate it: "
                "python tools/tune_controller.py)"]
    out = ["fuzzy PD (fixed gains): " + ", ".join(f"{m:g} kg {v:.2f} ms" for m, v in
                                                  zip((0, 5, 10), dm["fuzzy"]))]
    for case in tuned["conventional_pd"]:
        if "delay_margin_ms" in case:
            out.append(f"PD re-tuned for {case['case']}: {case['delay_margin_ms']:.2f} ms")
    return out


def zn_lines() -> List[str]:
    """``Ku``, ``Tu`` per load as the Ziegler-Nichols gains file records them."""
    m = _controller_module()
    try:
        zn = m.load_tuned_gains(m.ZN_GAINS_FILE)
    except FileNotFoundError:
        return []
    seen, out = set(), []
    for c in zn["conventional_pd"]:
        if c["m_load"] in seen:
            continue
        seen.add(c["m_load"])
        out.append(f"{c['m_load']:g} kg Ku = {c['Ku']:.4g}, Tu = {1e3 * c['Tu']:.4g} ms "
                   f"(simulated {1e3 * c['Tu_simulated']:.4g} ms)")
    return out


def case_label(case: Case) -> str:
    """A case as the report names it: ``0 kg, 1/3 Hz``."""
    f = {0.5: "1/2", 1 / 3: "1/3", 1 / 6: "1/6"}.get(case.frequency, f"{case.frequency:.3g}")
    return f"{case.m_load:g} kg, {f} Hz"
