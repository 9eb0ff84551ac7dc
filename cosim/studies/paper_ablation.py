"""What the fuzzy adaptation adds: the paper protocol's ablation runs, its Ziegler-Nichols
reading of the fuzzy PD, and the safety of every run against the supervisor's force limit.

Beside every fuzzy cell of the protocol (:mod:`cosim.studies.paper`) the same controller runs
with its scheduler frozen (``fuzzy = false``, the fuzzy PD's Eq. 3 with ``dKp = dKd = 0``):

* at its **initial gains** ``Kp*, Kd*`` (the scheduler switched off), and
* at its **run-mean gains**: ``Kp*, Kd*`` set to the mean over the fuzzy run of the gains it
  used (the controller's ``<joint>.Kp``, ``<joint>.Kd`` outputs): the protocol's second stage,
  planned from the fuzzy runs' rows (:func:`cosim.studies.paper.frozen_mean_runs`).

Two fuzzy designs are ablated (:data:`DESIGNS`): the shipped one (``fuzzy``: the base gains of
``controller_fmu/tuned_gains.toml``) and the paper's protocol as printed (``fuzzy_zn``: the
initial gains ``Kp*, Kd*`` from the Ziegler-Nichols experiment of the case's load, the ZN PD's
own gains, both output universes scaled by the largest factor ``<= 1`` at which every gain the
scheduler can reach is robustly stable, ``zn_gains.toml``'s ``fuzzy_output_scale``). For that
design the frozen scheduler at its initial gains *is* the ZN PD (the paper's conventional PD:
"Kp1 = Kp*, Kd1 = Kd*"), so its ablation at the initial gains is the paper's own comparison.

What the adaptation adds, per cell (amplitude, case, joint): ``frozen / fuzzy`` and
``frozen - fuzzy`` of the position RMS (Eq. 16), the interaction-torque RMS and the peak
interaction force ``max |F_HM| = max hypot(Fx, Fy)`` (per case). A ratio above 1 is what the
adaptation gains. A run is **unsafe** when its peak force exceeds the system's own force
limit, the supervisor's ``F_max`` (read from the system's model description, never typed
here), or when the supervisor tripped in it.
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np

JOINTS = ("shoulder", "elbow")

#: design -> (label, its frozen-at-initial-gains controller, its frozen-at-mean controller)
DESIGNS = {
    "fuzzy": ("fuzzy PD, the shipped design (optimised base gains)", "fuzzy_init",
              "fuzzy_mean"),
    "fuzzy_zn": ("fuzzy PD initialised by Ziegler–Nichols (the paper's protocol as printed)",
                 "pd_zn", "fuzzy_zn_mean"),
}
#: the frozen references of a design: reference -> (label, index in DESIGNS' tuple)
FROZEN = {"frozen_init": ("scheduler frozen at the initial gains Kp*, Kd*", 1),
          "frozen_mean": ("scheduler frozen at the run-mean gains", 2)}
#: the ablation's controllers the protocol adds to its plan (the ZN design's initial-gain
#: reference is the ZN PD, already in it)
CONTROLLERS = ("fuzzy_init", "fuzzy_mean", "fuzzy_zn", "fuzzy_zn_mean")
#: those planned from the fuzzy runs' results (the protocol's second stage)
SECOND_STAGE = ("fuzzy_mean", "fuzzy_zn_mean")
#: metric -> (the output module's metric, label, unit)
METRICS = {"position": ("rms_position_error", "position RMS", "rad"),
           "torque": ("rms_interaction_torque", "interaction-torque RMS", "N·m")}


# ================================================================================ settings
def zn_fuzzy_settings(m_load: float, frequency: float) -> Tuple[Optional[dict], str]:
    """``(settings, note)`` of the ZN-initialised fuzzy PD for a case: ``Kp*, Kd*`` the ZN
    PD's gains, ``dKp_scale = dKd_scale = fuzzy_output_scale`` of ``zn_gains.toml`` on both
    joints; ``(None, why)`` when the file has no such entry."""
    from controller_fmu import fuzzypd_model as ctl
    try:
        zn = ctl.load_tuned_gains(ctl.ZN_GAINS_FILE)
    except FileNotFoundError as err:
        return None, str(err)
    for c in zn.get("conventional_pd", []):
        if abs(c["m_load"] - m_load) < 1e-9 and abs(c["frequency"] - frequency) < 1e-9:
            if "fuzzy_output_scale" not in c:
                return None, ("zn_gains.toml has no fuzzy_output_scale (regenerate it: python "
                              "tools/tune_controller.py --zn)")
            s = float(c["fuzzy_output_scale"])
            out = {"controller.fuzzy": True}
            for j in JOINTS:
                out[f"controller.{j}.Kp_star"] = float(c[j]["Kp"])
                out[f"controller.{j}.Kd_star"] = float(c[j]["Kd"])
                out[f"controller.{j}.dKp_scale"] = s
                out[f"controller.{j}.dKd_scale"] = s
            return out, "tuned"
    return None, f"zn_gains.toml has no case {m_load:g} kg, {frequency:.4g} Hz"


def mean_gains(columns, data) -> Dict[str, float]:
    """The mean over a run of the gains the controller used: ``{"shoulder.Kp": ..., ...}``."""
    out = {}
    for j in JOINTS:
        for g in ("Kp", "Kd"):
            out[f"{j}.{g}"] = float(np.mean(data[:, columns.index(f"controller.{j}.{g}")]))
    return out


def frozen_mean_settings(settings: dict, columns, data) -> dict:
    """The settings of a fuzzy run (``settings``, its rows ``columns``, ``data``) with its
    scheduler frozen at the mean of the gains it used."""
    g = mean_gains(columns, data)
    out = {k: v for k, v in settings.items() if not k.startswith("controller.")}
    out["controller.fuzzy"] = False
    for j in JOINTS:
        out[f"controller.{j}.Kp_star"] = g[f"{j}.Kp"]
        out[f"controller.{j}.Kd_star"] = g[f"{j}.Kd"]
    return out


def force_limit(system) -> Optional[float]:
    """The system's own force limit: the supervisor's ``F_max`` start value [N] (None when
    the system has no supervisor)."""
    sup = system.components.get("supervisor")
    if sup is None or "F_max" not in sup.variables:
        return None
    return float(sup.variables["F_max"].start)


# ================================================================================ analysis
def _ok(res) -> bool:
    return bool(res) and not res.get("error") and not res.get("failure")


def peak_force(res) -> float:
    """``max |F_HM| = max hypot(Fx, Fy)`` over the run [N] (NaN without the columns)."""
    cols = res.get("columns") or []
    if "plant.Fx" not in cols or "plant.Fy" not in cols or not len(res["data"]):
        return math.nan
    d = res["data"]
    return float(np.max(np.hypot(d[:, cols.index("plant.Fx")], d[:, cols.index("plant.Fy")])))


def tripped(res) -> bool:
    cols = res.get("columns") or []
    if "supervisor.tripped" not in cols:
        return False
    return bool(np.any(res["data"][:, cols.index("supervisor.tripped")] > 0.5))


def safety(results: Dict[tuple, dict], f_max: Optional[float]) -> Dict[tuple, dict]:
    """Per Gauss-Seidel run ``(amplitude, case, controller)``: its peak force, whether the
    supervisor tripped, and ``unsafe`` (peak > ``f_max`` or a trip)."""
    out = {}
    for key, res in results.items():
        if len(key) != 4 or key[3] != "gauss-seidel" or not res or res.get("error"):
            continue
        peak, trip = peak_force(res), tripped(res)
        over = f_max is not None and math.isfinite(peak) and peak > f_max
        out[key[:3]] = dict(peak=peak, tripped=trip, unsafe=bool(over or trip))
    return out


def scheduled_span(res, joint: str) -> Tuple[float, float]:
    """``(min, max)`` of the scheduled ``Kp`` of a joint over a run."""
    cols = res["columns"]
    kp = res["data"][:, cols.index(f"controller.{joint}.Kp")]
    return float(np.min(kp)), float(np.max(kp))


def analyse(results: Dict[tuple, dict], amplitudes, cases, safe: Dict[tuple, dict]) -> dict:
    """``{(design, reference, amplitude, case, joint): entry}`` with, per metric, the fuzzy and
    the frozen value, ``ratio = frozen / fuzzy`` and ``difference = frozen - fuzzy``; peak
    force per case (joint ``cuff``); the fuzzy run's scheduled Kp range; the mean-gain check
    (the co-simulated fuzzy run's mean gains against those the frozen run used)."""
    out = {}
    for design, (_, init_ctrl, mean_ctrl) in DESIGNS.items():
        for ref, (_, idx) in FROZEN.items():
            frozen = (None, init_ctrl, mean_ctrl)[idx]
            for amp in amplitudes:
                for case in cases:
                    fz = results.get((amp, case, design, "gauss-seidel"))
                    fr = results.get((amp, case, frozen, "gauss-seidel"))
                    if not _ok(fz) or not _ok(fr):
                        continue
                    for joint in JOINTS:
                        e = {}
                        for metric, (key, _, _) in METRICS.items():
                            a = float(fz["metrics"][key][joint])
                            b = float(fr["metrics"][key][joint])
                            e[metric] = dict(fuzzy=a, frozen=b, ratio=b / a if a > 0 else math.nan,
                                             difference=b - a)
                        e["span"] = scheduled_span(fz, joint)
                        if ref == "frozen_mean":
                            used = mean_gains(fz["columns"], fz["data"])
                            cols = fr["columns"]
                            e["mean_check"] = max(
                                abs(used[f"{joint}.{g}"] - float(fr["data"][0, cols.index(
                                    f"controller.{joint}.{g}")])) for g in ("Kp", "Kd"))
                        out[(design, ref, amp, case, joint)] = e
                    a = safe.get((amp, case, design), {}).get("peak", math.nan)
                    b = safe.get((amp, case, frozen), {}).get("peak", math.nan)
                    out[(design, ref, amp, case, "cuff")] = dict(peak=dict(
                        fuzzy=a, frozen=b, ratio=b / a if a > 0 else math.nan, difference=b - a))
    return out


def summary(ablation: dict, design: str, ref: str, amp: str) -> dict:
    """Medians and extremes of the ablation's ratios over the cells of one design, reference
    and amplitude; cells where the adaptation helps (ratio > 1)."""
    out = {}
    for metric in ("position", "torque", "peak"):
        vals = [e[metric]["ratio"] for (d, r, a, _, _), e in ablation.items()
                if (d, r, a) == (design, ref, amp) and metric in e
                and math.isfinite(e[metric]["ratio"])]
        out[metric] = dict(n=len(vals), better=sum(v > 1.0 for v in vals),
                           median=float(np.median(vals)) if vals else math.nan,
                           lo=min(vals) if vals else math.nan, hi=max(vals) if vals else math.nan)
    spans = [e["span"][1] / e["span"][0] for (d, r, a, _, j), e in ablation.items()
             if (d, r, a) == (design, ref, amp) and "span" in e and e["span"][0] > 0]
    out["span"] = (min(spans), max(spans)) if spans else (math.nan, math.nan)
    return out


def verdict_rows(ablation: dict, tables: dict, safe: Dict[tuple, dict]) -> List[tuple]:
    """The ablation's rows of verdicts.csv: ``(baseline, amplitude, table, case, joint,
    pd, fuzzy, design, ratio, difference, pd_unsafe, fuzzy_unsafe)``, the frozen scheduler
    as the ``pd`` of the row (it is a PD), per cell of Tables 4, 5, 7, 8 and per case's peak
    force (table ``peak_force``, joint ``cuff``)."""
    rows = []
    for (design, ref, amp, case, joint), e in ablation.items():
        frozen = DESIGNS[design][FROZEN[ref][1]]
        unsafe = (safe.get((amp, case, frozen), {}).get("unsafe", False),
                  safe.get((amp, case, design), {}).get("unsafe", False))
        if joint == "cuff":
            v = e["peak"]
            rows.append((ref, amp, "peak_force", case, "cuff", v["frozen"], v["fuzzy"], design,
                         v["ratio"], v["difference"], *unsafe))
            continue
        for tkey, (metric_key, cases) in tables.items():
            if case not in cases:
                continue
            metric = next(m for m, (k, _, _) in METRICS.items() if k == metric_key)
            v = e[metric]
            rows.append((ref, amp, tkey, case, joint, v["frozen"], v["fuzzy"], design,
                         v["ratio"], v["difference"], *unsafe))
    return rows
