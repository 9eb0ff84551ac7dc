"""Run every benchmark in turn (make bench); each writes its JSON under out/bench/.

    .venv/bin/python benchmarks/run_all.py        (each benchmark's own options: its --help)
"""
import argparse
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = ["bench_plant.py", "bench_controller.py", "bench_supervisor.py", "bench_cosim.py",
           "bench_sweep.py", "bench_realtime.py", "bench_libcosim.py"]


def main(argv=None) -> int:
    argparse.ArgumentParser(prog="run_all.py", description=__doc__.splitlines()[0]).parse_args(argv)
    status = 0
    for name in BENCHES:
        if not (HERE / name).exists():
            continue
        print(f"== {name}", flush=True)
        status |= subprocess.call([sys.executable, str(HERE / name)])
    return status


if __name__ == "__main__":
    sys.exit(main())
