"""The supervisor's Integer outputs by name, wherever a person reads them (the live view, the
summary line, metrics.json): decoded from ``supervisor_fmu``'s own tables
(``safetysupervisor_model.REASON_NAMES``, ``MODE_NAMES``), the one home of the codes."""
from __future__ import annotations

import math

__all__ = ["reason_name", "mode_name", "joint_name"]

JOINT_NAMES = {0: "", 1: "shoulder", 2: "elbow"}


def _model():
    from supervisor_fmu import safetysupervisor_model
    return safetysupervisor_model


def _code(value) -> int | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return int(value) if math.isfinite(value) else None


def reason_name(code) -> str:
    """``supervisor.reason`` by name (``sensor_frozen``); an unknown code as ``reason N``."""
    c = _code(code)
    return _model().REASON_NAMES.get(c, f"reason {code}")


def mode_name(code) -> str:
    """``supervisor.mode`` by name: controller, fallback or torque_off."""
    c = _code(code)
    return _model().MODE_NAMES.get(c, f"mode {code}")


def joint_name(code) -> str:
    """``supervisor.reason_joint``: shoulder, elbow, or "" (none, or both)."""
    c = _code(code)
    return JOINT_NAMES.get(c, f"joint {code}")
