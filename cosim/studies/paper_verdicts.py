"""verdicts.csv of the paper's protocol: its columns (:data:`VERDICT_COLUMNS`), its rows from
the analysis (:func:`verdict_rows`, one a cell), written (:func:`write_verdicts`) and read
back (:func:`as_dicts`, :func:`read_verdicts`) -- what :mod:`cosim.studies.paper` writes and
:mod:`cosim.studies.paper_report` puts into words.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Iterable, List

from cosim.studies import paper_ablation, report
from cosim.studies.paper_cases import AMPLITUDES, BASELINES, CASES, JOINTS, TABLES

__all__ = ["VERDICT_COLUMNS", "verdict_rows", "write_verdicts", "as_dicts", "read_verdicts"]

#: verdicts.csv: one row a cell; ``pd`` is the reference's value (a PD baseline, or the fuzzy
#: design's own scheduler frozen), ``ratio = pd / fuzzy``, ``difference = pd - fuzzy``, the
#: ``*_unsafe`` flags those of the two runs (peak force over the supervisor's F_max, or a trip)
VERDICT_COLUMNS = ("baseline", "amplitude", "table", "case", "joint", "pd", "fuzzy", "design",
                   "ratio", "difference", "pd_unsafe", "fuzzy_unsafe")


def verdict_rows(A: dict) -> List[tuple]:
    """The rows of ``verdicts.csv`` (:data:`VERDICT_COLUMNS`): first what the adaptation adds
    (baselines ``frozen_init``, ``frozen_mean``, each fuzzy design; peak force as table
    ``peak_force``), then the ZN-initialised fuzzy PD against the ZN PD, then the shipped
    design against both PD baselines, per cell of Tables 4, 5, 7 and 8 and amplitude."""
    safe = A.get("safety", {})
    tables = {t: (metric, rows) for t, (_, metric, _, rows, _) in TABLES.items()}
    out = list(paper_ablation.verdict_rows(A.get("ablation", {}), tables, safe))
    for baseline, (pd_key, _, _) in BASELINES.items():
        for design in ("fuzzy_zn", "fuzzy") if baseline == "zn" else ("fuzzy",):
            for amp in AMPLITUDES:
                for tkey, (_, _, _, rows, _) in TABLES.items():
                    table = A["tables"].get((baseline, amp, tkey, design) if design != "fuzzy"
                                            else (baseline, amp, tkey))
                    if table is None:
                        continue
                    for case in rows:
                        unsafe = tuple(safe.get((amp, case, c), {}).get("unsafe", False)
                                       for c in (pd_key, design))
                        for j, joint in enumerate(JOINTS):
                            a, b = table[case][2 * j], table[case][2 * j + 1]
                            out.append((baseline, amp, tkey, case, joint, a, b, design,
                                        a / b if b > 0 else math.nan, a - b, *unsafe))
                for case in CASES:          # the peak force of each run of the comparison
                    runs = [safe.get((amp, case.key, c)) for c in (pd_key, design)]
                    if None in runs:
                        continue
                    a, b = runs[0]["peak"], runs[1]["peak"]
                    out.append((baseline, amp, "peak_force", case.key, "cuff", a, b, design,
                                a / b if b > 0 else math.nan, a - b, runs[0]["unsafe"],
                                runs[1]["unsafe"]))
    return out


def write_verdicts(A: dict, path: Path) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(VERDICT_COLUMNS)
        for row in verdict_rows(A):
            w.writerow([*row[:5], *(repr(float(v)) for v in row[5:7]), row[7],
                        *(repr(float(v)) for v in row[8:10]),
                        *("true" if v else "false" for v in row[10:12])])
    return path


def as_dicts(rows: Iterable) -> List[dict]:
    """Verdict rows (tuples of :func:`verdict_rows`, or dicts read from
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
