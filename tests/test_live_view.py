"""``run --realtime --live`` in a real headless browser (Debian's Chromium driven by
playwright): the page loads from the run's own server (nothing from elsewhere), its curves
advance while the run steps, and the run's end is shown. No wall-clock assertion: every wait
is for a condition, with a generous guard against a hang."""
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim import testing
from cosim.core import ssp
from cosim.live.feed import NAMES, LiveFeed, Ring, Tee
from cosim.live.view import ended_text, parse_bind
from cosim.core.errors import ConfigurationError

ROOT = ssp.ROOT
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync"]
#: the longest any one condition may take before the test calls it a hang [s]
GUARD = 240.0


# ------------------------------------------------------------------ the feed, pure
def test_the_feed_keeps_every_tenth_row_and_the_ring_laps_without_blocking():
    columns = ["time", "human.shoulder.qH", "plant.Fx", "supervisor.reason"]
    ring = Ring(len(NAMES), capacity=8)
    feed = LiveFeed(columns, every=10, ring=ring)
    k = np.arange(0, 200, dtype=float)
    block = np.column_stack([k * 1e-3, k, -k, np.full_like(k, 6)])
    for k0 in range(0, 200, 50):                 # blocks of 50 rows, as a real-time run's
        feed(block[k0:k0 + 50], k0)
    assert ring.count == 20 and feed.errors == 0
    first, rows = ring.read(0)                   # the 12 oldest were overwritten
    assert first == 12 and len(rows) == 8
    t = rows[:, NAMES.index("t")]
    np.testing.assert_array_equal(t, np.arange(120, 200, 10) * 1e-3)
    np.testing.assert_array_equal(rows[:, NAMES.index("Fx")], -np.arange(120, 200, 10))
    assert np.isnan(rows[:, NAMES.index("qM_shoulder")]).all()     # not in the system
    assert (rows[:, NAMES.index("reason")] == 6).all()
    assert ring.read(20)[1].shape == (0, len(NAMES))


def test_a_failing_feed_never_raises_into_the_loop():
    def broken():
        raise RuntimeError("no pacer")
    feed = LiveFeed(["time"], every=1, pacer=broken)
    got = []
    Tee(lambda b, k0: got.append(k0), feed)(np.zeros((3, 1)), 0)
    feed(np.zeros((3, 1)), 3)
    assert got == [0] and feed.errors == 1


@pytest.mark.parametrize("text", ["5006", "host:", ":5006", "h:0", "h:70000", "h:x"])
def test_a_bad_bind_address_is_one_line(text):
    with pytest.raises(ConfigurationError, match=r"--live-bind .*: give HOST:PORT with a port "
                                                 r"in 1..65535, e.g. 127.0.0.1:5006"):
        parse_bind(text)


def test_bind_addresses():
    assert parse_bind("0.0.0.0:80") == ("0.0.0.0", 80)
    assert parse_bind("[::1]:5006") == ("::1", 5006)


def test_the_end_line_says_how_the_run_ended():
    assert ended_text(dict(ended="interrupted", steps=12, overruns=0,
                           lateness_ms=dict(p99=0.0, max=0.2))) == \
        "interrupted: 12 steps; 0 overruns, lateness p99 0.000 ms, max 0.200 ms"


# ------------------------------------------------------------------ the page, in Chromium
@pytest.fixture
def browser():
    """Headless Chromium (Debian's package), through playwright; fails under CI=true when it
    is missing (.ci/run installs it), skips elsewhere."""
    ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    why = None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        why = "playwright is not installed (make venv installs the pinned requirements)"
    if why is None and not os.access(CHROMIUM, os.X_OK):
        why = "chromium is not installed (apt-get install -y chromium; .ci/run does it)"
    if why:
        if ci:
            pytest.fail(why)
        pytest.skip(why)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, timeout=GUARD * 1e3)
        try:
            yield b
        finally:
            b.close()


def wait_for(what, condition, guard=GUARD):
    end = time.monotonic() + guard
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            pytest.fail(f"{what}: not within the {guard:g} s hang guard")
        time.sleep(0.1)


def model_value(page, name, expr):
    return page.evaluate(f"""() => {{
        const d = window.Bokeh && Bokeh.documents[0];
        const m = d && d.get_model_by_name({json.dumps(name)});
        return m ? {expr} : null; }}""")


@pytest.mark.fmu
@pytest.mark.slow
def test_live_view_plots_a_real_time_run_as_it_steps_and_shows_its_end(browser, tmp_path):
    if testing.fmus_ssp() is None:
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
    port = testing.free_port()
    # a run far longer than the test: the test ends it (Ctrl-C) once it saw the curves move
    run = subprocess.Popen([sys.executable, str(ROOT / "cosim" / "run.py"), "default",
                            "--realtime", "--stop-time", "600", "--rt-priority", "off",
                            "--live-bind", f"127.0.0.1:{port}", "--no-plots",
                            "--out", str(tmp_path)],
                           stderr=subprocess.PIPE, text=True, cwd=ROOT,
                           env={**os.environ, "CI": "true"})
    try:
        line = run.stderr.readline()
        assert line.strip() == f"run.py: live view at http://127.0.0.1:{port}/", line
        page = browser.new_page()
        elsewhere = []
        page.on("request", lambda r: None if r.url.startswith(f"http://127.0.0.1:{port}/")
                else elsewhere.append(r.url))
        page.goto(f"http://127.0.0.1:{port}/", timeout=GUARD * 1e3)
        length = lambda: model_value(page, "samples", "m.data.t.length") or 0
        first = wait_for("samples on the page", length)
        wait_for("the curves advancing", lambda: length() > first)
        assert "running" in model_value(page, "status", "m.text")
        assert "supervisor: ok" in model_value(page, "supervisor", "m.text")
        run.send_signal(signal.SIGINT)
        status = wait_for("the run's end on the page",
                          lambda: "run ended" in (model_value(page, "status", "m.text") or "")
                          and model_value(page, "status", "m.text"))
        assert "interrupted" in status, status
        assert run.wait(timeout=GUARD) == 130
        assert not elsewhere, f"the page fetched from elsewhere: {elsewhere}"
        m = json.loads((tmp_path / "metrics.json").read_text())
        assert m["ended"] == "interrupted" and f"{m['steps']} steps" in status
        shown = model_value(page, "samples", "m.data.t.length")
        assert shown == math.floor((m["rows"] - 1) / 10) + 1     # every 10th row, all shown
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
        run.stderr.close()


@pytest.mark.fmu
def test_a_live_address_in_use_is_refused_before_the_first_step(tmp_path):
    if testing.fmus_ssp() is None:
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), "default",
                            "--live-bind", f"127.0.0.1:{port}", "--no-plots", "--out",
                            str(tmp_path)], capture_output=True, text=True, cwd=ROOT,
                           timeout=GUARD, env={**os.environ, "CI": "true"})
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == (f"run.py: error: --live: cannot serve the live view on "
                                f"127.0.0.1:{port} (Address already in use); give another "
                                "address with --live-bind HOST:PORT")
    assert not (tmp_path / "results.csv").exists()
