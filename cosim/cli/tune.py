"""``tune``: the paper's tuning protocol on the sweep's executors (``python cosim/tune.py``,
``exo-cosim tune``): ``pd`` and ``fuzzy`` over the load x speed map (the study,
:mod:`cosim.studies.tune`, whose docstring is this command's --help), and ``controller``: the
direct force controller's own design on the monolithic loop, regenerating
controller_fmu/tuned_gains.toml or zn_gains.toml (:mod:`cosim.cli.tune_controller`, what
``python tools/tune_controller.py`` runs)."""
from __future__ import annotations

import argparse
import datetime
import json
import os
import shlex
import sys
import time as _time
from dataclasses import replace
from pathlib import Path

from cosim.core import outdir
from cosim.core.errors import ConfigurationError
from cosim.studies import batch, report, tune
from cosim.studies.sweep_plan import system_path
from cosim.studies.sweep_spec import DEFAULT_GAINS, load_gains, load_spec

from .common import (DEFAULT_WORKERS, Parser, check_common, check_out, out_option,
                     run_command, step_warning)

PROG = "tune.py"
#: ``tune controller ...``: the controller's own design (its options are its own)
CONTROLLER = "controller"


def parser() -> argparse.ArgumentParser:
    p = Parser.from_doc(PROG, tune.__doc__)
    p.add_argument("what", choices=("pd", "fuzzy"), help="what to tune")
    p.add_argument("spec", nargs="?", default="tune", help="sweep spec of the map (default tune)")
    p.add_argument("--gains", help="start / base gains file (default: the spec's, "
                                   "controller_fmu/tuned_gains.toml)")
    p.add_argument("--out", help="output folder (default: out/tune/WHAT)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default 2; 0 = in this process)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a Dask scheduler instead")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S")
    p.add_argument("--stop-time", type=float, metavar="S",
                   help="fuzzy: run length of each co-simulation (default: the spec's)")
    p.add_argument("--maxiter", type=int, help="fuzzy: generations after the first")
    p.add_argument("--popsize", type=int, help="fuzzy: population = popsize x gains")
    p.add_argument("--seed", type=int, help="fuzzy: the optimiser's seed")
    p.add_argument("--scales", action=argparse.BooleanOptionalAction, default=None,
                   help="fuzzy: also tune the universes' scale factors")
    p.add_argument("--robust", action=argparse.BooleanOptionalAction, default=None,
                   help="fuzzy: require robust stability of the gain box (default on)")
    p.add_argument("--iterations", type=int, help="pd: Nelder-Mead evaluations per case")
    p.add_argument("--method", choices=("rms", "zn"), help="pd: rms (default) or zn")
    p.add_argument("--write-tuned", action="store_true",
                   help="also write the result into controller_fmu/tuned_gains.toml")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
    return p


def _positive(name, v, minimum=1):
    if v is not None and v < minimum:
        raise tune.TuneError(f"--{name} {v}: give a whole number >= {minimum}")
    return v


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == [CONTROLLER]:
        from . import tune_controller
        return tune_controller.main(argv[1:], prog=f"{PROG} {CONTROLLER}")
    args = parser().parse_args(argv)
    # what reproduces it from anywhere: the folder it ran in, then the installed command
    command = (f"cd {shlex.quote(os.getcwd())} && exo-cosim tune "
               + " ".join(shlex.quote(a) for a in argv))
    return run_command(PROG, lambda: _main(args, command))


def _main(args, command) -> int:
    from cosim.studies.executors import make_executor

    check_common(PROG, args.workers, args.timeout, args.scheduler)
    spec = load_spec(args.spec)
    if args.stop_time is not None:
        spec = replace(spec, experiment=replace(spec.experiment, stop_time=args.stop_time))
    if args.gains:
        spec = replace(spec, gains=Path(args.gains))
    opts = tune.tune_options(spec)
    tune.map_cases(spec)
    spec.experiment.steps()
    for name in ("maxiter", "popsize", "iterations"):
        _positive(name, getattr(args, name), 0 if name == "maxiter" else 1)
    if args.scheduler and args.workers is not None:
        raise ConfigurationError("give --workers (local pool) or --scheduler (Dask), not both")
    workers = DEFAULT_WORKERS if args.workers is None else args.workers
    gains = load_gains(spec.gains)
    gains_sha = report.sha12(spec.gains)          # of what was read (the file may change meanwhile)
    out = check_out(out_option(args.out, outdir.default_root() / "tune" / args.what))
    step_warning(PROG, spec.experiment)
    executor = make_executor(workers, args.scheduler, args.timeout)
    t0 = _time.perf_counter()
    date = datetime.date.today().isoformat()
    try:
        if args.what == "pd":
            method = args.method or opts.get("method", "rms")
            iterations = args.iterations or int(opts.get("iterations", 200))
            results = tune.tune_pd_map(spec, executor, gains, iterations, method, args.progress)
            new = tune.merge_pd(gains, results)
            wall = _time.perf_counter() - t0
            (out / "tune_pd.json").write_text(json.dumps(tune.as_json(dict(
                command=command, method=method, iterations=iterations, results=results,
                wall_time_s=wall)), indent=1) + "\n")
            summary = tune.pd_summary(out, spec, results, command, spec.gains, gains_sha, method,
                                 iterations, wall, executor.describe())
            what = "[[conventional_pd]] of the map's cases"
        else:
            if spec.experiment.stop_time != 3.0 and args.write_tuned:
                raise tune.TuneError("--write-tuned with --stop-time other than 3 s: the "
                                     "tuned file holds gains for the paper's 3 s runs; drop "
                                     "one of them")
            system = batch.System(system_path(spec, out))
            scales = args.scales if args.scales is not None else bool(opts.get("scales", False))
            robust = args.robust if args.robust is not None else bool(opts.get("robust", True))
            rec = tune.tune_fuzzy(spec, system, executor, gains,
                             maxiter=args.maxiter if args.maxiter is not None else
                             int(opts.get("maxiter", 20)),
                             popsize=args.popsize or int(opts.get("popsize", 6)),
                             seed=args.seed if args.seed is not None else int(opts.get("seed", 1)),
                             scales=scales, robust=robust, weights=opts["weights"],
                             bounds=opts["bounds"], progress=args.progress)
            new = rec["gains"]
            rec["command"] = command
            abl = tune.fuzzy_ablation(spec, system, executor, new, args.progress)
            (out / "tune_fuzzy.json").write_text(json.dumps(tune.as_json(
                {k: v for k, v in rec.items() if k != "gains"}), indent=1) + "\n")
            summary = tune.fuzzy_summary(out, spec, rec, command, spec.gains, gains_sha,
                                    executor.describe(), abl)
            what = "[fuzzy_pd] (" + ", ".join(rec["names"]) + ")"
    finally:
        executor.close(abort=sys.exc_info()[0] is not None)
    header = [f"Written by cosim/tune.py {args.what} on {date} (not by hand): {what} by",
              f"    {command}",
              f"the other values from {tune.sw_rel(spec.gains)} (sha256 {gains_sha}).", ""]
    header += report.leading_comments(spec.gains)
    result = tune.write_gains(out / "tuned_gains.toml", new, header)
    written = [result, summary]
    if args.write_tuned:
        target = DEFAULT_GAINS
        written.append(tune.write_gains(target, new, header))
    print(f"{PROG} {args.what}: {_time.perf_counter() - t0:.1f} s; wrote "
          + ", ".join(str(p) for p in written))
    return 0
