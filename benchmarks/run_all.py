"""Run every benchmark in turn (make bench); each writes its JSON under out/bench/."""
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = ["bench_plant.py", "bench_controller.py", "bench_supervisor.py", "bench_cosim.py",
           "bench_sweep.py", "bench_realtime.py"]


def main() -> int:
    status = 0
    for name in BENCHES:
        if not (HERE / name).exists():
            continue
        print(f"== {name}", flush=True)
        status |= subprocess.call([sys.executable, str(HERE / name)])
    return status


if __name__ == "__main__":
    sys.exit(main())
