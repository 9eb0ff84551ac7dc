"""The output module's metrics (cosim/core/output.py): Eq. 16."""
import math

import numpy as np

from cosim.core.output import rms


# ----------------------------------------------------------------------------- metrics
def test_rms_is_eq_16():
    t = np.linspace(0.0, 1.0, 100001)
    np.testing.assert_allclose(rms(np.sin(2 * np.pi * t)), 1 / math.sqrt(2), rtol=1e-4,
                               err_msg="RMS of a full sine period")
    assert rms(np.full(7, -3.0)) == 3.0
