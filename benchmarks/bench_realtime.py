"""Real-time pacing with the hardware-in-the-loop bridge (issue 5 target: p99 lateness <= 0.5 ms).

    .venv/bin/python benchmarks/bench_realtime.py [--repeats 3] [--json out/bench/realtime.json]

The default scenario (3 s at 1 ms) at real-time factor 1, its controller replaced by
fmus/UdpBridge.fmu talking over loopback UDP to hil/peer.py (the fuzzy-PD law in another
process), as `cosim/run.py default --controller fmus/UdpBridge.fmu --realtime` runs it; and the
same without the bridge (in-process controller). Lateness = how late each communication point's
exchange starts against its frame (median, p99, max per run); reported as the median over the
repeats, with the overruns and the bridge's missed deadlines.
"""
import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
from cosim import scenarios  # noqa: E402
from fmi_helpers import free_port  # noqa: E402
from cosim.output import metrics  # noqa: E402


def one(controller=None, settings=None):
    master = scenarios.prepare(scenarios.load("default").with_options(
        controller=controller, settings=settings or {}), realtime=1.0)
    result = master.run()
    m = metrics(result)
    misses = (float(result["controller.missed_deadlines"][-1])
              if "controller.missed_deadlines" in result.columns else 0.0)
    return dict(p99=m["lateness_ms"]["p99"], median=m["lateness_ms"]["median"],
                max=m["lateness_ms"]["max"], overruns=m["overruns"], misses=misses,
                failed=m["status"] != "ok")


def summary(runs):
    return {k: statistics.median(r[k] for r in runs) for k in ("median", "p99", "max",
                                                                "overruns", "misses")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=str(ROOT / "out" / "bench" / "realtime.json"))
    args = ap.parse_args()
    port = free_port()
    peer = subprocess.Popen([sys.executable, str(ROOT / "hil" / "peer.py"), "--port", str(port),
                             "--quiet"])
    try:
        bridge = [one(ROOT / "fmus" / "UdpBridge.fmu", {"controller.port": port})
                  for _ in range(args.repeats)]
    finally:
        peer.terminate()
        peer.wait()
    local = [one() for _ in range(args.repeats)]
    res = dict(bridge=summary(bridge), in_process=summary(local), repeats=args.repeats,
               failed_runs=sum(r["failed"] for r in bridge + local))
    for name, s in (("bridge + peer", res["bridge"]), ("in-process controller", res["in_process"])):
        print(f"{name:22s} lateness median {s['median']:.3f} ms, p99 {s['p99']:.3f} ms "
              f"(target <= 0.5), max {s['max']:.3f} ms; overruns {s['overruns']:g} of 3000; "
              f"missed deadlines {s['misses']:g}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
