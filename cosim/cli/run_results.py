"""What ``run`` says and writes after the last step: metrics.json, the one line of a full
disk, and the closing lines (the summary, or why the run ended early and what it kept).

:mod:`cosim.cli.run` runs the master and the results writer; this module only reads what
they left (the run's result, the writer's counts, the metrics) and prints.
"""
from __future__ import annotations

import sys
from pathlib import Path

from cosim.core import rtsched

PROG = "run.py"


def write_summary(m: dict, path: Path):
    """Write metrics.json; on a full disk (where even the running marker's space is not
    enough), remove the marker, say so in one line and return the exit status 1."""
    from cosim.core.output import write_metrics
    try:
        write_metrics(m, path)
    except OSError as err:
        path.unlink(missing_ok=True)
        print(f"{PROG}: error: {path} could not be written ({err.strerror or err}); "
              f"{m['results_file']} holds the run's {m['rows_written']} rows; free space or "
              "give another --out", file=sys.stderr)
        return 1
    return None


def disk_full(writer, results_path: Path, m: dict) -> int:
    """The one line of a results file that filled the disk: the whole rows it keeps."""
    from cosim.core.errors import OutputWriteError
    from cosim.core.output import write_metrics
    err, n = writer.failure, writer.rows_written
    rows = f"{n} {'row' if n == 1 else 'rows'}"
    if n:
        rows += f" (t = {m['start_time']:g} to {writer.written_until:.6g} s)"
    if writer.footer_error is not None:
        kept = (f"its footer did not fit either ({writer.footer_error.strerror}): no row is "
                "readable")
    elif writer.format == "parquet":
        kept = f"it holds {rows}, in whole row groups of {writer.GROUP_ROWS} rows"
    else:
        kept = f"it holds {rows}, the last one whole"
    text = f"writing {results_path} failed ({err.strerror or err}); {kept}"
    failure = OutputWriteError(text)
    m.update(status="failed", ended="failed",
             failure=dict(instance=None, function=None, status=None, time=None,
                          message=err.strerror or str(err), text=text))
    try:
        write_metrics(m, results_path.parent / "metrics.json")
        said = "metrics.json says so"
    except OSError as merr:
        (results_path.parent / "metrics.json").unlink(missing_ok=True)
        said = f"metrics.json could not be written either ({merr.strerror or merr})"
    print(f"{PROG}: error: {failure}; {said}; free space or give another --out",
          file=sys.stderr)
    return failure.exit_status


def report(master, result, writer, m: dict, scenario, args, files: dict, every: int,
           stale: str) -> int:
    """The closing lines of a run whose metrics.json is written, and its exit status: how it
    was interrupted or failed (and what it kept), or the one-line summary (stdout)."""
    from cosim.exo import story
    results_path = files["results"]
    n_rows = writer.stats.count
    plural = "row" if n_rows == 1 else "rows"
    where = (f"{n_rows} {plural}" if every == 1 else
             f"{n_rows} {plural} computed ({writer.rows_written} written, every {every}th)")
    if m["ended"] == "interrupted":
        f = result.failure
        at = (f"at t = {writer.last_time:.6g} s" if n_rows else "before the first step")
        verb = "interrupted" if f.signal == "SIGINT" else f"terminated ({f.signal})"
        print(f"{PROG}: {verb} {at}; {where} {'written to' if every == 1 else 'in'} "
              f"{results_path}", file=sys.stderr)
        return f.exit_status
    if result.failure is not None and n_rows == 0:
        print(f"{PROG}: error: {result.failure}; no row was computed ({results_path} holds "
              "no row)", file=sys.stderr)
        return result.failure.exit_status
    if result.failure is not None:
        are = "is" if n_rows == 1 and every == 1 else "are"
        print(f"{PROG}: error: {result.failure}; the {where} computed before it {are} in "
              f"{results_path}" if every == 1 else
              f"{PROG}: error: {result.failure}; {where} before it, in {results_path}",
              file=sys.stderr)
        return result.failure.exit_status
    if args.realtime:
        late = m["lateness_ms"]
        print(f"{PROG}: real time x{args.realtime:g} ({rtsched.describe(m['scheduling'])}): "
              f"lateness median {late['median']:.3f} ms, "
              f"p99 {late['p99']:.3f} ms, max {late['max']:.3f} ms; {m['overruns']} of "
              f"{m['steps']} steps overran their frame", file=sys.stderr)
    if stale:
        print(f"{PROG}: warning: {scenario.system.name} is older than {stale}; rebuild it "
              "with 'python -m cosim.exo.system build'", file=sys.stderr)
    listed = ", ".join(str(p) for p in files.values())
    parts = [f"{m['steps']} steps ({scenario.experiment.algorithm}) in {m['wall_time_s']:.3f} s, "
             f"{m['real_time_factor']:.1f}x real time"]
    from cosim.exo.system import is_exo_system
    if not is_exo_system(master.columns):     # any other system: what was recorded
        n_out, n_inst = len(master.columns) - 1, len(master.system.components)
        parts.append(f"{n_out} output{'s' if n_out != 1 else ''} of {n_inst} "
                     f"instance{'s' if n_inst != 1 else ''} recorded, {where}")
    parts += story.summary_parts(m)
    print(f"{scenario.name}: {'; '.join(parts)}; wrote {listed}")
    return 0


