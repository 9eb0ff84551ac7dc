"""``run.py faults``: the fault campaign, single faults with and without the safety
supervisor (:mod:`cosim.studies.faults`), recorded run by run (a rerun resumes).

:mod:`cosim.cli.run` parses and checks the options; this module opens the output folder and
calls the campaign."""
from __future__ import annotations

from pathlib import Path

from cosim.core import outdir


def campaign(args, prog: str) -> int:
    """``faults [--short] [--jobs N] [--system SSP] [--out DIR]``."""
    from cosim.studies import faults, stopping
    out = outdir.check_out(outdir.out_option(args.out, outdir.default_root() / "faults"),
                           ("faults.csv", "report.md"))

    def run(say):
        report = faults.run_campaign(out, faults.SHORT if args.short else faults.FULL,
                                     jobs=args.jobs, progress=args.progress,
                                     ssp_path=Path(args.system) if args.system else None,
                                     say=say)
        return f"faults: wrote {report} and {report.parent / 'faults.csv'}"
    return stopping.run_study(prog, run)
