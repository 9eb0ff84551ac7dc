"""``sweep``: robustness maps over a grid of parameters (``python cosim/sweep.py``, ``exo-cosim
sweep``); the options, the spec they make and the one line of the command. The sweep itself
(spec, plan, runs, report) is :mod:`cosim.studies.sweep`, whose docstring is this command's
--help."""
from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
from dataclasses import replace
from pathlib import Path
from typing import Dict

from cosim.core import outdir
from cosim.studies import sweep
from cosim.studies.errors import SweepError
from cosim.studies.sweep_spec import (SweepSpec, controllers_option, load_spec,
                                      parse_grid_option, parse_set_option)

from .common import (DEFAULT_WORKERS, Parser, check_common, check_out, out_option,
                     run_command, step_warning)

PROG = "sweep.py"


def parser() -> argparse.ArgumentParser:
    p = Parser.from_doc(PROG, sweep.__doc__)
    p.add_argument("spec", nargs="?", help="sweep spec: a name of cosim/studies/sweeps/ or a .toml file")
    p.add_argument("--grid", action="append", default=[], metavar="INSTANCE.VARIABLE=V1,V2,...",
                   help="sweep a parameter over these values (repeatable; replaces the spec's "
                        "list for that parameter)")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE",
                   help="set a parameter in every run (repeatable)")
    p.add_argument("--controllers", help="pd,fuzzy (default: the spec's, both)")
    p.add_argument("--ablation", action=argparse.BooleanOptionalAction, default=None,
                   help="beside every fuzzy run its scheduler frozen at the initial and at the "
                        "run-mean gains (default: the spec's ablation; robustness: on)")
    p.add_argument("--stop-time", type=float, metavar="S")
    p.add_argument("--step", type=float, metavar="H", help="communicationStepSize [s]")
    p.add_argument("--gains", help="tuned-gains file (default: the spec's, "
                                   "controller_fmu/tuned_gains.toml)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: 2, both cores; 0 = in this process)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of the local pool")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the Dask scheduler and its workers (default 10)")
    p.add_argument("--run-timeout", type=float, default=sweep.DEFAULT_RUN_TIMEOUT, metavar="S",
                   help="wall-clock seconds a run may take (default %(default)g; 0: no limit): "
                        "a slow run stops between chunks of steps, a run stuck inside an FMU "
                        "call has its worker stopped; either is recorded as failed")
    p.add_argument("--retry-failed", action="store_true",
                   help="redo the runs runs.csv records as failed")
    p.add_argument("--no-plots", action="store_true", help="skip the heatmaps")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: in a terminal, never with CI=true)")
    p.add_argument("--out", help="output folder (default: out/sweeps/SPEC)")
    return p


def spec_from_args(args) -> SweepSpec:
    """The spec of the command line: SPEC (or robustness) with the options applied."""
    if args.spec:
        spec = load_spec(args.spec)
    elif args.grid:
        spec = SweepSpec(name="grid", description="sweep of the command line",
                         fixed={"human.amplitude": math.pi / 3})
    else:
        spec = load_spec("robustness")
    grid = dict(spec.grid)
    given: Dict[str, str] = {}              # variable -> the option that named it first
    for item in args.grid:
        name, values = parse_grid_option(item)
        if spec.sample:
            raise SweepError(f"--grid {name}: the spec {spec.name} samples at random; --grid "
                             "applies to a grid spec")
        if name in given:
            raise SweepError(f"{given[name]} and --grid {item} name the same variable {name}; "
                             "give it once")
        given[name] = f"--grid {item}"
        grid[name] = values
    fixed = dict(spec.fixed)
    for name in [n for n in fixed if n in given]:
        del fixed[name]                     # swept on the command line: the spec's value goes
    for item in args.set:
        name, value = parse_set_option(item)
        if name in given:
            raise SweepError(f"{given[name]} and --set {item} name the same variable {name}; "
                             "give it once")
        given[name] = f"--set {item}"
        fixed[name] = value
    swept = set(grid) | set(spec.sample["ranges"] if spec.sample else ())
    both = swept & set(fixed)
    if both:
        names = ", ".join(sorted(both))
        how = " and ".join(given[n] for n in sorted(both) if n in given)
        raise SweepError(f"{names} is both swept (the spec {spec.name}) and set ({how}); give "
                         "it once" if how else
                         f"{names} is both swept and fixed in the spec {spec.name}; give it "
                         "once")
    exp = spec.experiment
    if args.stop_time is not None:
        exp = replace(exp, stop_time=args.stop_time)
    if args.step is not None:
        exp = replace(exp, step=args.step)
    ctrls = (controllers_option("--controllers", args.controllers) if args.controllers
             else spec.controllers)
    gains = Path(args.gains) if args.gains else spec.gains
    abl = spec.ablation if args.ablation is None else args.ablation
    return replace(spec, grid=grid, fixed=fixed, experiment=exp, controllers=ctrls, gains=gains,
                   ablation=abl)


def _run_timeout(value: float) -> float | None:
    from cosim.core.settings import MAX_TIME_LIMIT
    if not (math.isfinite(value) and 0 <= value <= MAX_TIME_LIMIT):
        raise SweepError(f"--run-timeout {value!r}: give seconds >= 0 (0: no limit) and at "
                         f"most a week ({MAX_TIME_LIMIT:g})")
    return None if value == 0 else float(value)



def _warn(line: str) -> None:
    print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    argv = sys.argv[1:] if argv is None else list(argv)
    # what reproduces it from anywhere: the folder it ran in, then the installed command
    command = (f"cd {shlex.quote(os.getcwd())} && exo-cosim sweep "
               + " ".join(shlex.quote(a) for a in argv))

    def body() -> int:
        check_common(PROG, args.workers, args.timeout, args.scheduler)
        run_timeout = _run_timeout(args.run_timeout)
        spec = spec_from_args(args)
        spec.experiment.steps()
        workers = DEFAULT_WORKERS if args.workers is None else args.workers
        out = check_out(out_option(args.out, outdir.default_root() / "sweeps" / spec.name))
        step_warning(PROG, spec.experiment)
        report = sweep.run_sweep(spec, out, workers=workers, scheduler=args.scheduler,
                                 progress=args.progress, plots=not args.no_plots,
                                 retry_failed=args.retry_failed, command=command,
                                 timeout=args.timeout, run_timeout=run_timeout, warn=_warn)
        ok = len(report.rows) - report.failed
        restart = (f"; the worker pool was restarted {report.restarts} time(s)"
                   if report.restarts else "")
        print(f"{spec.name}: {len(report.runs)} runs ({report.skipped} already in runs.csv, "
              f"{report.ran} run now on {report.executor}, {report.wall_time_s:.1f} s): {ok} "
              f"ok, {report.failed} failed{restart}; wrote "
              + ", ".join(str(p) for p in report.files.values()))
        return 0

    return run_command(PROG, body, "interrupted; rerun the same command to resume")
