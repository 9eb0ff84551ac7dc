"""Regenerate tests/reference/plant_seed_motion.csv.gz, on purpose only.

    python tests/reference/make_plant_reference.py

The independent reference (tests/plant_reference.py: first-principles dynamics, scipy DOP853,
rtol 1e-10, atol 1e-12) driven by the seed's motion (paper Eq. 9, A = pi/3, f = 1/3 Hz) and a
random voltage sequence (uniform in +-12 V, held over each 1 ms step, numpy seed 2018), for
loads of 0, 5 and 10 kg over 3 s. The file holds the voltages, so the test replays exactly
what the reference saw. Takes about a minute and a half per load.
"""
import gzip
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import plant_reference as ref  # noqa: E402

H = 1e-3
STEPS = 3000
LOADS = (0.0, 5.0, 10.0)
FILE = HERE / "plant_seed_motion.csv.gz"


def main():
    rng = np.random.default_rng(2018)
    _, qH, dqH = ref.seed_motion(STEPS, H)
    rows = []
    for load in LOADS:
        U = rng.uniform(-12.0, 12.0, size=(STEPS, 2))
        p = dict(ref.DEFAULTS, m_load=load)
        x0 = [qH[0, 0], qH[0, 1], 0.0, 0.0, 0.0, 0.0]
        X = ref.simulate(p, x0, U, qH, dqH, H)
        for k in range(STEPS + 1):
            u = U[k] if k < STEPS else (0.0, 0.0)
            rows.append(f"{load:g},{k},{float(u[0])!r},{float(u[1])!r},{float(X[k, 0])!r},{float(X[k, 1])!r}")
        print(f"load {load:g} kg done", flush=True)
    with gzip.open(FILE, "wt") as fh:
        fh.write("m_load,k,U1,U2,q1,q2\n" + "\n".join(rows) + "\n")
    print(f"wrote {FILE}")


if __name__ == "__main__":
    main()
