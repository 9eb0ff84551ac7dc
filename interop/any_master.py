"""The same system in every master: tracking and voltage limit, side by side.

    .venv/bin/python interop/any_master.py [--ssp fmus/ExoSystem.ssp] [--out DIR]

Runs the shipped ``fmus/ExoSystem.ssp`` (fuzzy PD, A = pi/3, f = 1/3 Hz, 3 s at 1 ms) at 0, 5
and 10 kg in

* our master, Gauss-Seidel order (the reference) and Jacobi order;
* DNV's libcosim (``interop/libcosim_run.py``, its fixed-step algorithm: Jacobi), when
  libcosimpy is installed;
* FMPy's own SSP runner ``fmpy.ssp.simulation.simulate_ssp`` (Jacobi, ``time += h``; it has no
  way to set a parameter of a component, so 0 kg only);
* the UDP bridge with ``hil/peer.py --latency-steps 1``: a board whose answer is one step
  late, i.e. two steps of delay in the loop,

and prints a Markdown table: position RMS per joint (Eq. 16) [rad], its ratio to Gauss-Seidel,
and the share of rows with a voltage at its limit. With ``--out`` the table is also written to
``DIR/any_master.md``. The controller has no direct feedthrough (``controller_fmu/README.md``,
"Timing"), so the masters differ only in when the plant's ``T_HM`` sees ``q_H``.

Exit status 0 done, 1 a run failed, 2 a missing file.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable, Dict, List, Tuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

DEFAULT_SSP = ROOT / "fmus" / "ExoSystem.ssp"
LOADS = (0.0, 5.0, 10.0)
JOINTS = ("shoulder", "elbow")
U_MAX = 48.0

Getter = Callable[[str], np.ndarray]


def settings(m_load: float, amplitude="pi/3") -> Dict[str, object]:
    return {"human.amplitude": amplitude, "human.frequency": "1/3", "plant.m_load": m_load}


def position_rms(get: Getter) -> np.ndarray:
    """Eq. 16 per joint over all rows [rad]."""
    return np.array([np.sqrt(np.mean((get(f"human.{j}.qH") - get(f"plant.{j}.qM")) ** 2))
                     for j in JOINTS])


def limited_share(get: Getter) -> float:
    """Share of rows with the voltage of either joint at its limit."""
    U = np.stack([get(f"controller.{j}.U") for j in JOINTS], axis=1)
    return float(np.mean(np.any(np.abs(U) >= U_MAX, axis=1)))


def run_ours(ssp_path: Path, m_load: float, algorithm: str, amplitude="pi/3") -> Getter:
    from cosim.core import ssp
    from cosim.core.master import Experiment, Master
    r = Master(ssp.read(ssp_path), settings(m_load, amplitude), Experiment(algorithm=algorithm)).run()
    if r.failure is not None:
        raise RuntimeError(f"our master ({algorithm}, {m_load:g} kg): {r.failure}")
    return r.__getitem__


def run_libcosim(ssp_path: Path, m_load: float, out: Path) -> Getter:
    from interop import compare_libcosim as cmp
    path = cmp.run_libcosim(ssp_path, [f"{k}={v}" for k, v in settings(m_load).items()], out)
    columns, rows = cmp.read_results(path)
    data = np.array(rows, dtype=float)
    return lambda column: data[:, columns.index(column)]


_SIMULATE_SSP = """\
import sys, numpy as np
from fmpy.ssp.simulation import simulate_ssp
r = simulate_ssp(sys.argv[1], stop_time=3.0, step_size=1e-3)
names = [n for n in r.dtype.names if n != "time"]
np.save(sys.argv[2], np.stack([r[n] for n in names], axis=1))
print(",".join(names))
"""


def run_simulate_ssp(ssp_path: Path, out: Path) -> Getter:
    """FMPy's ``simulate_ssp`` in a fresh process; its connectors are named by their path."""
    npy = out / "simulate_ssp.npy"
    out.mkdir(parents=True, exist_ok=True)
    p = subprocess.run([sys.executable, "-c", _SIMULATE_SSP, str(ssp_path), str(npy)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"simulate_ssp failed: {p.stderr.strip()[-2000:]}")
    names = p.stdout.strip().splitlines()[-1].split(",")
    data = np.load(npy)

    def get(column: str) -> np.ndarray:
        hits = [k for k, n in enumerate(names) if n == column or n.endswith("." + column)]
        if len(hits) != 1:
            raise KeyError(f"simulate_ssp has no single connector {column!r}: {names}")
        return data[:, hits[0]]

    return get


def run_late_board(m_load: float, latency_steps: int = 1) -> Getter:
    """The default scenario through fmus/UdpBridge.fmu to hil/peer.py --latency-steps N."""
    from cosim.studies import scenarios
    from cosim.testing import free_port
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(ROOT / "hil" / "peer.py"), "--port", str(port),
                             "--latency-steps", str(latency_steps), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        r = scenarios.run("default", controller=ROOT / "fmus" / "UdpBridge.fmu",
                          settings={"controller.port": port, "controller.deadline": 0.5,
                                    "controller.connect_timeout": 10.0,
                                    "plant.m_load": m_load})
    finally:
        proc.kill()
        proc.wait()
    if r.failure is not None:
        raise RuntimeError(f"bridge + late board ({m_load:g} kg): {r.failure}")
    counters = {c: int(r[f"controller.{c}"][-1])
                for c in ("missed_deadlines", "stale_packets", "malformed_packets")}
    if any(counters.values()):
        raise RuntimeError(f"bridge + late board ({m_load:g} kg): {counters}")
    return r.__getitem__


def table(ssp_path: Path = DEFAULT_SSP) -> List[Tuple[str, float, np.ndarray, float, float]]:
    """Rows ``(master, m_load, rms, ratio to Gauss-Seidel (worse joint), limited share)``."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        try:
            import libcosimpy  # noqa: F401
            have_libcosim = True
        except ImportError:
            have_libcosim = False
        for m in LOADS:
            ref = run_ours(ssp_path, m, "gauss-seidel")
            runs = [("our master, Gauss-Seidel", ref), ("our master, Jacobi",
                                                      run_ours(ssp_path, m, "jacobi"))]
            if have_libcosim:
                runs.append(("libcosim", run_libcosim(ssp_path, m, tmp / f"libcosim{m:g}")))
            if m == 0.0:
                runs.append(("FMPy simulate_ssp", run_simulate_ssp(ssp_path, tmp / "fmpy")))
            runs.append(("UDP bridge, board one step late", run_late_board(m)))
            rms_ref = position_rms(ref)
            for name, get in runs:
                rms = position_rms(get)
                rows.append((name, m, rms, float(np.max(rms / rms_ref)), limited_share(get)))
    return rows


def markdown(rows) -> str:
    lines = ["| master | load | position RMS shoulder / elbow [rad] | ratio to Gauss-Seidel "
             "(worse joint) | rows with U at its limit |", "|---|---|---|---|---|"]
    for name, m, rms, ratio, share in rows:
        lines.append(f"| {name} | {m:g} kg | {rms[0]:.5f} / {rms[1]:.5f} | {ratio:.3f} | "
                     f"{100 * share:.2f} % |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ssp", default=str(DEFAULT_SSP))
    ap.add_argument("--out", default=None, help="also write DIR/any_master.md")
    args = ap.parse_args(argv)
    path = Path(args.ssp)
    if not path.exists():
        print(f"any_master: {path} not found; run 'make fmus'", file=sys.stderr)
        return 2
    try:
        text = markdown(table(path))
    except RuntimeError as err:
        print(f"any_master: {err}", file=sys.stderr)
        return 1
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "any_master.md").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
