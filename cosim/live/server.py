"""The live view's server: a Bokeh server (tornado) in a process of its own, forked before the
run, that plots what :class:`cosim.live.feed.LiveFeed` puts in its ring.

Each page (one Bokeh session per browser tab) reads the ring every :data:`REFRESH_MS` and
streams the new samples into its ``ColumnDataSource`` (``rollover`` :data:`KEEP` samples): the
display rate is the page's, not the 1 ms loop's, and the loop shares no lock with this process.
BokehJS is served by the server itself (``/static``): the page fetches nothing from elsewhere.

Shown: the wearer's and the arm's joint angles; |F_HM| = hypot(Fx, Fy) against the supervisor's
force limit ``F_max`` of the system (the ISO/TS 15066 line); the controller's and the fallback
law's voltages; the lateness of the frames [ms] with the overruns and the bridge's missed
deadlines; the supervisor's state with its reason by name (:mod:`cosim.exo.decode`); at the
end, how the run ended.

The process ignores SIGINT and SIGTERM (the run stops it); it ends when told or when the run's
process is gone (its pipe closes).
"""
from __future__ import annotations

import html
import json
import math
import os
import select
import signal
import struct

from cosim.core.writer_process import read_exactly

from .feed import NAMES

__all__ = ["LiveServer", "REFRESH_MS", "KEEP"]

#: how often a page takes the new samples [ms]
REFRESH_MS = 200
#: samples a page keeps (10 min at 100 samples a second)
KEEP = 60000
#: a run longer than this [s] is shown by its last FOLLOW_S seconds (pan or zoom for the rest)
FOLLOW_S = 20.0
_MSG = struct.Struct("q")


def _send(fd, obj) -> None:
    data = json.dumps(obj).encode()
    os.write(fd, _MSG.pack(len(data)) + data)


def _receive(fd, timeout=None):
    """One message, None on a timeout; EOFError when the other side is gone."""
    if not select.select([fd], [], [], timeout)[0]:
        return None
    n, = _MSG.unpack(read_exactly(fd, _MSG.size))
    return json.loads(read_exactly(fd, n))


class LiveServer:
    """Serve the live view of ``ring`` on ``host:port`` from a forked process. ``meta``: the
    page's ``title``, ``F_max`` [N] (None: no supervisor), ``stop_time`` [s], ``realtime``.
    The constructor returns once the server listens (:attr:`url`), or raises OSError."""

    def __init__(self, ring, host: str, port: int, meta: dict, start_timeout: float = 120.0):
        self.ring, self.host, self.port, self.meta = ring, host, int(port), dict(meta)
        to_child, self._to_child = os.pipe()
        self._from_child, from_parent = os.pipe()
        self._pid = os.fork()
        if self._pid == 0:
            status = 1
            try:
                from cosim.core.writer_process import close_other_fds
                close_other_fds((to_child, from_parent))
                status = _serve(self, to_child, from_parent)
            finally:
                os._exit(status)
        os.close(to_child)
        os.close(from_parent)
        try:
            reply = _receive(self._from_child, start_timeout)
        except EOFError:
            reply = {"error": "the live view's server process ended while starting"}
        if reply is None:
            reply = {"error": f"the live view's server did not start within {start_timeout:g} s"}
        if "error" in reply:
            self._stop()
            raise OSError(reply["error"])
        self.url = reply["url"]

    def end(self, text: str, timeout: float = 5.0) -> bool:
        """Show ``text`` as the run's end on every open page; wait until each has shown it
        (at most ``timeout`` seconds; True when they have)."""
        try:
            _send(self._to_child, {"end": text})
            return bool(_receive(self._from_child, timeout))
        except (OSError, EOFError):
            return False

    def close(self) -> None:
        self._stop()

    def _stop(self) -> None:
        if self._pid is None:
            return
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        pid, self._pid = self._pid, None
        for _ in range(100):                         # it ends when its pipe closes
            if os.waitpid(pid, os.WNOHANG)[0]:
                return
            select.select([], [], [], 0.05)
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


# ============================================================================ the server process
def _serve(live: LiveServer, control: int, reply: int) -> int:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    os.environ["BOKEH_RESOURCES"] = "server"          # BokehJS from this server, no CDN
    try:
        from bokeh.server.server import Server
        from tornado.ioloop import IOLoop, PeriodicCallback
    except ImportError as err:
        _send(reply, {"error": f"the live view needs Bokeh ({err}); install the pinned "
                               "requirements: make venv"})
        return 0
    state = {"end": None, "sessions": {}, "waiting": False}
    loop = IOLoop.current()
    try:
        server = Server({"/": lambda doc: _page(doc, live, state)}, io_loop=loop,
                        address=live.host, port=live.port,
                        allow_websocket_origin=[f"{live.host}:{live.port}",
                                                f"localhost:{live.port}",
                                                f"127.0.0.1:{live.port}"])
        server.start()
    except OSError as err:
        _send(reply, {"error": f"cannot serve the live view on {live.host}:{live.port} "
                               f"({err.strerror or err})"})
        return 0
    host = f"[{live.host}]" if ":" in live.host else live.host
    _send(reply, {"url": f"http://{host}:{live.port}/"})

    def poll():
        try:
            msg = _receive(control, 0)
        except (EOFError, OSError):          # the run's process is gone, or says stop
            loop.stop()
            return
        if msg is not None and "end" in msg:
            state["end"] = msg["end"]
            state["waiting"] = True
        if state["waiting"] and all(s.get("shown") for s in state["sessions"].values()):
            state["waiting"] = False
            try:
                _send(reply, True)
            except OSError:
                loop.stop()

    PeriodicCallback(poll, 50).start()
    loop.start()
    server.stop()
    return 0


def _page(doc, live: LiveServer, state: dict) -> None:
    """One browser tab: the figures, the state, a periodic read of the ring."""
    from bokeh.layouts import column, row
    from bokeh.models import ColumnDataSource, DataRange1d, Div, Range1d
    from bokeh.plotting import figure
    from cosim.exo import decode

    meta = live.meta
    keys = ["t", "qH_shoulder", "qH_elbow", "qM_shoulder", "qM_elbow", "F", "U_shoulder",
            "U_elbow", "Ufb_shoulder", "Ufb_elbow", "late_ms"]
    source = ColumnDataSource({k: [] for k in keys}, name="samples")
    x_end = meta.get("stop_time")
    common = dict(height=230, sizing_mode="stretch_width", tools="pan,wheel_zoom,box_zoom,"
                  "reset,save", x_axis_label="t [s]")
    angles = figure(title="joint angles: wearer q_H, arm q_M [rad]", **common)
    colours = {"shoulder": "#1f77b4", "elbow": "#d62728"}
    for j, c in colours.items():
        angles.line("t", f"qH_{j}", source=source, color=c, line_dash="dashed",
                    legend_label=f"q_H {j}")
        angles.line("t", f"qM_{j}", source=source, color=c, legend_label=f"q_M {j}")
    force = figure(title="interaction force |F_HM| = hypot(Fx, Fy) [N]", **common)
    force.line("t", "F", source=source, color="black", legend_label="|F_HM|")
    if meta.get("F_max") is not None:        # a line (not a Span): it sets the y range too
        t0, t1 = meta.get("start_time", 0.0), meta.get("stop_time") or 1.0
        force.line([t0, t1], [meta["F_max"]] * 2, color="red", line_dash="dashed", line_width=2,
                   legend_label=f"F_max = {meta['F_max']:g} N (the supervisor's limit, "
                                "ISO/TS 15066)")
    volts = figure(title="voltages [V]: controller U, fallback law U_fallback",
                   **common)
    for j, c in colours.items():
        volts.line("t", f"U_{j}", source=source, color=c, legend_label=f"U {j}")
        volts.line("t", f"Ufb_{j}", source=source, color=c, line_dash="dotted",
                   legend_label=f"U_fallback {j}")
    late = figure(title="lateness of the frames [ms] (the worst of each 10)",
                  **common)
    late.scatter("t", "late_ms", source=source, size=3, color="purple")
    t0 = meta.get("start_time", 0.0)
    if x_end and x_end - t0 <= FOLLOW_S:         # the whole run; a longer one: its last 20 s
        angles.x_range = Range1d(t0, x_end)
    else:
        angles.x_range = DataRange1d(follow="end", follow_interval=FOLLOW_S, range_padding=0)
    for f in (force, volts, late):
        f.x_range = angles.x_range
    for f in (angles, force, volts):
        f.legend.location = "top_left"
        f.legend.click_policy = "hide"
    header = Div(text=f"<h3>{html.escape(meta.get('title', 'run'))}</h3>", name="header")
    status = Div(text="running", name="status", styles={"font-size": "15px"})
    supervisor = Div(text="", name="supervisor", styles={"font-size": "15px"})
    counters = Div(text="", name="counters", styles={"font-size": "15px"})
    doc.add_root(column(header, row(status, supervisor, counters), angles, force, volts, late,
                        sizing_mode="stretch_width"))
    doc.title = f"live: {meta.get('title', 'run')}"
    me = {"since": 0, "shown": False}
    state["sessions"][doc] = me
    on_destroy = doc.on_session_destroyed

    def update():
        first, rows = live.ring.read(me["since"])
        if len(rows):
            me["since"] = first + len(rows)
            col = {n: rows[:, i] for i, n in enumerate(NAMES)}
            new = {k: col[k].tolist() for k in keys if k in col}
            new["F"] = [math.hypot(a, b) for a, b in zip(col["Fx"], col["Fy"])]
            source.stream(new, rollover=KEEP)
            last = rows[-1]
            supervisor.text = _supervisor_text(dict(zip(NAMES, last)), decode)
            over, missed = last[NAMES.index("overruns")], last[NAMES.index("missed")]
            counters.text = ("; ".join(p for p in (
                f"overruns {over:g}" if math.isfinite(over) else "",
                f"missed deadlines {missed:g}" if math.isfinite(missed) else "") if p)
                or "")
            if state["end"] is None:
                status.text = f"running: t = {last[0]:.3f} s"
        if state["end"] is not None and me["since"] >= live.ring.count and not me["shown"]:
            status.text = f"<b>run ended</b>: {html.escape(state['end'])}"
            me["shown"] = True

    doc.add_periodic_callback(update, REFRESH_MS)
    on_destroy(lambda ctx: state["sessions"].pop(doc, None))


def _supervisor_text(s: dict, decode) -> str:
    if not math.isfinite(s.get("tripped", math.nan)):
        return "no supervisor in the system"
    if s["tripped"] < 0.5:
        return "supervisor: ok (the controller drives)"
    joint = decode.joint_name(s["reason_joint"])
    return (f"<b style='color:red'>supervisor tripped</b> at t = {s['trip_time']:.4g} s: "
            f"{html.escape(decode.reason_name(s['reason']))}"
            + (f" ({joint})" if joint else "") +
            f"; drives: {html.escape(decode.mode_name(s['mode']))}")
