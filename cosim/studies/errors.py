"""The errors the studies share: what a sweep, a tuning or a study's table refuses.

Here, not in :mod:`cosim.studies.sweep`, so that :mod:`cosim.studies.batch` (which every study
imports) and the sweep import them from one module neither of them imports back."""
from __future__ import annotations

from cosim.core.errors import ScenarioError

__all__ = ["SweepError"]


class SweepError(ScenarioError):
    """A sweep spec, a --grid or an output folder that cannot be used (exit status 2)."""
