"""The controller's tuning method: the delayed loop linearised, robust stability, delay
margins, Ziegler-Nichols, the PD and fuzzy-PD tunings, and its tuned-gains files.

    python tools/tune_controller.py [--report] [--out F] [--reuse F] [--zn [--plant NAME=V]]

Every simulation runs on the one monolithic loop of the project
(:func:`cosim.exo.monolithic.closed_loop`): the plant's pure stepper
(``plant_fmu.exoplant_model``) and the controller's pure law (``controller_fmu.fuzzypd_model``)
called exactly as the FMUs are called by any master (the law evaluated on the samples at
``t_k`` and applied from ``t_(k+1)``: the controller's one step of computation delay), the
wearer's motion from ``human_fmu.humanmotion_model`` at ``t_k = k h``. No FMI.

The package, at its seams: :mod:`.linear` the delayed loop linearised (step 1's inner PI,
robust stability, delay margins, the ultimate gain of Ziegler-Nichols), :mod:`.design` the
simulations and the designs (steps 2 and 3, Ziegler-Nichols per case, the ``--report`` table;
its docstring is the method, quoted in every tuned_gains.toml), :mod:`.gains` the tuned-gains
files (``tuned_gains.toml``, ``zn_gains.toml``). Its command line is
:mod:`cosim.cli.tune_controller` (``exo-cosim tune controller``, ``tools/tune_controller.py``).
Every name is here too (``tuning.robust_radius``, ``tuning.simulate``, ...).
"""
from __future__ import annotations

from controller_fmu import fuzzypd_model as ctl      # noqa: F401 (the studies' tc.ctl, tc.plant)
from controller_fmu import fuzzypd_rules as rules    # noqa: F401
from human_fmu import humanmotion_model as human     # noqa: F401
from plant_fmu import exoplant_model as plant        # noqa: F401

from .design import *  # noqa: F401,F403
from .design import __all__ as _design
from .gains import *  # noqa: F401,F403
from .gains import __all__ as _gains
from .linear import *  # noqa: F401,F403
from .linear import __all__ as _linear

__all__ = [*_linear, *_design, *_gains]
