"""Pure logic of the safety supervisor: a sampled digital safety controller, no FMI in here.

One name for the modules it gathers, each with one job: ``safetysupervisor_tables`` (inputs,
outputs, reason codes, parameters), ``safetysupervisor_checks`` (the checks and their latch in
Python), ``safetysupervisor_core`` (the compiled core through ctypes, and its layout),
``safetysupervisor_reaction`` (the reaction and the safe state); all ship in the FMU's
resources under its prefix (tools/build_fmus.py).

The ``SafetySupervisor`` slave (``SafetySupervisor.py``) registers the variables and calls
this module; ``cosim/exo/monolithic.py`` calls it too. Equation and check numbers are those of
``supervisor_fmu/README.md``.

Timing, that of a digital controller (README section 2): :meth:`Supervisor.sample` takes the
inputs sampled at ``t_k``, runs every check on them and returns the outputs that hold from
``t_(k+1)`` on; no output depends directly on an input. On the first violation the checks
latch the trip: ``reason`` the code of the violation (:data:`REASONS`), ``reason_joint`` the
joint, ``trip_time`` the sample time at which it was seen; :class:`Reaction` then drives both
joints with the fallback law -- or, for a drive that disagrees with its armature model, that
drive off and the other on the one-drive law (Eq. S13, ``safetysupervisor_onedrive``) -- or
switches them off (STO) where no law can run or ``safe_state = 0`` (README section 5). Only a
reset (a new value of the ``reset`` parameter) at a sample where every check passes clears the
latch.

Written in scalar Python floats, like the plant's and the controller's models: this runs
every communication step. :class:`PythonSupervisor` is the reference; its compiled twin
(``safetysupervisor_core.c``, :class:`CoreSupervisor`, loaded with ctypes like the plant's
core) takes the same decisions on the same bits and keeps the same state
(tests/test_supervisor_core.py), several times faster (benchmarks/bench_supervisor.py);
:class:`Supervisor` gives the core where it is built (``make fmus``; it ships in the FMU's
resources) and the twin elsewhere.
"""
from __future__ import annotations

try:                                    # in the package supervisor_fmu (the master)
    from . import safetysupervisor_checks as _checks, safetysupervisor_core as _core
    from . import safetysupervisor_reaction as _reaction, safetysupervisor_tables as _tables
    from .safetysupervisor_onedrive import OneDriveLaw
except ImportError:                     # as the FMU's top-level module
    import safetysupervisor_checks as _checks, safetysupervisor_core as _core
    import safetysupervisor_reaction as _reaction, safetysupervisor_tables as _tables
    from safetysupervisor_onedrive import OneDriveLaw

#: every public name of the four modules, under this one name
_PARTS = (_tables, _checks, _core, _reaction)
globals().update({name: getattr(part, name) for part in _PARTS for name in part.__all__})
__all__ = [name for part in _PARTS for name in part.__all__] + ["OneDriveLaw"]
