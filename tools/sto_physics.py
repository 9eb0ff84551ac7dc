"""What safe torque off does to the wearer: the physics behind the faults no supervisor that
acts only on the plant's inputs can hold below a force limit.

    .venv/bin/python tools/sto_physics.py [--out out/sto_physics]

The monolithic loop of the pure models (``cosim.exo.monolithic.closed_loop`` with its
per-joint STO and drive hooks: plant ``exoplant_model``, fuzzy PD ``fuzzypd_model``, the
wearer's motion ``humanmotion_model``; A = pi/3, f = 1/3 Hz, 1 ms, as the default scenario),
no FMI. Three tables (``OUT/sto_physics.md`` and printed):

A. **The unpowered arm at rest on the wearer**: the wearer holds a pose of the motion, the arm
   there at rest on its holding current, then both drives off (STO, shorted armatures): the
   peak |F_HM| while the arm settles on the interaction spring, and where it settles.
B. **Both drives off during the motion** (what a torque-off trip does, whatever its reason;
   the supervisor's default reaction is its fallback law, supervisor_fmu/README.md section 5): from
   ``t_off`` on both STO; the peak |F_HM| from then to 3 s, for R_brake = 0 (shorted), 5 and
   20 Ohm (the plant's default), against the nominal run's peak over the same time.
C. **One drive dead** (its voltage 0 from 1.0 s, the armature shorted by the dead driver),
   the controller and the other drive going on (no supervisor), against both drives off at
   1.001 s (the supervisor's reaction one step later).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cosim import startup

startup.guard(__name__, "sto_physics.py")   # a Ctrl-C while importing: one line, 130
from controller_fmu import fuzzypd_model
from cosim.exo.monolithic import LOOP_COLUMNS, FuzzyPDLaw, closed_loop
from cosim.core.ssp import ROOT
from human_fmu import humanmotion_model
from plant_fmu import exoplant_model

H = 1e-3
STOP = 3.0
A, F = math.pi / 3, 1.0 / 3.0


def models():
    return exoplant_model, humanmotion_model, fuzzypd_model


def at_rest(m_load: float, pose, seconds: float = 1.0, R_brake: float = 0.0):
    """Table A: ``(peak |F|, settled |F|, settling pose)``, the armatures shorted unless
    ``R_brake`` says otherwise."""
    em, _, _ = models()
    p = em.PlantParameters(m_load=m_load, R_brake=R_brake)
    stepper = em.Stepper(p)
    x = (*pose, 0.0, 0.0, *em.holding_current(p, *pose))
    peak = 0.0
    for _ in range(round(seconds / H)):
        x = stepper.step(x, (0.0, 0.0, pose[0], pose[1], 0.0, 0.0, 1.0, 1.0), H)
        (fx, fy, _), _ = em.interaction(p, x[:2], pose)
        peak = max(peak, math.hypot(fx, fy))
    return peak, math.hypot(fx, fy), x[:2]


def run(m_load: float, sto=None, drive=None, R_brake: float = 0.0):
    """The closed loop (:func:`cosim.exo.monolithic.closed_loop`, the fuzzy PD); ``sto(t)``
    the STO flags over the step from ``t``, ``drive(t, U)`` the voltages the drives apply.
    Returns the times and |F_HM| at every communication point."""
    em, hm, ctl = models()
    p = em.PlantParameters(m_load=m_load, R_brake=R_brake)
    wearer = hm.paper_motion(A, F)        # with the FMU's default onset (Eq. H4)
    rows = closed_loop(p, FuzzyPDLaw(ctl.ControllerParameters()), lambda k: wearer(k * H),
                       round(STOP / H), H, sto=sto, drive=drive)
    fx, fy = LOOP_COLUMNS.index("plant.Fx"), LOOP_COLUMNS.index("plant.Fy")
    return rows[:, 0].tolist(), [math.hypot(a, b) for a, b in rows[:, [fx, fy]].tolist()]


def peak_from(times, forces, t0):
    return max(f for t, f in zip(times, forces) if t >= t0 - 1e-12)


def table_a():
    poses = [(A, A), (A, 0.0), (-A, A), (A * math.sin(math.pi / 4), A * math.sin(math.pi / 4)),
             (0.0, 0.0)]
    lines = ["| load [kg] | wearer's pose q_H [rad] | peak \\|F_HM\\| [N] | "
             "settled \\|F_HM\\| [N] |", "|---|---|---|---|"]
    for m in (0.0, 5.0, 10.0):
        for pose in poses:
            peak, settled, _ = at_rest(m, pose)
            lines.append(f"| {m:g} | ({pose[0]:.3f}, {pose[1]:.3f}) | {peak:.1f} | {settled:.1f} |")
    return "\n".join(lines)


def table_b():
    offs = (0.3, 0.75, 1.0, 1.5, 2.0)
    lines = ["| load [kg] | both drives off at [s] | nominal peak from then [N] | "
             "R_brake 0 Ω (shorted) | 5 Ω | 20 Ω |", "|---|---|---|---|---|---|"]
    for m in (0.0, 10.0):
        nominal = run(m)
        for t_off in offs:
            cells = []
            for R in (0.0, 5.0, 20.0):
                ts, fs = run(m, sto=lambda t, t_off=t_off: (1.0, 1.0) if t >= t_off - 1e-12
                             else (0.0, 0.0), R_brake=R)
                cells.append(f"{peak_from(ts, fs, t_off):.0f}")
            lines.append(f"| {m:g} | {t_off:g} | {peak_from(*nominal, t_off):.0f} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines)


def table_c():
    t_f = 1.0
    lines = ["| load [kg] | dead drive | peak \\|F_HM\\| from 1 s: no supervisor (the other drive "
             "on) [N] | both off at 1.001 s [N] | nominal [N] |", "|---|---|---|---|---|"]
    for m in (0.0, 10.0):
        nominal = peak_from(*run(m), t_f)
        both = peak_from(*run(m, sto=lambda t: (1.0, 1.0) if t >= t_f + H - 1e-12
                              else (0.0, 0.0)), t_f)
        for j, joint in enumerate(("shoulder", "elbow")):
            def dead(t, u, j=j):
                return tuple(0.0 if (i == j and t >= t_f - 1e-12) else v
                             for i, v in enumerate(u))
            alone = peak_from(*run(m, drive=dead), t_f)
            lines.append(f"| {m:g} | {joint} | {alone:.0f} | {both:.0f} | {nominal:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "sto_physics"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = ("## A. The unpowered arm at rest on the wearer\n\n" + table_a()
            + "\n\n## B. Both drives off during the motion\n\n" + table_b()
            + "\n\n## C. One drive dead\n\n" + table_c() + "\n")
    (out / "sto_physics.md").write_text("Generated by `python tools/sto_physics.py`.\n\n" + text)
    print(text)
    print(f"wrote {out / 'sto_physics.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
