"""Measured error of the plant's integrator against the independent reference (README figure).

    .venv/bin/python tools/plant_accuracy.py

Replays tests/reference/plant_seed_motion.csv.gz (seed motion, random voltages, 0/5/10 kg,
3 s at 1 ms; scipy DOP853 at rtol 1e-10 on first-principles dynamics) through the plant's
RK4 at several sub-step counts and prints the largest joint-angle error of each.
"""
from pathlib import Path

from cosim import startup

startup.guard(__name__, "plant_accuracy.py")   # a Ctrl-C while importing: one line, 130
import numpy as np

from cosim.testing import use_test_helpers
from plant_fmu import exoplant_model as em

ROOT = Path(__file__).resolve().parents[1]
use_test_helpers()                   # tests/plant_reference.py, tests/test_plant_model.py
import plant_reference as ref  # noqa: E402
from test_plant_model import H, load_reference, run_stepper  # noqa: E402


def main(argv=None):
    import argparse
    argparse.ArgumentParser(prog="plant_accuracy.py",
                            description=__doc__.splitlines()[0]).parse_args(argv)
    data = load_reference()
    default = em.SUBSTEPS_PER_MS
    print("sub-steps/ms | max |q - q_ref| [rad] at 0 kg, 5 kg, 10 kg")
    for n in sorted({2, 4, 6, 8, default}):
        em.SUBSTEPS_PER_MS = n
        errs = []
        for load, (U, q_ref) in sorted(data.items()):
            _, qH, dqH = ref.seed_motion(len(U), H)
            q = run_stepper(em.Stepper(em.PlantParameters(m_load=load)), U, qH, dqH)
            errs.append(np.abs(q - q_ref).max())
        mark = "  <- used" if n == default else ""
        print(f"{n:12d} | " + ", ".join(f"{e:.2e}" for e in errs) + mark)
    em.SUBSTEPS_PER_MS = default


if __name__ == "__main__":
    raise SystemExit(startup.run(main))
