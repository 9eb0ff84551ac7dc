"""The one decision about progress bars, and the bar itself (tqdm on stderr).

A bar is shown when asked for (``progress=True``), never when refused (``False``), and by
default (``None``) only in a terminal and never under ``CI=true``.
"""
from __future__ import annotations

import os
import sys

__all__ = ["wanted", "bar"]


def wanted(progress: bool | None = None) -> bool:
    """``progress`` if given, else: stderr is a terminal and ``CI`` is not true."""
    if progress is not None:
        return bool(progress)
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        return False
    return sys.stderr.isatty()


def bar(total: int, desc: str, progress: bool | None = None, unit: str = "run"):
    """A tqdm bar of ``total`` units on stderr, or None where :func:`wanted` says no."""
    if not wanted(progress):
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit=unit, desc=desc, file=sys.stderr)
