"""``--live``: the feed and the server of one run, set up before its first step."""
from __future__ import annotations

import math

from cosim.core.errors import ConfigurationError

from .feed import LiveFeed, Ring, SIGNALS, Tee

__all__ = ["LiveView", "parse_bind", "DEFAULT_BIND", "force_limit"]

#: where ``--live`` serves unless ``--live-bind HOST:PORT`` says otherwise: this machine only
DEFAULT_BIND = ("127.0.0.1", 5006)
#: every ``EVERY``-th communication point is shown (100 samples a second at 1 ms)
EVERY = 10


def parse_bind(text: str, option: str = "--live-bind"):
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) as ``(host, port)``; one line if malformed."""
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigurationError(f"{option} {text!r}: give HOST:PORT with a port in 1..65535, "
                                 "e.g. 127.0.0.1:5006 (this machine only) or 0.0.0.0:5006 "
                                 "(every network interface)")
    return host, int(port)


def force_limit(master):
    """The supervisor's F_max [N] in this run (its setting, else the model description's
    start value), or None without a supervisor."""
    sup = master.system.components.get("supervisor")
    if sup is None or "F_max" not in sup.variables:
        return None
    value = master.parameters.get("supervisor", {}).get("F_max")
    if value is None:
        value = sup.variables["F_max"].start
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def ended_text(m: dict) -> str:
    """One line of how a run ended, from its metrics.json."""
    parts = [f"{m.get('ended', '?')}: {m.get('steps', 0)} steps"]
    if "overruns" in m:
        late = m.get("lateness_ms", {})
        parts.append(f"{m['overruns']} overruns, lateness p99 {late.get('p99', math.nan):.3f} ms"
                     f", max {late.get('max', math.nan):.3f} ms")
    if "failure" in m:
        parts.append(str(m["failure"].get("text", "")))
    return "; ".join(parts)


class LiveView:
    """The live view of ``master``'s run on ``host:port``: :attr:`sink` is the feed to hand
    the master's rows to (with the results writer: :class:`cosim.live.feed.Tee`), :attr:`url`
    where it is served. Refuses (ConfigurationError) an address it cannot serve on."""

    def __init__(self, master, host: str, port: int, title: str):
        from .server import LiveServer
        exp = master.experiment
        self.ring = Ring(len(SIGNALS))
        self.sink = LiveFeed(master.columns, EVERY, self.ring, pacer=lambda: master.pacer,
                             overruns=lambda: float(getattr(master.on_overrun, "count",
                                                            math.nan)))
        meta = dict(title=title, F_max=force_limit(master), start_time=exp.start_time,
                    stop_time=exp.stop_time, realtime=master.realtime)
        try:
            self.server = LiveServer(self.ring, host, port, meta)
        except OSError as err:
            raise ConfigurationError(f"--live: {err}; give another address with --live-bind "
                                     "HOST:PORT") from None
        self.url = self.server.url

    def tee(self, writer):
        """The sink of the run: ``writer`` first, then the feed."""
        return Tee(writer, self.sink)

    def end(self, m: dict) -> None:
        """Show how the run ended (``m``: its metrics.json) on the open pages; waits until
        they show it, a few seconds at most."""
        self.server.end(ended_text(m))

    def close(self) -> None:
        self.server.close()
