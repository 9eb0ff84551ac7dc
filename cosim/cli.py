"""Run a scenario, or the paper's protocol, on the co-simulation master.

    python cosim/run.py SCENARIO [--out DIR] [--controller FMU] [--algorithm jacobi|gauss-seidel]
                        [--stop-time S] [--step H] [--set INSTANCE.VARIABLE=VALUE ...]
                        [--realtime [FACTOR]] [--rt-priority P|off] [--rt-policy fifo|rr]
                        [--cpu N] [--no-mlock] [--time-base float|ns] [--time-limit S]
    python cosim/run.py paper [--out DIR] [--jobs 2]
    python cosim/run.py paper --sensitivity [--out DIR] [--jobs 2] [--scheduler tcp://HOST:PORT]
    python cosim/run.py --list

SCENARIO is a name in cosim/scenarios/ (default, jacobi, pd, load10, long) or a .toml path.
Writes DIR/results.csv, DIR/metrics.json and DIR/plots.png (default DIR: out/SCENARIO).

--realtime runs the paced stepping loop at real-time priority (SCHED_FIFO 50 unless
--rt-priority/--rt-policy say otherwise), with the process's memory locked (mlockall, unless
--no-mlock) and, with --cpu, on the given CPUs; held only while stepping. Where the process
may not have them, the run goes on at normal priority after one warning line;
metrics.json records what it had ("scheduling").

Exit status: 0 done; 2 refused before the first step (unknown scenario, malformed TOML,
unknown variable, value out of range, missing FMU, step <= 0, stop before start, a controller
that breaks the contract, a parameter an FMU refused when initialization ended); 1 an FMU failed during the run (the rows computed
until then are written), or the run took longer than --time-limit S of wall-clock time
(stopped between two chunks of 500 steps, the rows kept). Every error is one line on stderr,
without a traceback.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim import rtsched
from cosim.errors import ConfigurationError, CosimError
from cosim.ssp import ROOT

PROG = "run.py"


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit status 2 (argparse prints usage too)
        print(f"{PROG}: error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description=__doc__.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("scenario", nargs="?", help="scenario name or .toml file, or 'paper'")
    p.add_argument("--out", help="output folder (default: out/SCENARIO)")
    p.add_argument("--controller", help="controller FMU replacing the system's")
    p.add_argument("--system", help="SSP archive (default: the scenario's, fmus/ExoSystem.ssp)")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"),
                   help="order of the exchange (default: the scenario's, gauss-seidel)")
    p.add_argument("--time-base", choices=("float", "ns"),
                   help="communication points as t0 + k*h (float, default) or in whole "
                        "nanoseconds as libcosim counts them (ns)")
    p.add_argument("--start-time", type=float, metavar="S")
    p.add_argument("--stop-time", type=float, metavar="S")
    p.add_argument("--step", type=float, metavar="H", help="communicationStepSize [s]")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE",
                   help="set a parameter (repeatable), e.g. --set plant.m_load=5")
    p.add_argument("--realtime", nargs="?", type=float, const=1.0, default=None,
                   metavar="FACTOR", help="pace the steps to wall-clock time (FACTOR 1: one "
                   "communication step per step of wall time; 2: twice as fast); metrics.json "
                   "then holds lateness_ms and overruns")
    p.add_argument("--rt-priority", metavar="P|off",
                   help="real-time: SCHED_FIFO/RR priority 1..99 of the stepping loop "
                        f"(default {rtsched.DEFAULT_PRIORITY}), or off (normal scheduling)")
    p.add_argument("--rt-policy", choices=tuple(rtsched.POLICIES),
                   help="real-time: the policy of that priority (default fifo)")
    p.add_argument("--cpu", metavar="N", help="real-time: run the stepping loop on CPU N "
                   "(a list 0,1 or range 0-1 too; ideally a core isolated with isolcpus=)")
    p.add_argument("--no-mlock", action="store_true",
                   help="real-time: do not lock the process's memory (mlockall)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="stop the run after S seconds of wall-clock time (rows kept, exit 1)")
    p.add_argument("--no-plots", action="store_true", help="skip plots.png")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: on long runs in a terminal, off when CI=true)")
    p.add_argument("--jobs", type=int, default=2, help="paper: worker processes (default 2)")
    p.add_argument("--sensitivity", action="store_true",
                   help="paper: the verdict on plants with joint friction and rotor inertia, "
                        "both baselines re-tuned on each (cosim/sensitivity.py; ~5 min)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="paper --sensitivity: run the tasks on this Dask scheduler")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    return p


def _settings(items) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ConfigurationError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE, e.g. "
                                     "--set plant.m_load=5")
        out[name.strip()] = value.strip()
    return out


def _stale(system: Path) -> str:
    """The FMU of fmus/ newer than the default SSP built from it, if any."""
    from cosim.ssp import COMPONENTS, DEFAULT_SSP
    if Path(system).resolve() != DEFAULT_SSP.resolve() or not DEFAULT_SSP.exists():
        return ""
    built = DEFAULT_SSP.stat().st_mtime
    newer = [n for n in COMPONENTS.values()
             if (ROOT / "fmus" / n).exists() and (ROOT / "fmus" / n).stat().st_mtime > built]
    return ", ".join(f"fmus/{n}" for n in newer)


def _scheduling(args) -> rtsched.Request:
    """The real-time request of ``--rt-priority``, ``--rt-policy``, ``--cpu``, ``--no-mlock``."""
    given = [o for o, v in (("--rt-priority", args.rt_priority), ("--rt-policy", args.rt_policy),
                            ("--cpu", args.cpu), ("--no-mlock", args.no_mlock)) if v]
    if not args.realtime:
        if given:
            raise ConfigurationError(f"{', '.join(given)}: only for a real-time run; add "
                                     "--realtime")
        return rtsched.OFF
    priority = (rtsched.DEFAULT_PRIORITY if args.rt_priority is None else
                rtsched.parse_priority(args.rt_priority))
    return rtsched.Request(priority=priority, policy=args.rt_policy or "fifo",
                           cpus=rtsched.parse_cpus(args.cpu) if args.cpu else None,
                           lock_memory=not args.no_mlock)


def _warn(line):
    print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True)


class _OverrunWarnings:
    """A warning line on stderr for the first overruns of a real-time run (then silence:
    printing costs frame time; metrics.json counts them all), and one more line if the run
    overruns persistently (:class:`cosim.rtsched.OverrunWatch`)."""

    LINES = 5

    def __init__(self):
        self.count = 0
        self.persistent = rtsched.OverrunWatch(_warn)

    def __call__(self, k, t, over_s, frame_s):
        self.persistent(k, t, over_s, frame_s)
        self.count += 1
        if self.count <= self.LINES:
            more = "; further overruns are only counted" if self.count == self.LINES else ""
            print(f"{PROG}: warning: step {k} (t = {t:.6g} s) overran its {frame_s * 1e3:g} ms "
                  f"frame by {over_s * 1e3:.3f} ms{more}", file=sys.stderr)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        scheduling = _scheduling(args)
        from cosim import scenarios
        if args.list:
            for name in scenarios.names():
                print(f"{name:10s} {scenarios.load(name).description}")
            print(f"{'paper':10s} the paper's protocol: Tables 4, 5, 7, 8 and Figs. 7-12")
            return 0
        if not args.scenario:
            raise ConfigurationError("give a scenario (e.g. default) or 'paper'; "
                                     "--list shows them")
        if args.sensitivity or args.scheduler:
            if args.scenario != "paper":
                raise ConfigurationError("--sensitivity and --scheduler go with 'paper'")
            if args.jobs < 1 and not args.scheduler:
                raise ConfigurationError(f"--jobs {args.jobs}: give at least 1 worker")
            from cosim import sensitivity
            out = Path(args.out) if args.out else ROOT / "out" / "paper_sensitivity"
            report = sensitivity.run_sensitivity(out, workers=args.jobs,
                                                 scheduler=args.scheduler)
            print(f"paper --sensitivity: wrote {report}")
            return 0
        if args.scenario == "paper":
            from cosim import paper
            out = Path(args.out) if args.out else ROOT / "out" / "paper"
            report = paper.run_protocol(out, jobs=args.jobs, progress=args.progress,
                                        ssp=Path(args.system) if args.system else
                                        paper.DEFAULT_SSP)
            print(f"paper: wrote {report}")
            return 0
        scenario = scenarios.load(args.scenario).with_options(
            stop_time=args.stop_time, step=args.step, algorithm=args.algorithm,
            start_time=args.start_time, controller=args.controller, system=args.system,
            settings=_settings(args.set), time_base=args.time_base)
        overruns = _OverrunWarnings()
        master = scenarios.prepare(scenario, progress=False if args.realtime else args.progress,
                                   realtime=args.realtime, on_overrun=overruns,
                                   time_limit=args.time_limit, scheduling=scheduling,
                                   on_scheduling_refused=_warn)
        stale = _stale(scenario.system)
        result = master.run()
        from cosim.output import write_all
        out = Path(args.out) if args.out else ROOT / "out" / scenario.name
        written = write_all(result, out, plot=not args.no_plots,
                            title=f"{scenario.name}: {scenario.description}")
    except CosimError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return err.exit_status
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    m = written["metrics"]
    files = ", ".join(str(p) for p in written["files"].values())
    if result.failure is not None:
        print(f"{PROG}: error: {result.failure}; the {len(result.data)} rows computed before "
              f"it are in {written['files']['results']}", file=sys.stderr)
        return result.failure.exit_status
    if args.realtime:
        late = m["lateness_ms"]
        print(f"{PROG}: real time x{args.realtime:g} ({rtsched.describe(m['scheduling'])}): "
              f"lateness median {late['median']:.3f} ms, "
              f"p99 {late['p99']:.3f} ms, max {late['max']:.3f} ms; {m['overruns']} of "
              f"{m['steps']} steps overran their frame", file=sys.stderr)
    if stale:
        print(f"{PROG}: warning: {scenario.system.name} is older than {stale}; rebuild it "
              "with 'python -m cosim.ssp build'", file=sys.stderr)
    pos, trq = m.get("rms_position_error", {}), m.get("rms_interaction_torque", {})
    print(f"{scenario.name}: {m['steps']} steps ({scenario.experiment.algorithm}) in "
          f"{m['wall_time_s']:.3f} s, {m['real_time_factor']:.1f}x real time; RMS q_H - q_M "
          f"shoulder {pos.get('shoulder', float('nan')):.4g} rad, elbow "
          f"{pos.get('elbow', float('nan')):.4g} rad; RMS T_HM shoulder "
          f"{trq.get('shoulder', float('nan')):.4g} N.m, elbow "
          f"{trq.get('elbow', float('nan')):.4g} N.m; wrote {files}")
    return 0


