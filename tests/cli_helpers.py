"""The command lines as users call them (subprocesses), and what their outputs must be: one
line on stderr without a traceback, strict JSON."""
import json
import os
import re
import subprocess
import sys

from cosim.core import ssp

ROOT = ssp.ROOT
RUN = [sys.executable, str(ROOT / "cosim" / "run.py")]
SWEEP = [sys.executable, str(ROOT / "cosim" / "sweep.py")]
TUNE = [sys.executable, str(ROOT / "cosim" / "tune.py")]
ENV = {**os.environ, "CI": "true"}


def call(cmd, *args, timeout=300):
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True,
                          env=ENV, cwd=ROOT, timeout=timeout)


def one_line(p, status, match):
    """Exit status ``status``, exactly one line on stderr matching ``match``, no traceback;
    returns the line."""
    assert p.returncode == status, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert re.search(match, lines[0]), f"{match!r} not in {lines[0]!r}"
    return lines[0]


def strict_json(text):
    """``json.loads`` that refuses NaN and infinities (what strict parsers do)."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)
