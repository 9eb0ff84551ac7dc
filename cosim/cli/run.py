"""Run a scenario, or the paper's protocol, on the co-simulation master.

    python cosim/run.py SCENARIO [--out DIR] [--controller FMU] [--algorithm jacobi|gauss-seidel]
                        [--stop-time S] [--step H] [--set INSTANCE.VARIABLE=VALUE ...]
                        [--realtime [FACTOR]] [--rt-priority P|off] [--rt-policy fifo|rr]
                        [--cpu N] [--no-mlock] [--time-base float|ns] [--time-limit S]
                        [--output-interval S] [--format csv|parquet] [--no-plots]
                        [--record PATTERN[,PATTERN ...]]
                        [--live] [--live-bind HOST:PORT]
    python cosim/run.py --system SSP [--out DIR] [--set ...] [the options of SCENARIO]
    python cosim/run.py paper [--out DIR] [--jobs 2]
    python cosim/run.py paper --sensitivity [--out DIR] [--jobs 2] [--scheduler tcp://HOST:PORT]
    python cosim/run.py faults [--out DIR] [--jobs 2] [--short]
    python cosim/run.py --list

SCENARIO is a name in cosim/studies/scenarios/ (default, jacobi, pd, load10, long, pickup) or a
.toml path; its [[event]] and [[fault]] tables are applied by the master (cosim/README.md 9).
--system SSP alone runs any system's SSP as it is (its FMUs' start values, its
DefaultExperiment's times, 1 ms steps); the summary line tells the exoskeleton's figures for
the exoskeleton system and, for any other, how many outputs were recorded.
Writes DIR/results.csv (or results.parquet), DIR/metrics.json and DIR/plots.png (default
DIR: out/SCENARIO under the current folder, or out/SCENARIO-2, -3, ... when that holds an
earlier run: a run without --out never replaces one; with --out an earlier run there is
replaced, and that is said). DIR is created (and checked) before the first step and locked for the
command (a second command on it is refused, naming the first); metrics.json says "running"
from then on; the rows are streamed to the results file as they are computed (memory does
not grow with the run) and kept on every way the run ends, a full disk included (whole rows,
counted); metrics.json is written atomically, strict JSON, and says how it ended ("ended":
done, failed, time-limit or interrupted).

--live serves a live view of the run at http://127.0.0.1:5006/ (this machine only; --live-bind
HOST:PORT to serve elsewhere, e.g. 0.0.0.0:5006): joint angles, |F_HM| against the
supervisor's F_max, voltages, lateness, overruns, the supervisor's state by name, the end.

--realtime runs the paced stepping loop at real-time priority (SCHED_FIFO 50 unless
--rt-priority/--rt-policy say otherwise), with the process's memory locked (mlockall, unless
--no-mlock) and, with --cpu, on the given CPUs; held only while stepping. Where the process
may not have them, the run goes on at normal priority after one warning line;
metrics.json records what it had ("scheduling").

Exit status: 0 done; 2 refused before the first step (unknown scenario, malformed or non-UTF-8
TOML, unknown variable, the same --set twice, value out of range, missing FMU, step <= 0,
stop before start, a step the time base cannot represent, a real-time factor outside
[0.001, 1000], a time limit outside (0 s, a week], an --output-interval that is not a
multiple of the step or is longer than the run, an unusable, empty or busy --out, an FMU
without a binary that loads, a controller that breaks the contract, a parameter an FMU
refused when initialization ended); 1 an FMU failed during the run, or the run took
longer than --time-limit S of wall-clock time (counted from the start of the command,
initialization and every wait included), the rows computed until then written, or the disk
had no room for the results (the whole rows kept, counted in the line); 130 Ctrl-C
(SIGINT), 143 SIGTERM: stopped between two chunks of steps, the rows kept. Every error is
one line on stderr, without a traceback; a step coarser than 10 ms is warned about.

paper, paper --sensitivity and faults record each run as it ends (DIR/runs.csv or tasks.csv,
DIR/records/) and a rerun with the same --out resumes; Ctrl-C or SIGTERM stops them at once
with the finished runs kept (130, 143); every run failed for one reason: exit 1.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

from cosim.core import outdir, rtsched
from cosim.core.errors import ConfigurationError, CosimError
from cosim.core.ssp import ROOT

from . import run_results
from .common import Parser, step_warning
from .run_results import PROG


def _parser() -> argparse.ArgumentParser:
    p = Parser.from_doc(PROG, __doc__)
    p.add_argument("scenario", nargs="?", help="scenario name or .toml file, 'paper' or "
                   "'faults'")
    from .entry import version
    p.add_argument("-V", "--version", action="version", version=f"%(prog)s {version()}")
    p.add_argument("--out", help="output folder (default: out/SCENARIO under the current "
                                 "folder, a new out/SCENARIO-N if that holds a run)")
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
    p.add_argument("--output-interval", type=float, metavar="S",
                   help="write every row whose time is a multiple of S after the start (S a "
                        "whole multiple of the step; default: every row); metrics.json is "
                        "computed over every row all the same")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="results.csv (default, %%.17g text) or results.parquet (binary, "
                        "float64, zstd; read with pyarrow or pandas)")
    p.add_argument("--no-plots", action="store_true", help="skip plots.png")
    p.add_argument("--record", metavar="PATTERN[,PATTERN ...]",
                   help="write only time and these outputs (names or shell-style patterns, "
                        "e.g. 'plant.*.qM,supervisor.tripped'; list them with 'exo-cosim vars "
                        "--causality output'; default: every output): the others nothing "
                        "reads are not got either (cosim/README.md section 3)")
    p.add_argument("--live", action="store_true",
                   help="serve a live view of the run (a Bokeh page: joint angles, |F_HM| "
                        "against the supervisor's F_max, voltages, lateness, the supervisor's "
                        "state) at http://127.0.0.1:5006/, this machine only; best with "
                        "--realtime")
    p.add_argument("--live-bind", metavar="HOST:PORT",
                   help="serve the live view there instead (implies --live), e.g. "
                        "0.0.0.0:5006 to reach it from other machines")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: on long runs in a terminal, off when CI=true)")
    p.add_argument("--jobs", type=int, default=2, help="paper, faults: worker processes "
                   "(default 2; faults: 0 runs them in this process)")
    for flag, text in (   # the studies' switches
            ("--short", "faults: 1 s runs with the fault at 0.5 s (make run's variant) instead "
                        "of 3 s runs with the fault at 1 s"),
            ("--sensitivity", "paper: the verdict on plants with joint friction and rotor "
                              "inertia, both baselines re-tuned on each "
                              "(cosim/studies/sensitivity.py; ~5 min)"),
            ("--adaptation", "paper: the best adaptive (fuzzy) design against the best fixed "
                             "PD, both robust over 0-10 kg and the load pick-up, tuned by the "
                             "same DE (cosim/studies/adaptation.py; ~15 min on 2 cores)"),
            ("--write-tuned", "paper --adaptation: write the adaptive design into "
                              "controller_fmu/tuned_gains.toml"),
            ("--map-corner", "paper --adaptation: the robustness map's 1/2 Hz runs at 8 and 10 "
                             "kg in both designs' force constraint, at the supervisor's limit")):
        p.add_argument(flag, action="store_true", help=text)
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
    from cosim.exo.system import COMPONENTS, DEFAULT_SSP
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
    overruns persistently (:class:`cosim.core.rtsched.OverrunWatch`)."""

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


def _settings_unique(items) -> dict:
    """``--set`` items as a dict; the same variable twice is refused, naming both."""
    seen = {}
    for item in items:
        name = item.partition("=")[0].strip()
        if name in seen:
            raise ConfigurationError(f"--set {seen[name]} and --set {item} name the same "
                                     f"variable {name}; give it once")
        seen[name] = item
    return _settings(items)


def _seconds(option: str, value, low: float, high: float, what: str) -> None:
    """Refuse a number of seconds (or a factor) outside ``(low, high]``."""
    if value is None:
        return
    if not (math.isfinite(value) and low < value <= high):
        raise ConfigurationError(f"{option} {value!r}: give {what}")


def _validate(args) -> None:
    """The checks that need no file: one pass before any work."""
    from cosim.core.settings import check_realtime, check_time_limit
    check_realtime(args.realtime, "--realtime")      # the master's own checks, named
    check_time_limit(args.time_limit, "--time-limit")
    _seconds("--output-interval", args.output_interval, 0.0, math.inf,
             "seconds > 0, a whole multiple of the step (e.g. 0.01)")
    if args.scenario == "faults" and args.jobs < 0:
        raise ConfigurationError(f"--jobs {args.jobs}: give a whole number of worker "
                                 "processes >= 0 (0: in this process)")
    if args.short and args.scenario != "faults":
        raise ConfigurationError("--short goes with 'faults' (the fault campaign)")
    if args.scenario == "paper":
        if args.jobs < 1:
            raise ConfigurationError(f"--jobs {args.jobs}: give a whole number of worker "
                                     "processes >= 1")
    _settings_unique(args.set)
    _protocol_options(args)
    if args.live_bind is not None:
        from cosim.live.view import parse_bind
        parse_bind(args.live_bind)
    outdir.out_option(args.out, "out/SCENARIO")


#: the options each protocol command reads (argparse ``dest``); it runs its own cases, so any
#: other option given with it would be ignored: refused instead
PROTOCOL_OPTIONS = {
    "paper": {"scenario", "out", "system", "jobs", "progress", "sensitivity", "scheduler",
              "adaptation", "write_tuned", "map_corner", "list"},
    "faults": {"scenario", "out", "system", "jobs", "progress", "short", "list"},
}


def _protocol_options(args) -> None:
    used = PROTOCOL_OPTIONS.get(args.scenario)
    if used is None:
        return
    defaults = _parser().parse_args([])
    given = [k for k, v in vars(args).items()
             if k not in used and v != getattr(defaults, k, None)]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        what = ("the paper's protocol sets its own cases, controllers and settings"
                if args.scenario == "paper" else
                "the fault campaign sets its own cases, faults and settings")
        raise ConfigurationError(
            f"{flags}: not an option of '{args.scenario}' ({what}); it takes "
            + ", ".join("--" + k.replace("_", "-") for k in sorted(used - {"scenario", "list"}))
            + "; drop the rest or run a scenario instead")


class _Signals:
    """SIGINT and SIGTERM set a flag that the master reads between chunks of steps (an
    exception raised inside an FMU's Python code would be its fmi2Fatal)."""

    def __init__(self):
        self.caught = None
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.caught = signal.Signals(signum).name

    def __call__(self):
        return self.caught

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def main(argv=None) -> int:
    t_start = time.perf_counter()          # --time-limit counts the whole run from here
    args = _parser().parse_args(argv)
    with outdir.session():                 # the output folder's lock, released on every path
        return _main(args, t_start)


def _main(args, t_start) -> int:
    try:
        _validate(args)
        scheduling = _scheduling(args)
        from cosim.studies import scenarios
        if args.list:
            for name in scenarios.names():
                print(f"{name:10s} {scenarios.load(name).description}")
            print(f"{'paper':10s} the paper's protocol: Tables 4, 5, 7, 8 and Figs. 7-12")
            print(f"{'faults':10s} the fault campaign: single faults with and without the "
                  "safety supervisor")
            return 0
        if not args.scenario and not args.system:
            raise ConfigurationError("give a scenario (e.g. default) or 'paper', or a system "
                                     "(--system SSP); --list shows them")
        if (args.adaptation or args.write_tuned or args.map_corner or args.sensitivity or
                args.scheduler):
            from . import paper
            return paper.variant(args, PROG)
        if args.scenario == "faults":
            from . import faults
            return faults.campaign(args, PROG)
        if args.scenario == "paper":
            from . import paper
            return paper.protocol(args, PROG)
        base = (scenarios.load(args.scenario) if args.scenario else
                scenarios.of_system(args.system))
        scenario = base.with_options(
            stop_time=args.stop_time, step=args.step, algorithm=args.algorithm,
            start_time=args.start_time, controller=args.controller, system=args.system,
            settings=_settings_unique(args.set), time_base=args.time_base, record=args.record)
        exp = scenario.experiment
        exp.steps()
        every = 1
        if args.output_interval is not None:
            every = round(args.output_interval / exp.step)
            if every < 1 or abs(every * exp.step - args.output_interval) > \
                    1e-9 * args.output_interval:
                raise ConfigurationError(f"--output-interval {args.output_interval!r} s is not "
                                         f"a whole multiple of the step {exp.step!r} s; give "
                                         f"e.g. {exp.step * max(1, every):g}")
            if every > exp.steps():            # only the row at the start would be written
                length = exp.stop_time - exp.start_time
                raise ConfigurationError(f"--output-interval {args.output_interval!r} s is "
                                         f"longer than the run ({length:g} s, {exp.start_time:g} "
                                         f"to {exp.stop_time:g} s): only its first row would "
                                         f"be written; give at most {length:g} s")
        results_name = f"results.{args.format}"
        out, note = _single_run_folder(args.out, scenario.name)
        out = outdir.check_out(out,
                        (results_name, "metrics.json", "plots.png"))
        if note:                # said once the folder is ours (checked and locked)
            print(f"{PROG}: note: {note}", file=sys.stderr)
        overruns = _OverrunWarnings()
        with _Signals() as signals:
            master = scenarios.prepare(scenario,
                                       progress=False if args.realtime else args.progress,
                                       realtime=args.realtime, on_overrun=overruns,
                                       time_limit=args.time_limit,
                                       time_limit_since=t_start, should_stop=signals,
                                       scheduling=scheduling, on_scheduling_refused=_warn,
                                       reads=_live_reads(args))
            from cosim.exo.system import is_exo_system
            if is_exo_system(master.columns):        # the design's step is our system's
                step_warning(PROG, exp)
            stale = _stale(scenario.system)
            live = _live(master, scenario, args)
            try:
                return _run(master, scenario, args, out / results_name, every, stale, signals,
                            live)
            finally:
                if live is not None:
                    live.close()
    except CosimError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return err.exit_status
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted before the first step; nothing written", file=sys.stderr)
        return 130


#: rows of a real-time run handed to the results writer at once (its process writes them)
REALTIME_SINK_ROWS = 50
#: what the command line reads of the results writer (in its process) after close()
WRITER_ATTRIBUTES = ("stats", "rows_written", "last_time", "failure", "footer_error",
                     "written_until", "format", "GROUP_ROWS")


def _live_reads(args):
    """The columns the live view shows (got whatever --record says), or none."""
    if not (args.live or args.live_bind):
        return ()
    from cosim.live.feed import SIGNALS
    return tuple(c for _, c in SIGNALS if c)


def _live(master, scenario, args):
    """The live view (``--live``, ``--live-bind``), serving before the first step, or None."""
    if not (args.live or args.live_bind):
        return None
    from cosim.live.view import DEFAULT_BIND, LiveView, parse_bind
    host, port = parse_bind(args.live_bind) if args.live_bind else DEFAULT_BIND
    live = LiveView(master, host, port, title(scenario, args))
    print(f"{PROG}: live view at {live.url}", file=sys.stderr, flush=True)
    return live


def _run(master, scenario, args, results_path: Path, every: int, stale: str, signals,
         live=None) -> int:
    from cosim.core.errors import Interrupted, TimeLimitExceeded
    from cosim.core.master import RunResult
    from cosim.core.output import ResultWriter, metrics
    from cosim.core.writer_process import WriterProcess
    import numpy as np
    out = results_path.parent
    name = "metrics.json"
    try:       # the earlier run's metrics.json and plots.png go before the first step
        outdir.mark_running(out, results_path)
        from cosim.core.output import write_units
        from cosim.core.variables import column_units
        name = "results.units.json"
        write_units(column_units(master.system, master.recorded), out)
        name = results_path.name
        if args.realtime:          # rows handed over every 50 ms, not 500 (the live view's rate)
            master.SINK_ROWS = REALTIME_SINK_ROWS
        from cosim.exo import story
        writer = WriterProcess(lambda: ResultWriter(results_path, master.columns, args.format,
                                                    every, story.observers(master.columns),
                                                    master.recorded),
                               master.SINK_ROWS, len(master.columns),
                               attributes=WRITER_ATTRIBUTES)
    except OSError as err:
        (out / "metrics.json").unlink(missing_ok=True)
        raise ConfigurationError(f"--out {out}: cannot write {name} ({err.strerror}); free "
                                 "space or give another folder") from None

    def no_rows(failure):
        return RunResult(columns=list(master.columns), data=np.zeros((0, len(master.columns))),
                         experiment=master.experiment, parameters=master.parameters,
                         failure=failure, sources=dict(master.system.sources))

    refused = None
    try:
        try:
            result = master.run(sink=writer if live is None else live.tee(writer))
            writer.drain()                     # the rows still with the writer process
        except (TimeLimitExceeded, Interrupted) as err:   # during initialization: no row
            result = no_rows(err)
        except CosimError as err:              # refused at initialization (exit 2)
            refused = err
            result = no_rows(err)
        except OSError:                        # the results file could not be written
            if writer.failure is None:
                raise
            result = no_rows(None)
            result.steps = max(writer.stats.count - 1, 0)
    finally:
        try:
            writer.close()
        except OSError:                        # a full disk that the close found: said below
            if writer.failure is None:
                raise
    m = metrics(result, writer.stats)
    m["results_file"] = str(results_path)
    m["rows_written"] = writer.rows_written
    m["output_interval_s"] = every * master.experiment.step
    if refused is not None:
        m["ended"] = "failed"
    if live is not None:
        live.end(m)
    if writer.failure is not None:             # a full disk: the whole rows are kept
        return run_results.disk_full(writer, results_path, m)
    written = run_results.write_summary(m, out / "metrics.json")
    if written is not None:
        return written
    files = {"results": results_path, "metrics": out / "metrics.json"}
    if refused is not None:
        raise refused
    from cosim.exo.plots import COLUMNS as drawn, plot_results_file
    drawable = not args.no_plots and writer.rows_written > 1 and "rms_position_error" in m \
        and signals.caught is None
    if drawable and not set(drawn) <= set(master.recorded):
        drawable = False
        print(f"{PROG}: note: no plots.png: it draws human.*.qH, plant.*.qM and plant.*.THM, "
              "which --record leaves out", file=sys.stderr)
    if drawable:
        try:
            files["plots"] = plot_results_file(results_path, out / "plots.png",
                                               master.experiment, master.parameters,
                                               title(scenario, args), story.plot_marks(m))
        except OSError as err:
            (out / "plots.png").unlink(missing_ok=True)
            print(f"{PROG}: error: writing {out / 'plots.png'} failed "
                  f"({err.strerror or err}); {results_path} and metrics.json are complete; "
                  "free space, or give --no-plots", file=sys.stderr)
            return 1
    return run_results.report(master, result, writer, m, scenario, args, files, every, stale)


def _single_run_folder(option, name: str):
    """``(folder, note)`` of one run: ``--out``, where an earlier run is replaced (the note
    says so), or ``out/NAME`` under the current folder, or the next free ``out/NAME-2``, ...
    when that holds an earlier run (said): without ``--out`` nothing is ever replaced."""
    if option is None:
        wanted = outdir.default_root() / name
        out = outdir.fresh(wanted)
        return out, (None if out == wanted else
                     f"{wanted} holds an earlier run; writing to {out} (give --out to choose "
                     "the folder)")
    out = outdir.out_option(option, outdir.default_root() / name)
    return out, (f"replacing the earlier run in {out}" if outdir.holds_run(out) else None)


def title(scenario, args) -> str:
    """The run as its plots and live view name it: the scenario's own description, or what
    the command line changed of it (a swapped controller or system, the --set settings)."""
    changes = []
    if args.controller:
        changes.append(f"controller {Path(args.controller).name}")
    if args.system:
        changes.append(f"system {Path(args.system).name}")
    changes += list(args.set)
    if changes:
        return f"{scenario.name} with {', '.join(changes)}"
    return f"{scenario.name}: {scenario.description}"
