"""``run.py paper``: the paper's protocol, and its variants ``--sensitivity`` (the verdict on
other plants) and ``--adaptation`` (the best adaptive design against the best fixed PD).

:mod:`cosim.cli.run` parses and checks the options (one parser for every scenario); this
module opens the output folder and calls the study (:mod:`cosim.studies.paper`,
:mod:`cosim.studies.sensitivity`, :mod:`cosim.studies.adaptation`)."""
from __future__ import annotations

from pathlib import Path

from cosim.core import outdir
from cosim.core.errors import ConfigurationError


def protocol(args, prog: str) -> int:
    """``paper``: Tables 4, 5, 7, 8 and Figs. 7-12, recorded run by run (a rerun resumes)."""
    from cosim.studies import paper, stopping
    out = outdir.check_out(outdir.out_option(args.out, outdir.default_root() / "paper"))
    return stopping.run_study(prog, lambda say: "paper: wrote " + str(
        paper.run_protocol(out, jobs=args.jobs, progress=args.progress,
                           ssp=Path(args.system) if args.system else paper.DEFAULT_SSP,
                           say=say)))


def variant(args, prog: str) -> int:
    """``paper --adaptation`` (with ``--write-tuned``, ``--map-corner``) or ``paper
    --sensitivity`` (with ``--scheduler``); either option elsewhere is refused."""
    if args.adaptation or args.write_tuned or args.map_corner:
        return _adaptation(args)
    return _sensitivity(args, prog)


def _adaptation(args) -> int:
    if args.scenario != "paper" or not args.adaptation or args.sensitivity:
        raise ConfigurationError("--adaptation goes with 'paper' (not with "
                                 "--sensitivity); --write-tuned and --map-corner with "
                                 "--adaptation")
    if args.jobs < 1:
        raise ConfigurationError(f"--jobs {args.jobs}: give at least 1 worker")
    from cosim.studies import adaptation
    out = outdir.check_out(Path(args.out) if args.out else outdir.default_root() / "adaptation",
                           ("adaptation.md", "adaptation.json"))
    report = adaptation.run_study(out, jobs=args.jobs, progress=args.progress,
                                  write_tuned=args.write_tuned,
                                  map_corner=args.map_corner)
    print(f"paper --adaptation: wrote {report}")
    return 0


def _sensitivity(args, prog: str) -> int:
    if args.scenario != "paper":
        raise ConfigurationError("--sensitivity and --scheduler go with 'paper'")
    if args.jobs < 1 and not args.scheduler:
        raise ConfigurationError(f"--jobs {args.jobs}: give at least 1 worker")
    if args.system:
        raise ConfigurationError("--system: paper --sensitivity runs the monolithic "
                                 "loop of the model modules and reads no SSP; drop "
                                 "--system")
    from cosim.studies import sensitivity, stopping
    out = outdir.check_out(outdir.out_option(args.out,
                                             outdir.default_root() / "paper_sensitivity"))
    return stopping.run_study(prog, lambda say: "paper --sensitivity: wrote " + str(
        sensitivity.run_sensitivity(out, workers=args.jobs, scheduler=args.scheduler,
                                    progress=args.progress, say=say)))
