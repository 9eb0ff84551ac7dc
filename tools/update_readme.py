"""Write the computed blocks of the docs from what ``make run`` left under ``out/``:
``make readme``.

    .venv/bin/python tools/update_readme.py [--out out] [--docs FILE ...]

Each block goes into whichever of the ``--docs`` files (default README.md, docs/RESULTS.md,
controller_fmu/README.md) holds its markers (today docs/RESULTS.md), and into no other file:

* the paper's verdict sentences, between the markers of
  ``cosim.studies.paper_report.README_BEGIN`` / ``README_END``, from
  ``OUT/paper/verdicts.csv`` and the force limit in ``OUT/paper/paper_metrics.json``;
* the short fault campaign's table, between the markers of
  ``cosim.studies.faults_report.README_BEGIN`` / ``README_END``, from ``OUT/faults/faults.csv``;
* when ``OUT/adaptation/adaptation.json`` is there (``cosim/run.py paper --adaptation``, not
  part of ``make run``): the adaptation study's paragraph, in README.md and
  controller_fmu/README.md of the default docs (``python -m cosim.studies.adaptation --readme``), and its per-cell
  table with its verdict (from ``adaptation.md``) between :data:`ADAPTATION_TABLE` markers;
* when ``OUT/paper_sensitivity/sensitivity.md`` is there (``cosim/run.py paper
  --sensitivity``, not part of ``make run``): its table between :data:`SENSITIVITY_TABLE`
  markers.

The numbers are computed, never typed: this is the one command that puts them into the
tracked docs (``make run`` itself leaves the tree as it is). Exit status 0, or 2 with one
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
#: the markers of the tables copied from the studies' own reports
ADAPTATION_TABLE = ("<!-- adaptation table: written by make readme from out/adaptation/adaptation.md -->",
                    "<!-- end of the adaptation table -->")
SENSITIVITY_TABLE = ("<!-- sensitivity table: written by make readme from "
                     "out/paper_sensitivity/sensitivity.md -->",
                     "<!-- end of the sensitivity table -->")


def copy_table(docs, report_md: Path, first_header: str, markers, what: str) -> None:
    """The table of a study's report into the docs holding ``markers``, with the report's
    verdict line when it has one."""
    from cosim.studies import report
    text = report_md.read_text()
    table = report.markdown_table(text, first_header)
    if not table:
        print(f"{PROG}: warning: {report_md} has no table starting {first_header!r}",
              file=sys.stderr)
        return
    verdict = next((line for line in text.splitlines() if line.startswith("**Verdict**")), "")
    body = f"(from `{report_md.relative_to(ROOT) if report_md.is_relative_to(ROOT) else report_md}`)\n\n" \
        + table + (f"\n{verdict}\n" if verdict else "")
    into = [d for d in docs if d.is_file() and report.replace_block(d, *markers, body)]
    if into:
        print(f"{PROG}: wrote {what} into {', '.join(map(str, into))}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out"), help="what make run wrote")
    parser.add_argument("--docs", nargs="+", default=[str(ROOT / "README.md"),
                                                      str(ROOT / "docs" / "RESULTS.md"),
                                                      str(ROOT / "controller_fmu" / "README.md")],
                        help="the files whose marked blocks are rewritten")
    args = parser.parse_args(argv)
    from cosim.studies import faults_report, paper_report
    out, docs = Path(args.out), [Path(d) for d in args.docs]
    need = [out / "paper" / "verdicts.csv", out / "paper" / "paper_metrics.json",
            out / "faults" / "faults.csv"]
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        print(f"{PROG}: error: {', '.join(missing)} not found; run 'make run' first",
              file=sys.stderr)
        return 2
    f_max = json.loads(need[1].read_text())["analysis"]["f_max"]
    blocks = (("the paper's verdicts", lambda d: paper_report.update_readme(d, need[0], f_max)),
              ("the short fault campaign's table", lambda d: faults_report.update_readme(d, need[2])))
    for what, write in blocks:
        into = [d for d in docs if d.is_file() and write(d)]
        if into:
            print(f"{PROG}: wrote {what} into {', '.join(map(str, into))}")
        else:
            print(f"{PROG}: warning: no file of {', '.join(map(str, docs))} has the markers "
                  f"of {what}", file=sys.stderr)
    study = out / "adaptation" / "adaptation.json"
    if study.is_file():          # the adaptation study's paragraph (not part of make run)
        from cosim.studies import adaptation_report
        rec = json.loads(study.read_text())
        for path in docs:
            if path.is_file() and adaptation_report.update_readme(path, rec):
                print(f"{PROG}: wrote the adaptation study's paragraph into {path}")
        copy_table(docs, out / "adaptation" / "adaptation.md", "| cell | adaptive",
                   ADAPTATION_TABLE, "the adaptation study's table")
    sens = out / "paper_sensitivity" / "sensitivity.md"
    if sens.is_file():
        copy_table(docs, sens, "| b [N", SENSITIVITY_TABLE, "the sensitivity study's table")
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
