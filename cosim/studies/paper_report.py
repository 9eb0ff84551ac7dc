"""The paper report's verdicts in words, from the rows of ``verdicts.csv``; its sections on
the ablation, the Ziegler-Nichols reading and the safety of the runs; and the README's verdict
paragraph (written between markers by ``tools/run_main.py``, never typed).

Every sentence here is computed from the verdict rows (:data:`cosim.studies.paper.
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

import csv
import math
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence

import numpy as np

from cosim.studies import report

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

#: verdicts.csv: one row a cell; ``pd`` is the reference's value (a PD baseline, or the fuzzy
#: design's own scheduler frozen), ``ratio = pd / fuzzy``, ``difference = pd - fuzzy``, the
#: ``*_unsafe`` flags those of the two runs (peak force over the supervisor's F_max, or a trip)
VERDICT_COLUMNS = ("baseline", "amplitude", "table", "case", "joint", "pd", "fuzzy", "design",
                   "ratio", "difference", "pd_unsafe", "fuzzy_unsafe")


# ================================================================================ rows
def as_dicts(rows: Iterable) -> List[dict]:
    """Verdict rows (tuples of :func:`cosim.studies.paper.verdict_rows`, or dicts read from
    verdicts.csv) as dicts with numbers and booleans."""
    out = []
    for r in rows:
        d = dict(zip(VERDICT_COLUMNS, r)) if not isinstance(r, dict) else dict(r)
        for k in ("pd", "fuzzy", "ratio", "difference"):
            d[k] = report.to_float(d[k])
        for k in ("pd_unsafe", "fuzzy_unsafe"):
            d[k] = d[k] if isinstance(d[k], bool) else str(d[k]).lower() == "true"
        out.append(d)
    return out


def read_verdicts(path) -> List[dict]:
    with open(path, newline="") as fh:
        return as_dicts(csv.DictReader(fh))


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
