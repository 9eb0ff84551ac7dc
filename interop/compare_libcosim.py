"""Run one system in libcosim and in our master (Jacobi order) and print how far apart they are.

    .venv/bin/python interop/compare_libcosim.py [--ssp fmus/ExoSystem.ssp] [--scenario default]
                                                 [--stop-time S] [--step H] [--out DIR]
                                                 [--tolerance 1e-6]
                                                 [--gauss-seidel] [--sensitivity]

Both runs are separate processes: ``cosim/run.py SCENARIO --algorithm jacobi --system SSP`` and
``interop/libcosim_run.py --ssp SSP`` with the scenario's ``[parameters]`` passed as libcosim
initial values. Both write ``results.csv`` (time, ``<instance>.<variable>``); this script
compares them column by column and prints the largest absolute difference of the joint
trajectories ``plant.shoulder.qM``, ``plant.elbow.qM`` [rad] and of every other column.
``--gauss-seidel`` also runs the master in its default order, to show the size of the
coupling-order effect (which is not a disagreement between tools: libcosim's fixed-step
algorithm is Jacobi only, see interop/README.md). ``--sensitivity`` runs the master twice
more, with the amplitude ``A`` moved by one ulp, and prints how far the joints move: the floor
below which no two tools whose floating-point time arithmetic differs can agree (libcosim counts
time in integer nanoseconds, our master computes ``t0 + k*h``).

Exit status 0 when both joint trajectories agree within ``--tolerance`` rad, 1 when they do
not, 2 when a run failed or a file is missing.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Dict, List, Tuple

try:                                    # imported as interop.compare_libcosim
    from interop.libcosim_run import parse_number
except ImportError:                     # run as interop/compare_libcosim.py
    from libcosim_run import parse_number

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
JOINTS = ("plant.shoulder.qM", "plant.elbow.qM")


class RunFailed(RuntimeError):
    """One of the two runs exited with an error; the message carries its stderr."""


def read_results(path: Path) -> Tuple[List[str], List[List[float]]]:
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [[float(x) for x in row] for row in reader]
    return header, rows


def scenario_file(name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml":
        return p
    return ROOT / "cosim" / "studies" / "scenarios" / f"{name}.toml"


def scenario_settings(name: str) -> List[str]:
    """The scenario's ``[parameters]`` as ``instance.variable=value`` for libcosim_run.py."""
    path = scenario_file(name)
    if not path.exists():
        raise FileNotFoundError(f"scenario {name!r}: {path} not found")
    with open(path, "rb") as f:
        params = tomllib.load(f).get("parameters", {})
    out = []
    for key, value in params.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, float):
            text = repr(value)
        else:
            text = str(value)
        out.append(f"{key}={text}")
    return out


def _run(cmd: List[str], what: str) -> None:
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise RunFailed(f"{what} failed (exit {run.returncode}): {' '.join(cmd)}\n"
                        f"{run.stderr.strip()[-3000:]}")


def run_master(ssp: Path, scenario: str, out: Path, algorithm: str = "jacobi",
               stop_time: float | None = None, settings: List[str] = (),
               step: float | None = None, time_base: str = "ns", extra: List[str] = ()) -> Path:
    """Our master on the same SSP; ``time_base="ns"`` (default) gives the FMUs the same
    communication points as libcosim, which counts time in whole nanoseconds; ``extra``:
    more options of run.py (e.g. ``--record``)."""
    cmd = [PYTHON, str(ROOT / "cosim" / "run.py"), str(scenario), "--algorithm", algorithm,
           "--system", str(ssp), "--out", str(out), "--no-plots", "--no-progress",
           "--time-base", time_base]
    if stop_time is not None:
        cmd += ["--stop-time", repr(stop_time)]
    if step is not None:
        cmd += ["--step", repr(step)]
    for s in settings:
        cmd += ["--set", s]
    _run(cmd + list(extra), f"our master ({algorithm})")
    return out / "results.csv"


def run_libcosim(ssp: Path, settings: List[str], out: Path, stop_time: float = 3.0,
                 step: float = 1e-3) -> Path:
    cmd = [PYTHON, str(ROOT / "interop" / "libcosim_run.py"), "--ssp", str(ssp), "--out", str(out),
           "--stop-time", repr(stop_time), "--step", repr(step)]
    for s in settings:
        cmd += ["--set", s]
    _run(cmd, "libcosim")
    return out / "results.csv"


def differences(a: Path, b: Path) -> Dict[str, float]:
    """Largest absolute difference per common column; raises when the rows do not match."""
    ha, ra = read_results(a)
    hb, rb = read_results(b)
    if len(ra) != len(rb):
        raise ValueError(f"{a} has {len(ra)} rows, {b} has {len(rb)}: not the same experiment")
    common = [c for c in ha if c in hb]
    ia = {c: ha.index(c) for c in common}
    ib = {c: hb.index(c) for c in common}
    out = {}
    for c in common:
        d = 0.0
        for x, y in zip(ra, rb):
            u, v = x[ia[c]], y[ib[c]]
            if math.isnan(u) and math.isnan(v):
                continue
            d = max(d, abs(u - v)) if not (math.isnan(u) or math.isnan(v)) else math.inf
        out[c] = d
    return out


def experiment_of(scenario: str) -> Tuple[float, float]:
    with open(scenario_file(scenario), "rb") as f:
        exp = tomllib.load(f).get("experiment", {})
    return float(exp.get("stop_time", 3.0)), float(exp.get("step", 1e-3))


def compare(ssp: Path, scenario: str = "default", out: Path | None = None,
            stop_time: float | None = None, gauss_seidel: bool = False,
            step: float | None = None, time_base: str = "ns") -> dict:
    """Run both and return ``{"jacobi": {column: max |diff|}, "gauss_seidel": ..., ...}``."""
    out = Path(out) if out else Path(tempfile.mkdtemp(prefix="compare_libcosim_"))
    stop, h = experiment_of(scenario)
    if stop_time is not None:
        stop = stop_time
    if step is not None:
        h = float(step)
    lc = run_libcosim(ssp, scenario_settings(scenario), out / "libcosim", stop, h)
    report = dict(ssp=str(ssp), scenario=str(scenario), stop_time=stop, step=h, out=str(out))
    ma = run_master(ssp, scenario, out / "master-jacobi", "jacobi", stop, step=step,
                    time_base=time_base)
    report["jacobi"] = differences(ma, lc)
    report["time_base"] = time_base
    if gauss_seidel:
        mg = run_master(ssp, scenario, out / "master-gauss-seidel", "gauss-seidel", stop,
                        step=step, time_base=time_base)
        report["gauss_seidel"] = differences(mg, lc)
    meta = json.loads((out / "libcosim" / "libcosim.json").read_text())
    report["libcosim"] = meta["libcosim"]
    (out / "comparison.json").write_text(json.dumps(report, indent=1) + "\n")
    return report


def sensitivity(ssp: Path, scenario: str = "default", out: Path | None = None,
                stop_time: float | None = None, step: float | None = None) -> Dict[str, float]:
    """Largest joint-angle change of the master (Jacobi) when ``human.amplitude`` moves by one
    ulp: the system's own sensitivity to round-off."""
    out = Path(out) if out else Path(tempfile.mkdtemp(prefix="sensitivity_"))
    amplitude = math.pi / 3
    for key, value in (s.split("=", 1) for s in scenario_settings(scenario)):
        if key == "human.amplitude":
            amplitude = parse_number(value)
    a = run_master(ssp, scenario, out / "a", "jacobi", stop_time,
                   [f"human.amplitude={amplitude!r}"], step)
    b = run_master(ssp, scenario, out / "b", "jacobi", stop_time,
                   [f"human.amplitude={math.nextafter(amplitude, math.inf)!r}"], step)
    d = differences(a, b)
    return {j: d[j] for j in JOINTS}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="interop/compare_libcosim.py",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--ssp", default=str(ROOT / "fmus" / "ExoSystem.ssp"))
    p.add_argument("--scenario", default="default", help="scenario name or .toml (default)")
    p.add_argument("--stop-time", type=float, metavar="S")
    p.add_argument("--step", type=float, metavar="H",
                   help="communication step for both (default: the scenario's); 0.0078125 = "
                        "1/128 s is exact in both engines' time arithmetic")
    p.add_argument("--out", help="folder for both runs (default: a temporary folder)")
    p.add_argument("--tolerance", type=float, default=1e-6, help="[rad] for the joint angles")
    p.add_argument("--gauss-seidel", action="store_true",
                   help="also compare libcosim with the master's Gauss-Seidel order")
    p.add_argument("--sensitivity", action="store_true",
                   help="also measure the joints' change for a one-ulp change of A")
    p.add_argument("--time-base", choices=("ns", "float"), default="ns",
                   help="our master's communication points: whole nanoseconds as libcosim "
                        "(ns, default) or t0 + k*h (float)")
    args = p.parse_args(argv)
    ssp = Path(args.ssp)
    if not ssp.exists():
        print(f"compare_libcosim.py: error: {ssp} not found; run 'make fmus' to build "
              "fmus/ExoSystem.ssp or give --ssp", file=sys.stderr)
        return 2
    try:
        r = compare(ssp, args.scenario, args.out, args.stop_time, args.gauss_seidel, args.step,
                    time_base=args.time_base)
    except (RunFailed, FileNotFoundError, ValueError) as err:
        print(f"compare_libcosim.py: error: {err}", file=sys.stderr)
        return 2
    n = round(r["stop_time"] / r["step"])
    print(f"system {r['ssp']}, scenario {r['scenario']}: {n} steps of {r['step']:g} s; "
          f"libcosim {r['libcosim']} vs our master (cosim/run.py --algorithm jacobi)")
    rows = [("jacobi", "master Jacobi")] + ([("gauss_seidel", "master Gauss-Seidel")]
                                           if "gauss_seidel" in r else [])
    worst = {}
    for key, label in rows:
        d = r[key]
        others = {c: v for c, v in d.items() if c not in JOINTS and c != "time"}
        wc = max(others, key=others.get) if others else None
        print(f"  {label:20s} max |diff| shoulder.qM {d.get(JOINTS[0], math.nan):.3e} rad, "
              f"elbow.qM {d.get(JOINTS[1], math.nan):.3e} rad"
              + (f"; largest other column {wc} {others[wc]:.3e}" if wc else ""))
        worst[key] = max(d.get(j, math.inf) for j in JOINTS)
    if args.sensitivity:
        sens = sensitivity(ssp, args.scenario, Path(r["out"]) / "sensitivity", args.stop_time,
                           args.step)
        r["sensitivity"] = sens
        (Path(r["out"]) / "comparison.json").write_text(json.dumps(r, indent=1) + "\n")
        print(f"  {'1-ulp change of A':20s} moves shoulder.qM {sens[JOINTS[0]]:.3e} rad, "
              f"elbow.qM {sens[JOINTS[1]]:.3e} rad (master vs master: the round-off floor)")
    print(f"  results in {r['out']}")
    if worst["jacobi"] <= args.tolerance:
        print(f"agreement: joint angles within {args.tolerance:g} rad (max {worst['jacobi']:.3e})")
        return 0
    print(f"DISAGREEMENT: joint angles differ by {worst['jacobi']:.3e} rad > {args.tolerance:g}")
    return 1


if __name__ == "__main__":
    sys.exit(main() or 0)
