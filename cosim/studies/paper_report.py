"""The paper report: ``report.md`` of the protocol (:func:`write_report`), its verdicts in
words, from the rows of ``verdicts.csv``; its sections on the ablation, the Ziegler-Nichols
reading and the safety of the runs; and the README's verdict paragraph (written between
markers by ``tools/run_main.py``, never typed).

Every sentence here is computed from the verdict rows (:data:`cosim.studies.paper_verdicts.
VERDICT_COLUMNS`, a row a cell) so that the report and the README say the same thing:

1. what the adaptation adds: the shipped fuzzy PD against its own scheduler frozen at the
   initial and at the run-mean gains (:mod:`cosim.studies.paper_ablation`);
2. the paper's protocol as printed: the fuzzy PD initialised by Ziegler-Nichols against the
   ZN PD (the same comparison as 1 at the initial gains, for that design);
3. the shipped design (optimised base gains, a different design) against both PD baselines;
4. the runs whose peak interaction force exceeds the supervisor's force limit: unsafe.

Cells are counted once each: Tables 4 and 7 (and 5 and 8) share the 0 kg, 1/3 Hz case, so
the four tables hold 20 distinct cells (10 position, 10 torque), not 24.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from cosim.core.ssp import ROOT
from cosim.exo.system import read
from cosim.studies import report
from cosim.studies.paper_cases import (AMPLITUDES, BASELINES, CASES, CONTROLLER_LABELS,
                                       EVENT_WINDOW, FIGURES, JOINTS, PAPER_TABLES, TABLES,
                                       _controller_module, case_label, delay_margin_lines,
                                       tuned_file_status, tuned_pd, zn_lines)
from cosim.studies.paper_verdicts import (VERDICT_COLUMNS, as_dicts, read_verdicts,
                                          verdict_rows)

README_BEGIN = "<!-- paper verdicts: written by make readme (tools/update_readme.py) from out/paper/verdicts.csv -->"
README_END = "<!-- end of the paper verdicts -->"

#: table -> metric of its cells
METRIC_OF = {"table4": "position", "table7": "position", "table5": "torque",
             "table8": "torque", "peak_force": "peak force"}
#: baseline -> what the reference of the row is
REFERENCE = {"frozen_init": "its scheduler frozen at the initial gains Kp*, Kd*",
             "frozen_mean": "its scheduler frozen at the run-mean gains",
             "zn": "the Ziegler–Nichols PD", "optimised": "the PD optimised per case"}
#: the paper's own medians PD/fuzzy (Tables 4, 5, 7; docs/MODEL.md section 5)
PAPER_RATIO = {"position": "2.45 (Table 4), 4 (Table 7)", "torque": "3.38 (Table 5)"}
CASE_LABEL = {"0kg": "0 kg", "5kg": "5 kg", "10kg": "10 kg", "f1/2": "0 kg at 1/2 Hz",
              "f1/6": "0 kg at 1/6 Hz"}
_f = report.fmt

# ================================================================================ rows
def distinct(rows: Sequence[dict], baseline: str, design: str, amplitude: str,
             metric: str) -> List[dict]:
    """The rows of one comparison and metric, each (case, joint) once."""
    seen, out = set(), []
    for r in rows:
        if (r["baseline"], r["design"], r["amplitude"]) != (baseline, design, amplitude):
            continue
        if METRIC_OF.get(r["table"]) != metric or (r["case"], r["joint"]) in seen:
            continue
        seen.add((r["case"], r["joint"]))
        out.append(r)
    return out


def stats(cells: Sequence[dict]) -> dict:
    """``n``, cells where the fuzzy PD is lower (``better``), median / min / max of the ratio
    reference / fuzzy and the median difference reference - fuzzy."""
    ratios = [c["ratio"] for c in cells if math.isfinite(c["ratio"])]
    diffs = [c["difference"] for c in cells if math.isfinite(c["difference"])]
    return dict(n=len(cells), better=sum(c["fuzzy"] < c["pd"] for c in cells),
                median=float(np.median(ratios)) if ratios else math.nan,
                lo=min(ratios) if ratios else math.nan, hi=max(ratios) if ratios else math.nan,
                diff=float(np.median(diffs)) if diffs else math.nan)


def _phrase(s: dict, what: str) -> str:
    return (f"{what} ratio {_f(s['median'], 3)} (median; {_f(s['lo'], 3)}–{_f(s['hi'], 3)}, "
            f"median difference {_f(s['diff'], 3)}; the fuzzy PD lower in {s['better']} of "
            f"{s['n']})")


def _comparison(rows, baseline, design, amplitude) -> Dict[str, dict]:
    return {m: stats(distinct(rows, baseline, design, amplitude, m))
            for m in ("position", "torque", "peak force")}


# ================================================================================ sentences
def adaptation_sentence(rows: Sequence[dict], design: str = "fuzzy", amplitude: str = "pi3",
                        tolerance: float = 0.01,
                        references: Sequence[str] = ("frozen_init", "frozen_mean")) -> str:
    """What the adaptation adds to ``design``: against its scheduler frozen at the initial
    and at the run-mean gains; ``tolerance``: a median ratio within 1 +- tolerance is "no
    more than the frozen gains"."""
    parts, verdict = [], []
    for ref in references:
        c = _comparison(rows, ref, design, amplitude)
        if not c["position"]["n"]:
            continue
        parts.append(f"against {REFERENCE[ref]}: " + "; ".join(
            _phrase(c[m], m) for m in ("position", "torque", "peak force") if c[m]["n"]))
        worst = max(c["position"]["median"], c["torque"]["median"])
        if ref == "frozen_mean" and worst <= 1.0 + tolerance:
            verdict.append("a fixed PD at the gains the scheduler used on average does as well "
                           f"(median ratios within {1 + tolerance:g}): the adaptation adds no "
                           "more than a constant gain offset")
        elif ref == "frozen_mean":
            verdict.append("the scheduler does better than a fixed PD at its own mean gains")
    if not parts:
        return ""
    return ("**What the adaptation adds** (the same controller with its scheduler frozen, "
            "ratio = frozen / fuzzy, > 1: the adaptation helps; cells counted once) — "
            + "; ".join(parts) + (". So " + "; ".join(verdict) if verdict else "") + ".")


def comparison_sentence(rows: Sequence[dict], baseline: str, design: str,
                        amplitude: str = "pi3", label: str = "") -> str:
    c = _comparison(rows, baseline, design, amplitude)
    if not c["position"]["n"]:
        return ""
    n = c["position"]["n"] + c["torque"]["n"]
    won = c["position"]["better"] + c["torque"]["better"]
    claim = "holds" if won == n else "fails" if won == 0 else f"holds in {won} of {n} cells"
    return (f"**{label or design} against {REFERENCE[baseline]}** (ratio = PD / fuzzy): "
            + "; ".join(_phrase(c[m], m) for m in ("position", "torque") if c[m]["n"])
            + f" (the paper: {PAPER_RATIO['position']} on position, {PAPER_RATIO['torque']} "
            f"on torque) — the paper's claim {claim}.")


def unsafe_runs(rows: Sequence[dict], amplitude: Optional[str] = None) -> List[tuple]:
    """``(controller, case, amplitude, peak)`` of every run over the force limit, once each,
    from the ``peak_force`` rows."""
    names = {"zn": "Ziegler–Nichols PD", "optimised": "optimised PD"}
    design_names = {"fuzzy": "fuzzy PD (shipped)", "fuzzy_zn": "ZN-initialised fuzzy PD"}
    seen, out = set(), []
    for r in rows:
        if r["table"] != "peak_force" or (amplitude and r["amplitude"] != amplitude):
            continue
        ref = (names.get(r["baseline"]) or
               f"{design_names[r['design']]} frozen at its "
               f"{'initial' if r['baseline'] == 'frozen_init' else 'mean'} gains")
        if r["baseline"] == "frozen_init" and r["design"] == "fuzzy_zn":
            ref = names["zn"]                 # the same run: the ZN PD
        for name, unsafe, peak in ((ref, r["pd_unsafe"], r["pd"]),
                                   (design_names[r["design"]], r["fuzzy_unsafe"], r["fuzzy"])):
            key = (name, r["case"], r["amplitude"])
            if unsafe and key not in seen:
                seen.add(key)
                out.append((name, r["case"], r["amplitude"], peak))
    return out


def safety_sentence(rows: Sequence[dict], f_max: Optional[float]) -> str:
    if f_max is None:
        return ("**Safety**: the system has no supervisor, so no force limit to judge the runs "
                "by.")
    bad = unsafe_runs(rows)
    if not bad:
        return (f"**Safety**: every run stays within the supervisor's force limit F_max = "
                f"{_f(f_max)} N.")
    amp = {"pi3": "π/3", "3pi": "3/π"}
    return (f"**Unsafe** (peak |F_HM| over the supervisor's force limit F_max = {_f(f_max)} N, "
            "or a trip): " + "; ".join(
                f"the {name} at {CASE_LABEL.get(case, case)}, A = {amp.get(a, a)} "
                f"({_f(peak)} N)" for name, case, a, peak in bad)
            + ". A baseline that presses more than the limit into the wearer is not a usable "
              "controller, whatever its RMS.")


def verdict_sentences(rows: Sequence[dict], f_max: Optional[float]) -> List[str]:
    """The verdicts in order, the adaptation's own effect first (A = π/3)."""
    out = [adaptation_sentence(rows, "fuzzy"),
           comparison_sentence(rows, "zn", "fuzzy_zn", label="The paper's protocol as "
                               "printed — the fuzzy PD initialised by Ziegler–Nichols —"),
           adaptation_sentence(rows, "fuzzy_zn", references=("frozen_mean",)).replace(
               "**What the adaptation adds**", "**What its adaptation adds**"),
           comparison_sentence(rows, "zn", "fuzzy", label="The shipped design (optimised base "
                               "gains: a different design from the paper's)"),
           comparison_sentence(rows, "optimised", "fuzzy", label="The shipped design"),
           safety_sentence(rows, f_max)]
    return [s for s in out if s]


# ================================================================================ README
def readme_block(verdicts_csv, f_max: Optional[float]) -> str:
    rows = read_verdicts(verdicts_csv)
    lines = [README_BEGIN, ""] + [f"* {s}" for s in verdict_sentences(rows, f_max)]
    return "\n".join(lines + ["", README_END])


def update_readme(readme: Path, verdicts_csv: Path, f_max: Optional[float]) -> bool:
    """Replace the README's verdict block between the markers; False when it has none."""
    text = Path(readme).read_text()
    a, b = text.find(README_BEGIN), text.find(README_END)
    if a < 0 or b < a:
        return False
    Path(readme).write_text(text[:a] + readme_block(verdicts_csv, f_max)
                            + text[b + len(README_END):])
    return True


# ================================================================================ report
def lead_section(A: dict, rows: Sequence[dict]) -> List[str]:
    """The report's first section: the verdicts, the adaptation's own effect first."""
    L = ["## Verdicts\n",
         "Computed from `verdicts.csv` (the same sentences go into README.md); A = π/3, each "
         "of the 20 distinct cells of Tables 4, 5, 7 and 8 once (Tables 4 and 7, 5 and 8 "
         "share the 0 kg, 1/3 Hz case).\n"]
    L += [f"{k}. {s}" for k, s in enumerate(verdict_sentences(rows, A.get("f_max")), 1)]
    return L + [""]


def ablation_section(A: dict, cases, amplitudes) -> List[str]:
    from cosim.studies import paper_ablation as ab
    L = ["## What the adaptation adds: the scheduler frozen (ablation)\n",
         "Each fuzzy design beside the same controller with its scheduler frozen (`fuzzy = "
         "false`): at its initial gains Kp*, Kd*, and at the mean over its run of the gains it "
         "used. Ratio = frozen / fuzzy (> 1: the adaptation helps). Scheduled Kp: min–max "
         "over the fuzzy run.\n"]
    abl = A.get("ablation", {})
    for design, (label, _, _) in ab.DESIGNS.items():
        for amp, (_, alabel) in amplitudes.items():
            if not any(k[0] == design and k[2] == amp for k in abl):
                continue
            L.append(f"**{label}**, {alabel}\n")
            L.append("| case | joint | position RMS fuzzy [rad] | frozen at Kp*, Kd* (ratio) | "
                     "frozen at mean (ratio) | torque RMS fuzzy [N·m] | frozen at Kp*, Kd* "
                     "(ratio) | frozen at mean (ratio) | scheduled Kp (max/min) |")
            L.append("|---|---|---|---|---|---|---|---|---|")
            checks = []
            for case in cases:
                for joint in ab.JOINTS:
                    i = abl.get((design, "frozen_init", amp, case.key, joint))
                    m = abl.get((design, "frozen_mean", amp, case.key, joint))
                    if not i or not m:
                        continue
                    checks.append(m.get("mean_check", math.nan))
                    lo, hi = i["span"]
                    cells = []
                    for metric in ("position", "torque"):
                        cells += [_f(i[metric]["fuzzy"]),
                                  f"{_f(i[metric]['frozen'])} ({_f(i[metric]['ratio'], 3)})",
                                  f"{_f(m[metric]['frozen'])} ({_f(m[metric]['ratio'], 3)})"]
                    L.append(f"| {CASE_LABEL.get(case.key, case.key)} | {joint} | "
                             + " | ".join(cells) + f" | {_f(lo)}–{_f(hi)} "
                             f"({_f(hi / lo if lo > 0 else math.nan, 3)}) |")
            if checks:
                L.append(f"\nThe frozen-at-mean runs' gains (their Kp, Kd outputs) against "
                         f"the mean of the fuzzy run's: largest difference "
                         f"{_f(max(checks), 3)}.\n")
    return L


def safety_section(A: dict, cases, amplitudes, controllers: Dict[str, str]) -> List[str]:
    """Peak |F_HM| of every Gauss-Seidel run, with the unsafe column."""
    f_max = A.get("f_max")
    safe = A.get("safety", {})
    L = ["## Peak interaction force and safety\n",
         "Peak |F_HM| = max hypot(Fx, Fy) over each run [N]; **unsafe**: over the force limit "
         "of the system's supervisor, "
         + (f"F_max = {_f(f_max)} N" if f_max is not None else "none (no supervisor)")
         + " (its default, read from the system), or the supervisor tripped.\n"]
    for amp, (_, alabel) in amplitudes.items():
        present = [c for c in controllers if any((amp, k.key, c) in safe for k in cases)]
        L.append(f"{alabel}\n")
        L.append("| case | " + " | ".join(controllers[c] for c in present) + " | unsafe |")
        L.append("|---|" + "---|" * (len(present) + 1))
        for case in cases:
            cells, bad = [], []
            for c in present:
                e = safe.get((amp, case.key, c))
                if e is None:
                    cells.append("—")
                    continue
                cells.append(_f(e["peak"]) + (" (tripped)" if e["tripped"] else ""))
                if e["unsafe"]:
                    bad.append(controllers[c])
            L.append(f"| {CASE_LABEL.get(case.key, case.key)} | " + " | ".join(cells)
                     + f" | {', '.join(bad) if bad else 'none'} |")
        L.append("")
    return L


def zn_section(zn_file) -> List[str]:
    """The ZN-initialised design's output scaling per load and how well the ZN experiment is
    conditioned, as ``zn_gains.toml`` records them."""
    from controller_fmu import fuzzypd_model as ctl
    try:
        zn = ctl.load_tuned_gains(zn_file)
    except FileNotFoundError:
        return []
    L = ["## The paper's protocol as printed: the fuzzy PD initialised by Ziegler–Nichols\n",
         "Kp*, Kd* of the fuzzy PD are the ZN PD's own gains (paper §3.2.2 and §4; its "
         "conventional PD is the same controller without the scheduler, \"Kp1 = Kp*, "
         "Kd1 = Kd*\"); both output universes (ΔKp, ΔKd) are scaled by the largest factor "
         "s ≤ 1 at which every gain the scheduler can reach stays robustly stable (gain "
         "margin 1.25, one step of extra delay; `zn_gains.toml`, `tools/tune_controller.py "
         "--zn`), the input scalings are the shipped design's.\n"]
    seen = set()
    for c in zn.get("conventional_pd", []):
        if c["m_load"] in seen or "fuzzy_output_scale" not in c:
            continue
        seen.add(c["m_load"])
        s = c["fuzzy_output_scale"]
        L.append(f"- {c['m_load']:g} kg: s = {_f(s, 3)} (ΔKp ≤ {_f(10 * s, 3)}, as printed "
                 "10), Ku = " + _f(c["Ku"]) + f", Tu = {_f(1e3 * c['Tu'])} ms")
    cond = zn.get("conditioning", [])
    if cond:
        L += ["", "How well the ZN experiment is conditioned: the growth rate σ = ln ρ / h of "
              "the P-only loop's critical mode (ρ its spectral radius, linearised) at 0.96 Ku "
              "and 1.04 Ku, and the least damping ratio ζ of its oscillatory modes with the "
              "outer gain at zero; tiny values mean that Ku is set by a residual damping the experiment can hardly measure.\n",
              "| b [N·m·s/rad] | load [kg] | Ku | Tu [ms] | σ at 0.96 Ku [1/s] | σ at 1.04 Ku "
              "[1/s] | ζ at Kp = 0 |", "|---|---|---|---|---|---|---|"]
        for e in cond:
            L.append(f"| {e['b']:g} | {e['m_load']:g} | {_f(e['Ku'])} | {_f(1e3 * e['Tu'])} | "
                     f"{_f(e['growth_below'], 3)} | {_f(e['growth_above'], 3)} | "
                     f"{_f(e['zeta_zero'], 3)} |")
    return L + [""]


# ============================================================================ report.md
def write_report(results: Dict[tuple, dict], analysis: dict, out: Path, ssp: Path,
                 wall_total: float, figs: Dict[tuple, str]) -> Path:
    """report.md of the paper's protocol (:func:`cosim.studies.paper.run_protocol`) from its
    ``results``, their ``analysis`` (:func:`cosim.studies.paper.analyse`) and the figures
    ``figs`` rendered; returns its path."""
    out = Path(out)
    A = analysis
    w = report.Markdown()
    w("# The paper's protocol on the co-simulation: fuzzy PD against a Ziegler–Nichols and an "
      "optimised PD\n")
    w("*Direct force control of upper-limb exoskeleton based on fuzzy adaptive "
      "algorithm*, JVE 2018 (docs/MODEL.md section 5). Generated by `python cosim/run.py paper`; "
      "every number below is computed from the runs of this report, the paper's numbers are "
      "in parentheses.\n")
    # ---------------------------------------------------------------- set-up
    path, status = tuned_file_status()
    w("## Set-up\n")
    w(f"- System: `{Path(ssp).relative_to(ROOT) if Path(ssp).is_relative_to(ROOT) else ssp}` "
      f"(sha256 {report.sha12(ssp)}), instances {', '.join(read(ssp).components)}; 3 s at a "
      "communication step of 1 ms, Gauss-Seidel order; RMS as Eq. 16 over all 3001 rows.")
    w("- Plant: the default parameters of `plant_fmu/README.md` — no joint friction (b = 0 "
      "N·m·s/rad) and no reflected rotor inertia (Jr = 0 kg·m²): the paper's Table 2 is lost, "
      "so the absolute numbers are ours, not the paper's plant. Without friction, and with the "
      "fast inner loop cancelling the motors' back-EMF damping, the P-only outer loop turns "
      "unstable at a small gain, so the Ziegler–Nichols PD is a weak one here; `python "
      "cosim/run.py paper --sensitivity` re-runs the comparison on plants with friction and "
      "rotor inertia.")
    w(f"- Fuzzy PD: the controller's default (fixed) initial gains for every case, from `{path}`"
      + (f" — its header says: *{status}*" if status else "") + ": the delay-robust design "
      "(tuned with the controller's step of delay in the loop, robustly stable with one step "
      "more; `controller_fmu/README.md` §4).")
    w("- Two baselines, the conventional PD (fuzzy off) tuned for each case:")
    for baseline, (_, label, what) in BASELINES.items():
        w(f"  - **{baseline}** — {what}:")
        for case in CASES:
            note = A["notes"].get((baseline, case.key), "")
            if note == "tuned":
                st, _ = tuned_pd(case, baseline)
                gains = ", ".join(f"{j} Kp {st[f'controller.{j}.Kp_star']:.4g}, Kd "
                                  f"{st[f'controller.{j}.Kd_star']:.4g}" for j in JOINTS)
                w(f"    - {case_label(case)}: {gains}")
            else:
                w(f"    - {case_label(case)}: **not tuned** — the PD runs with the initial gains "
                  f"and fuzzy off ({note})")
    zn = zn_lines()
    if zn:
        w("  - Ziegler–Nichols experiment (ultimate gain and period of the P-only outer loop, "
          "both joints; the 0 kg cases share their gains, Ku does not depend on the motion): "
          + "; ".join(zn) + ".")
    w("- Amplitude: both readings, π/3 and 3/π, with the same gains (the gains files key "
      "them by load and frequency only).")
    w("- Controller timing: a digital controller — the law of the samples at t_k is applied "
      "from t_k+1 (no direct feedthrough), so every master runs the same loop. The fuzzy design "
      "and the optimised PDs are robustly stable with one communication step of delay more; "
      "their delay margin (the extra delay they tolerate, worst gain vector they can produce, "
      "linearised loop) is:")
    for line in delay_margin_lines():
        w(f"  - {line}")
    w("- Every cell of Tables 4, 5, 7 and 8 and every run's peak force, per comparison and "
      "amplitude: `verdicts.csv` (columns " + ", ".join(VERDICT_COLUMNS) + "; `pd` is the "
      "reference: a PD baseline, or the fuzzy design's own scheduler frozen).")
    if A["failures"]:
        w("\n**Runs that failed** (their rows up to the failure are used):\n")
        for f in A["failures"]:
            w(f"- {f}")
    w("")
    # ---------------------------------------------------------------- verdicts, ablation
    verdicts = as_dicts(verdict_rows(A))
    w.extend(lead_section(A, verdicts))
    w.extend(ablation_section(A, CASES, AMPLITUDES))
    w.extend(zn_section(_controller_module().ZN_GAINS_FILE))
    w.extend(safety_section(A, CASES, AMPLITUDES, CONTROLLER_LABELS))
    # ---------------------------------------------------------------- summary
    w("## Where we agree with the paper and where not: the shipped design (optimised base "
      "gains)\n")
    w("The shipped fuzzy PD's base gains come from an optimisation, not from Ziegler–Nichols: "
      "a different design from the paper's (its protocol as printed is above).\n")
    for baseline, (_, plabel, _) in BASELINES.items():
        w(f"### Against {plabel}\n")
        for amp, (_, label) in AMPLITUDES.items():
            w(f"**{label}**\n")
            for tkey, (title, metric, unit, rows, labels) in TABLES.items():
                c = A["claims"][(baseline, amp, tkey)]
                what = "position" if metric == "rms_position_error" else "interaction-torque"
                verdict = ("agrees" if c["fuzzy_better"] == c["cells"] else
                           "disagrees" if c["fuzzy_better"] == 0 else
                           f"holds in {c['fuzzy_better']} of {c['cells']} cells")
                text = (f"- {title.split(':')[0]}: the fuzzy PD has the lower {what} RMS in "
                        f"{c['fuzzy_better']} of {c['cells']} cells — the paper's claim (all "
                        f"cells) **{verdict}**")
                if c["exceptions"]:
                    text += f" (not in: {'; '.join(c['exceptions'])})"
                text += f"; median PD/fuzzy ratio {_f(c['ratio_median'], 3)}"
                if not math.isnan(c["paper_ratio_median"]):
                    text += (f" (paper {_f(c['paper_ratio_median'], 3)}); our values are "
                             f"{_f(c['magnitude_median'], 3)}× the paper's (median)")
                w(text + ".")
            ev = [e for (bl, a, _, _), e in A["events"].items() if a == amp and bl == baseline]
            wins = [e for e in ev if e["ratio_events"] > 1.0]
            larger = [e for e in ev if e["ratio_events"] > e["ratio_smooth"]]
            both = [e for e in wins if e["ratio_events"] > e["ratio_smooth"]]
            w(f"- Start and direction changes (±{EVENT_WINDOW:g} s windows): near these events "
              f"the fuzzy PD has the lower position RMS in {len(wins)} of {len(ev)} "
              f"case-joints, and its ratio to the PD is more favourable there than in the rest "
              f"of the run in {len(larger)} of {len(ev)}; both (the paper's \"better, most "
              f"clearly at motion start and direction changes\") in {len(both)} of {len(ev)} "
              "— **" + ("agrees" if ev and len(both) == len(ev) else
                        "disagrees" if not both else
                        f"holds in {len(both)} of {len(ev)} case-joints") + "**.")
            w("")
        dist = {amp: np.nanmean([A["claims"][(baseline, amp, t)]["log_distance"]
                                 for t in TABLES if PAPER_TABLES[t]]) for amp in AMPLITUDES}
        closer = min(dist, key=lambda a: dist[a])
        w(f"Closer to the paper's magnitudes: {AMPLITUDES[closer][1]} (mean |log(ours/paper)| "
          + ", ".join(f"{AMPLITUDES[a][1].split(' (')[0]}: {_f(d, 3)}" for a, d in dist.items())
          + "). Trends: " + _trends(A, baseline) + "\n")
    # ---------------------------------------------------------------- tables
    for tkey, (title, metric, unit, rows, labels) in TABLES.items():
        w(f"## {title} [{unit}]\n")
        paper = PAPER_TABLES[tkey]
        if paper is None:
            w("The paper's Table 8 is not in the text: our numbers only.\n")
        else:
            w("The paper's numbers (its PD is a Ziegler–Nichols one) in parentheses.\n")
        for amp, (_, label) in AMPLITUDES.items():
            w(f"{label}\n")
            w("| case | shoulder PD (ZN) | shoulder PD (optimised) | shoulder fuzzy | "
              "elbow PD (ZN) | elbow PD (optimised) | elbow fuzzy |")
            w("|---|---|---|---|---|---|---|")
            zt, ot = A["tables"][("zn", amp, tkey)], A["tables"][("optimised", amp, tkey)]
            for case, lab in zip(rows, labels):
                cells = []
                for j in range(2):
                    vals = (zt[case][2 * j], ot[case][2 * j], ot[case][2 * j + 1])
                    refs = ((paper[case][2 * j], None, paper[case][2 * j + 1]) if paper
                            else (None, None, None))
                    cells += [f"{_f(v)} ({_f(r)})" if r is not None else _f(v)
                              for v, r in zip(vals, refs)]
                w(f"| {lab} | " + " | ".join(cells) + " |")
            w("")
    # ---------------------------------------------------------------- events
    w("## Motion start and direction changes\n")
    w(f"RMS of q_H − q_M inside ±{EVENT_WINDOW:g} s windows around the motion start and the "
      "wearer's direction changes (shoulder: dq_H1 = 0; elbow: dq_H2 = 0 and the reversals at "
      "sin = 0), and in the rest of the run [rad]; ratio = PD / fuzzy.\n")
    for baseline, (_, plabel, _) in BASELINES.items():
        for amp, (_, label) in AMPLITUDES.items():
            w(f"{plabel}, {label}\n")
            w("| case | joint | PD near events | fuzzy near events | ratio | PD elsewhere | "
              "fuzzy elsewhere | ratio | larger near events? |")
            w("|---|---|---|---|---|---|---|---|---|")
            for case in CASES:
                for j in JOINTS:
                    e = A["events"].get((baseline, amp, case.key, j))
                    if not e:
                        continue
                    w(f"| {case_label(case)} | {j} | {_f(e['pd_events'])} | "
                      f"{_f(e['fuzzy_events'])} | {_f(e['ratio_events'], 3)} | "
                      f"{_f(e['pd_smooth'])} | {_f(e['fuzzy_smooth'])} | "
                      f"{_f(e['ratio_smooth'], 3)} | "
                      f"{'yes' if e['ratio_events'] > e['ratio_smooth'] else 'no'} |")
            w("")
    # ---------------------------------------------------------------- figures
    w("## Figures 7–12 (ours)\n")
    w("Each figure: tracking (q_H and q_M), position error q_H − q_M and interaction torque "
      "T_HM, shoulder (left) and elbow (right): the Ziegler–Nichols PD, the optimised PD and "
      "the fuzzy PD.\n")
    for num, (case, title) in FIGURES.items():
        for amp, (_, label) in AMPLITUDES.items():
            if (amp, num) in figs:
                w(f"![Fig. {num}, {title}, {label}]({figs[(amp, num)]})\n")
    # ---------------------------------------------------------------- co-simulation
    w("## Co-simulation checks\n")
    mono = A.get("monolithic")
    if mono:
        worst = ("none: bit-identical on every output" if mono["max_all"] == 0 else
                 f"{_f(mono['max_all'], 3)} ({mono['worst']})")
        w(f"- Gauss-Seidel against the monolithic loop over the same model code (default "
          f"case): largest difference over all outputs {worst}; on q_M "
          f"{_f(mono['max_qM'], 3)} rad (requirement: ≤ 1e-9 rad). "
          f"Stepping loop: co-simulation {mono['wall_cosim']:.3f} s, monolithic "
          f"{mono['wall_mono']:.3f} s.")
    w(f"- Real-time factor of the stepping loop, median over the {A['runs']} runs: "
      f"{_f(A['rtf_median'], 3)}×; the whole protocol took {wall_total:.1f} s of wall time.")
    w("- Jacobi against Gauss-Seidel (A = π/3). Jacobi reads every output at t_k before "
      "setting any input; the controller has no direct feedthrough, so the only edge this "
      "delays is the plant's T_HM, computed from q_H(t_k−1) instead of q_H(t_k) (a measurement "
      "of the wearer 1 ms old, outside the feedback loop). Δ = Jacobi − Gauss-Seidel. (The "
      "largest |ΔT_HM| is left out: it is the spring's response to the one-step-old q_H, the "
      "same for every controller, not a property of the controller.)\n")
    w("| case | controller | RMS q_H−q_M shoulder GS → Jacobi [rad] | elbow | ratio (worse "
      "joint) | max abs Δq_M shoulder / elbow [rad] | RMS T_HM shoulder GS → Jacobi [N·m] | "
      "elbow |")
    w("|---|---|---|---|---|---|---|---|")
    for (case, ctrl), e in A["jacobi"].items():
        fail = " (Jacobi run failed)" if e.get("failed") else ""
        w(f"| {case_label(next(c for c in CASES if c.key == case))} | {ctrl}{fail} | {_f(e['rms_pos_gs_shoulder'])} → "
          f"{_f(e['rms_pos_ja_shoulder'])} | {_f(e['rms_pos_gs_elbow'])} → "
          f"{_f(e['rms_pos_ja_elbow'])} | {_f(_jacobi_ratio(e), 3)} | "
          f"{_f(e['max_pos_shoulder'], 3)} / "
          f"{_f(e['max_pos_elbow'], 3)} | {_f(e['rms_trq_gs_shoulder'])} → "
          f"{_f(e['rms_trq_ja_shoulder'])} | {_f(e['rms_trq_gs_elbow'])} → "
          f"{_f(e['rms_trq_ja_elbow'])} |")
    ratios = [(_jacobi_ratio(e), key) for key, e in A["jacobi"].items()]
    ratios = [(r, k) for r, k in ratios if math.isfinite(r)]
    if ratios:
        r, (case, ctrl) = max(ratios)
        w(f"\nLargest Jacobi / Gauss-Seidel position-RMS ratio (worse joint): {_f(r, 3)} "
          f"({case_label(next(c for c in CASES if c.key == case))}, {ctrl}).")
    if ("pi3", "jacobi") in figs:
        w(f"\n![Jacobi against Gauss-Seidel]({figs[('pi3', 'jacobi')]})\n")
    return w.write(out / "report.md")


def _jacobi_ratio(e: dict) -> float:
    """Jacobi / Gauss-Seidel position RMS of the worse joint."""
    r = [e[f"rms_pos_ja_{j}"] / e[f"rms_pos_gs_{j}"] for j in JOINTS if e[f"rms_pos_gs_{j}"] > 0]
    return max(r) if r else math.nan


def _trends(A, baseline: str) -> str:
    parts = []
    for amp in ("pi3",):
        t4 = A["tables"][(baseline, amp, "table4")]
        for k, name in ((0, "shoulder PD"), (2, "elbow PD")):
            vals = [t4[c][k] for c in ("0kg", "5kg", "10kg")]
            grows = all(b > a for a, b in zip(vals, vals[1:]))
            parts.append(f"{name} position RMS {'grows' if grows else 'does not grow'} with the "
                         f"load ({', '.join(_f(v, 3) for v in vals)} rad; paper: grows)")
        t7 = A["tables"][(baseline, amp, "table7")]
        for k, name in ((1, "shoulder fuzzy"),):
            vals = [t7[c][k] for c in ("f1/2", "0kg", "f1/6")]
            rises = all(b > a for a, b in zip(vals, vals[1:]))
            falls = all(b < a for a, b in zip(vals, vals[1:]))
            parts.append(f"{name} position RMS from 1/2 to 1/6 Hz "
                         f"{'rises' if rises else 'falls' if falls else 'is not monotone'} "
                         f"({', '.join(_f(v, 3) for v in vals)} rad; paper: rises)")
    return "; ".join(parts) + " (A = π/3)."


def main(argv=None) -> int:
    """``python -m cosim.studies.paper_report [--readme] DIR``: print the verdict sentences
    of a paper run's folder (its verdicts.csv and paper_metrics.json), or write them into
    README.md between the markers."""
    import argparse
    import json
    import sys
    parser = argparse.ArgumentParser(prog="python -m cosim.studies.paper_report",
                                     description=main.__doc__.split("\n")[0])
    parser.add_argument("folder", help="the paper run's --out folder (e.g. out/paper)")
    parser.add_argument("--readme", action="store_true", help="write them into README.md")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    try:
        f_max = json.loads((folder / "paper_metrics.json").read_text())["analysis"]["f_max"]
        block = readme_block(folder / "verdicts.csv", f_max)
    except (OSError, KeyError, ValueError) as err:
        print(f"paper_report: error: {folder}: {err}; run 'python cosim/run.py paper --out "
              f"{folder}' first", file=sys.stderr)
        return 2
    if not args.readme:
        print(block)
        return 0
    readme = Path(__file__).resolve().parents[2] / "README.md"
    if not update_readme(readme, folder / "verdicts.csv", f_max):
        print(f"paper_report: error: {readme} has no verdict markers ({README_BEGIN})",
              file=sys.stderr)
        return 2
    print(f"wrote the verdicts into {readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
