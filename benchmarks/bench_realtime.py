"""Real-time pacing with the hardware-in-the-loop bridge, at normal and at real-time priority,
optionally under a background load (target: p99 lateness <= 0.5 ms; under
`--load 4` at real-time priority p99 <= 0.1 ms, overruns <= 1 %, missed deadlines <= 3).

    .venv/bin/python benchmarks/bench_realtime.py [--repeats 3] [--load N] [--rt-priority 50]
        [--cpu N] [--peer-cpu N] [--only-cli] [--json out/bench/realtime.json]

The default scenario (3 s at 1 ms) at real-time factor 1, its controller replaced by
fmus/UdpBridge.fmu talking over loopback UDP to hil/peer.py (the fuzzy-PD law in another
process), as `cosim/run.py default --controller fmus/UdpBridge.fmu --realtime` runs it; and the
same without the bridge (in-process controller). Both run twice in one invocation, side by
side: with the master and the peer at normal priority (`--rt-priority off`) and with the
project's real-time scheduling (SCHED_FIFO at `--rt-priority`, memory locked, `--cpu` if
given; cosim/core/rtsched.py). Lateness = how late each communication point's exchange starts
against its frame (median, p99, max per run); reported as the median over the repeats, with the
overruns, the bridge's missed deadlines and how many bridge runs without a missed deadline gave
the in-process (unpaced) trajectory bit for bit.

Then the path users run, `cosim/run.py default --realtime` in a process of its own with its
results file written: without and with `--live` (the live view served, no page open),
alternating, and with the bridge + peer; each run's p99 and overruns are printed with the load
average at its start (`--only-cli`: these runs only).

`--load N` starts N background processes, each working 1 ms and sleeping 4 ms (together about
N/5 of a core), before the first run; each ends by itself after `--load-seconds` or when the
benchmark is gone, and the benchmark ends them on every way out (done, error, Ctrl-C, SIGTERM).
The table printed last is the one in docs/RESULTS.md ("Real time under load").
"""
import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cosim.core import rtsched
from cosim.core.errors import ConfigurationError
from cosim.exo.tracking import metrics
from cosim.studies import scenarios
from cosim.testing import use_test_helpers

ROOT = Path(__file__).resolve().parents[1]
use_test_helpers()                   # tests/fmi_helpers.py
from fmi_helpers import free_port  # noqa: E402

#: one background process: work 1 ms, sleep 4 ms; ends after argv[1] seconds or when its
#: parent (the benchmark) is gone
LOAD = """
import os, sys, time
end, parent = time.monotonic() + float(sys.argv[1]), os.getppid()
while time.monotonic() < end and os.getppid() == parent:
    t = time.perf_counter() + 0.001
    while time.perf_counter() < t:
        pass
    time.sleep(0.004)
"""


def start_load(n, seconds):
    return [subprocess.Popen([sys.executable, "-S", "-c", LOAD, str(seconds)])
            for _ in range(n)]


def stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def plant(result):
    return np.column_stack([result[c] for c in result.columns if c.startswith("plant.")])


def one(scheduling, warn, reference, controller=None, settings=None):
    master = scenarios.prepare(scenarios.load("default").with_options(
        controller=controller, settings=settings or {}), realtime=1.0, scheduling=scheduling,
        on_scheduling_refused=warn)
    result = master.run()
    m = metrics(result)
    misses = (float(result["controller.missed_deadlines"][-1])
              if "controller.missed_deadlines" in result.columns else 0.0)
    identical = (m["status"] == "ok" and misses == 0 and
                 np.array_equal(plant(result), reference))
    return dict(p99=m["lateness_ms"]["p99"], median=m["lateness_ms"]["median"],
                max=m["lateness_ms"]["max"], overruns=m["overruns"], misses=misses,
                failed=m["status"] != "ok", identical=identical,
                scheduling=rtsched.describe(m["scheduling"]))


def cli(rt_priority, live=False, port=None):
    """One paced run the way users run it: ``cosim/run.py default --realtime`` in a process of
    its own, its results file written (and with ``live`` its live view served, no page open);
    the lateness and overruns from its metrics.json, the load average at its start."""
    import tempfile
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, str(ROOT / "cosim" / "run.py"), "default", "--realtime",
               "--rt-priority", rt_priority, "--no-plots", "--out", out]
        if live:
            cmd += ["--live-bind", f"127.0.0.1:{free_port()}"]
        if port is not None:
            cmd += ["--controller", str(ROOT / "fmus" / "UdpBridge.fmu"), "--set",
                    f"controller.port={port}"]
        load = os.getloadavg()[0]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        m = json.loads((Path(out) / "metrics.json").read_text())
        misses = 0.0
        if port is not None:
            from cosim.core.output import read_results
            names, data = read_results(Path(out) / "results.csv",
                                       ["controller.missed_deadlines"])
            misses = float(data[-1, 0]) if len(data) else math.nan
    return dict(p99=m["lateness_ms"]["p99"], median=m["lateness_ms"]["median"],
                max=m["lateness_ms"]["max"], overruns=m["overruns"], misses=misses,
                failed=p.returncode != 0, identical=False, loadavg=load,
                scheduling=rtsched.describe(m["scheduling"]))


def summary(runs):
    s = {k: statistics.median(r[k] for r in runs) for k in ("median", "p99", "max",
                                                              "overruns", "misses")}
    s["identical"] = sum(r["identical"] for r in runs)
    s["without_miss"] = sum(r["misses"] == 0 and not r["failed"] for r in runs)
    s["scheduling"] = runs[0]["scheduling"]
    return s


def start_peer(port, priority, cpu):
    """hil/peer.py at ``priority`` (None: off), once it serves."""
    cmd = [sys.executable, str(ROOT / "hil" / "peer.py"), "--port", str(port),
           "--rt-priority", "off" if priority is None else str(priority)]
    peer = subprocess.Popen(cmd + (["--cpu", cpu] if cpu else []), stdout=subprocess.PIPE,
                            text=True)
    line = peer.stdout.readline()
    if "serving" not in line:
        stop([peer])
        raise RuntimeError(f"hil/peer.py did not start: {line.strip()!r}")
    return peer, line.strip().split(f":{port} (", 1)[1][:-1]      # what it obtained


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--load", type=int, default=0, metavar="N",
                    help="background processes working 1 ms, sleeping 4 ms (default 0)")
    ap.add_argument("--load-seconds", type=float, default=600.0,
                    help="longest life of a background process (default 600)")
    ap.add_argument("--rt-priority", default=str(rtsched.DEFAULT_PRIORITY), metavar="P",
                    help="priority of the real-time runs, master and peer (default 50)")
    ap.add_argument("--cpu", help="CPU set of the master's real-time runs")
    ap.add_argument("--peer-cpu", help="CPU set of the peer's real-time runs")
    ap.add_argument("--json", default=str(ROOT / "out" / "bench" / "realtime.json"))
    ap.add_argument("--only-cli", action="store_true",
                    help="only the runs through cosim/run.py (with and without --live)")
    args = ap.parse_args()
    try:
        prio = rtsched.parse_priority(args.rt_priority)
        if prio is None:
            raise ConfigurationError("--rt-priority off: the benchmark compares "
                                             "normal with real-time priority; give 1..99")
        rt = rtsched.Request(priority=prio, cpus=rtsched.parse_cpus(args.cpu) if args.cpu
                             else None)
        if args.peer_cpu:
            rtsched.parse_cpus(args.peer_cpu, "--peer-cpu")
        if args.repeats < 1 or args.load < 0:
            raise ConfigurationError("--repeats must be >= 1 and --load >= 0")
    except ConfigurationError as err:
        print(f"bench_realtime.py: error: {err}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))    # so that `finally` runs
    warned = set()

    def warn(line):
        if line not in warned:
            warned.add(line)
            print(f"bench_realtime.py: warning: {line}", file=sys.stderr, flush=True)

    reference = plant(scenarios.run("default"))          # unpaced, in-process
    modes = (("normal priority", rtsched.OFF, None, None),
             (f"real-time (SCHED_FIFO {prio})", rt, prio, args.peer_cpu))
    res = dict(repeats=args.repeats, load=args.load, modes={})
    load, peer = [], None
    try:
        load = start_load(args.load, args.load_seconds)
        time.sleep(0.5 if load else 0.0)                  # let the load settle
        res["loadavg_start"] = os.getloadavg()
        for name, sched, peer_prio, peer_cpu in modes if not args.only_cli else ():
            port = free_port()
            peer, peer_sched = start_peer(port, peer_prio, peer_cpu)
            bridge = [one(sched, warn, reference, ROOT / "fmus" / "UdpBridge.fmu",
                          {"controller.port": port}) for _ in range(args.repeats)]
            stop([peer])
            peer = None
            local = [one(sched, warn, reference) for _ in range(args.repeats)]
            res["modes"][name] = dict(bridge=summary(bridge), in_process=summary(local),
                                      peer=peer_sched, runs=dict(bridge=bridge, in_process=local),
                                      failed_runs=sum(r["failed"] for r in bridge + local))
        # the path users run: cosim/run.py default --realtime, its output written, with and
        # without --live, interleaved so that both see the same machine; and with the bridge
        runs = {"run.py": [], "run.py --live": [], "run.py, bridge + peer": []}
        for _ in range(args.repeats):
            runs["run.py"].append(cli(str(prio)))
            runs["run.py --live"].append(cli(str(prio), live=True))
        port = free_port()
        peer, _ = start_peer(port, prio, args.peer_cpu)
        runs["run.py, bridge + peer"] = [cli(str(prio), port=port) for _ in range(args.repeats)]
        stop([peer])
        peer = None
        res["cli"] = {k: dict(summary=summary(v), runs=v) for k, v in runs.items()}
        res["loadavg_end"] = os.getloadavg()
    finally:
        stop(([peer] if peer is not None else []) + load)
    la = res["loadavg_start"]
    print(f"load: {args.load} background process(es) working 1 ms / sleeping 4 ms; "
          f"load average at start {la[0]:.2f}, at end {res['loadavg_end'][0]:.2f}; "
          f"{args.repeats} repeat(s), medians")
    for name, r in res["modes"].items():
        for what, s in (("bridge + peer", r["bridge"]), ("in-process controller",
                                                         r["in_process"])):
            print(f"{name:24s} {what:22s} lateness median {s['median']:.3f} ms, p99 "
                  f"{s['p99']:.3f} ms, max {s['max']:.3f} ms; overruns {s['overruns']:g} of "
                  f"3000; missed deadlines {s['misses']:g}"
                  + (f"; trajectory = in-process in {s['identical']} of {s['without_miss']} "
                     "runs without a miss" if what == "bridge + peer" else ""))
    for name, r in res["cli"].items():
        s = r["summary"]
        print(f"{name:24s} ({s['scheduling']}) lateness median {s['median']:.3f} ms, p99 "
              f"{s['p99']:.3f} ms, max {s['max']:.3f} ms; overruns {s['overruns']:g} of 3000"
              + (f"; missed deadlines {s['misses']:g}" if "bridge" in name else "")
              + "; per run (load average at its start): "
              + ", ".join(f"p99 {x['p99']:.3f} ms / {x['overruns']} overruns ({x['loadavg']:.2f})"
                          for x in r["runs"]))
    print()
    if not res["modes"]:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
        return 0
    print("| background load | scheduling: master; peer | bridge + peer: p99 lateness, "
          "max, overruns / 3000, missed deadlines | bridge runs without a miss = in-process "
          "trajectory | in-process controller: p99, max, overruns |")
    print("|---|---|---|---|---|")
    what = f"{args.load} × (1 ms work, 4 ms sleep)" if args.load else "none of its own"
    for name, r in res["modes"].items():
        b, i = r["bridge"], r["in_process"]
        print(f"| {what}, load avg {la[0]:.2f} | "
              f"{b['scheduling']}; {r['peer']} | {b['p99']:.3f} ms, {b['max']:.2f} ms, {b['overruns']:g}, "
              f"{b['misses']:g} | {b['identical']} of {b['without_miss']} | {i['p99']:.3f} ms, "
              f"{i['max']:.2f} ms, {i['overruns']:g} |")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
