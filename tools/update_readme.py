"""Write README.md's computed blocks from what ``make run`` left under ``out/``: ``make readme``.

    .venv/bin/python tools/update_readme.py [--out out]

* the paper's verdict sentences, between the markers of
  ``cosim.studies.paper_report.README_BEGIN`` / ``README_END``, from
  ``OUT/paper/verdicts.csv`` and the force limit in ``OUT/paper/paper_metrics.json``;
* the short fault campaign's table, between the markers of
  ``cosim.studies.faults.README_BEGIN`` / ``README_END``, from ``OUT/faults/faults.csv``;
* when ``OUT/adaptation/adaptation.json`` is there (``cosim/run.py paper --adaptation``, not
  part of ``make run``): the adaptation study's paragraph, in README.md and
  controller_fmu/README.md (``python -m cosim.studies.adaptation --readme``).

The numbers are computed, never typed: this is the one command that puts them into the
tracked README (``make run`` itself leaves the tree as it is). Exit status 0, or 2 with one
line naming the output that is missing (run ``make run`` first).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cosim import startup

startup.guard(__name__, "update_readme.py")   # a Ctrl-C while importing: one line, 130

ROOT = Path(__file__).resolve().parents[1]
PROG = "update_readme.py"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out"), help="what make run wrote")
    parser.add_argument("--readme", default=str(ROOT / "README.md"))
    args = parser.parse_args(argv)
    from cosim.studies import faults, paper_report
    out, readme = Path(args.out), Path(args.readme)
    need = [out / "paper" / "verdicts.csv", out / "paper" / "paper_metrics.json",
            out / "faults" / "faults.csv"]
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        print(f"{PROG}: error: {', '.join(missing)} not found; run 'make run' first",
              file=sys.stderr)
        return 2
    f_max = json.loads(need[1].read_text())["analysis"]["f_max"]
    wrote = []
    if paper_report.update_readme(readme, need[0], f_max):
        wrote.append("the paper's verdicts")
    else:
        print(f"{PROG}: warning: {readme} has no paper verdict markers", file=sys.stderr)
    if faults.update_readme(readme, need[2]):
        wrote.append("the short fault campaign's table")
    else:
        print(f"{PROG}: warning: {readme} has no fault campaign markers", file=sys.stderr)
    study = out / "adaptation" / "adaptation.json"
    if study.is_file():
        from cosim.studies import adaptation
        rec = json.loads(study.read_text())
        for path in (readme, ROOT / "controller_fmu" / "README.md"):
            if adaptation.update_readme(path, rec):
                wrote.append(f"the adaptation study's paragraph ({path})")
    print(f"{PROG}: wrote {' and '.join(wrote) or 'nothing'} into {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
