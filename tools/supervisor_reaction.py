"""How fast the safety supervisor detects each kind of fault and reaches the safe state.

    .venv/bin/python tools/supervisor_reaction.py [--out out/supervisor_reaction] [--start 1.0]

One fault per run, from ``--start`` on, in the default system (fuzzy PD, A = pi/3, f = 1/3 Hz,
1 ms, Gauss-Seidel) at 0 and 10 kg, the supervisor with its default parameters. A fault is
the master's own (``Master(faults=...)``, cosim/core/manipulators.py): it changes what the
exchange sets into the consumers named, the producer's column keeping the true value.
Per run: the reason latched, the reaction (the supervisor's ``mode`` at the end: its fallback
law or torque off), ``detect_ms`` = trip_time - fault start, ``safe_ms`` = the safe state
(``safetysupervisor_model.safe_state_time``: each joint driven by the fallback law, or its STO
asserted at the plant and its current at 5 % of its value then, or braking) - trip_time, the
peak |F_HM| before and after the fault start. Writes ``OUT/reaction.md`` and ``OUT/reaction.csv`` and prints the table.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from cosim import startup

startup.guard(__name__, "supervisor_reaction.py")   # a Ctrl-C while importing: one line, 130
import numpy as np

from cosim.core.manipulators import Fault
from cosim.core.master import Experiment, Master
from cosim.core.ssp import ROOT
from supervisor_fmu import safetysupervisor_model

U_MAX = 48.0


def _on(kind: str, target: str, **params):
    return lambda start: [Fault(kind, target, start, **params)]


#: name, what it stands for, the master's faults from ``start`` on (cosim/core/manipulators.py:
#: ``OUTPUT`` what every consumer sees, ``OUTPUT -> INPUT`` one connection)
FAULTS = [
    ("drive U = +U_max", "the shoulder's drive applies +U_max whatever the command "
     "(the supervisor sees the command)",
     _on("value", "controller.shoulder.U -> plant.shoulder.U", value=U_MAX)),
    ("command U = +U_max", "the controller's shoulder command stuck at +U_max (plant and "
     "supervisor)", _on("value", "controller.shoulder.U", value=U_MAX)),
    ("dead drive", "the shoulder's drive applies 0 V (armature shorted) whatever the command",
     _on("value", "controller.shoulder.U -> plant.shoulder.U", value=0.0)),
    ("hung board", "both commands frozen at their last value (plant and supervisor)",
     lambda start: [Fault("stuck", f"controller.{j}.U", start) for j in ("shoulder", "elbow")]),
    ("T_HM bias", "shoulder T_HM + 5 N.m (controller and supervisor)",
     _on("bias", "plant.shoulder.THM", bias=5.0)),
    ("T_HM gain x2", "shoulder T_HM x 2 (controller and supervisor)",
     _on("gain", "plant.shoulder.THM", gain=2.0)),
    ("T_HM stuck", "shoulder T_HM held at its value (controller and supervisor)",
     _on("stuck", "plant.shoulder.THM")),
    ("T_HM NaN", "shoulder T_HM NaN (supervisor only: the controller fails on a NaN input)",
     _on("nan", "plant.shoulder.THM -> supervisor.shoulder.THM")),
    ("encoder frozen", "shoulder q_M held at its value (its consumer: the supervisor)",
     _on("stuck", "plant.shoulder.qM")),
    ("encoder jump", "shoulder q_M reads 2 rad (outside the soft range)",
     _on("value", "plant.shoulder.qM", value=2.0)),
    ("speed glitch", "elbow dq_M reads 20 rad/s", _on("value", "plant.elbow.dqM", value=20.0)),
    ("load cell glitch", "Fx reads 500 N (above F_max)", _on("value", "plant.Fx", value=500.0)),
]


def react(system, spec, m_load: float, start: float, stop: float) -> dict:
    m = safetysupervisor_model
    settings = {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": m_load}
    r = Master(system, settings, Experiment(stop_time=stop), faults=spec[2](start)).run()
    if r.failure is not None:
        raise SystemExit(f"supervisor_reaction: the run with {spec[0]} failed: {r.failure}")
    columns, data = r.columns, r.data
    col = {c: k for k, c in enumerate(columns)}
    t = data[:, 0]
    get = lambda c: data[:, col[c]]                # noqa: E731
    F = np.hypot(get("plant.Fx"), get("plant.Fy"))
    tripped = get("supervisor.tripped")
    out = dict(fault=spec[0], what=spec[1], m_load=m_load,
               peak_before_N=float(F[t < start].max()), peak_after_N=float(F[t >= start].max()))
    if tripped.max() < 0.5:
        return dict(out, reason="none", reaction="-", detect_ms=math.nan, safe_ms=math.nan)
    k = int(np.argmax(tripped > 0.5))
    trip_time = float(get("supervisor.trip_time")[k])
    reason = int(get("supervisor.reason")[k])
    joint = int(get("supervisor.reason_joint")[k])
    ts = m.safe_state_time(t, (get("supervisor.shoulder.STO"), get("supervisor.elbow.STO")),
                           (get("plant.shoulder.iA"), get("plant.elbow.iA")),
                           (get("plant.shoulder.dqM"), get("plant.elbow.dqM")),
                           fallback=(get("supervisor.shoulder.fallback"),
                                     get("supervisor.elbow.fallback")))
    return dict(out, reason=f"{m.REASON_NAMES[reason]}" + (f" ({('shoulder', 'elbow')[joint - 1]})"
                                                          if joint else ""),
                reaction=m.MODE_NAMES[int(get("supervisor.mode")[-1])],
                detect_ms=1e3 * (trip_time - start),
                safe_ms=math.nan if ts is None else 1e3 * (ts - trip_time))


def main(argv=None) -> int:
    from cosim.core.ssp import read
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "supervisor_reaction"))
    parser.add_argument("--ssp", default=str(ROOT / "fmus" / "ExoSystem.ssp"))
    parser.add_argument("--start", type=float, default=1.0, help="fault start [s]")
    parser.add_argument("--duration", type=float, default=0.3, help="run on after it [s]")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    system = read(args.ssp)
    stop = round((args.start + args.duration) * 1e3) / 1e3
    rows = [react(system, spec, m_load, args.start, stop)
            for spec in FAULTS for m_load in (0.0, 10.0)]
    keys = ["fault", "m_load", "reason", "reaction", "detect_ms", "safe_ms", "peak_before_N",
            "peak_after_N", "what"]
    with open(out / "reaction.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows({k: r[k] for k in keys} for r in rows)
    lines = ["| fault | load [kg] | reason latched | reaction | detect [ms] | safe state [ms "
             "after detection] | peak \\|F_HM\\| before / after the fault [N] |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['fault']} | {r['m_load']:g} | {r['reason']} | {r['reaction']} | "
                     f"{r['detect_ms']:.0f} | "
                     f"{r['safe_ms']:.0f} | {r['peak_before_N']:.0f} / {r['peak_after_N']:.0f} |")
    text = "\n".join(lines)
    (out / "reaction.md").write_text(
        f"Generated by `python tools/supervisor_reaction.py` (faults from t = {args.start:g} s, "
        f"runs to {stop:g} s). Faults:\n\n" + "\n".join(f"- {f[0]}: {f[1]}" for f in FAULTS)
        + "\n\n" + text + "\n")
    print(text)
    print(f"wrote {out / 'reaction.md'}, {out / 'reaction.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
