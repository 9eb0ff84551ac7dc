"""A fake clock for the tests of timing logic: no test depends on how fast the machine is."""
import select
import socket
import time

_real_monotonic = time.monotonic        # the real clock, for the hang guard of patient()


class FakeClock:
    """perf_counter advances by ``tick`` per reading (a spin iteration); sleep(d) by d plus
    ``oversleep``; ``work(s)`` is the time the exchange takes. ``monotonic`` is the same
    clock."""

    def __init__(self, tick=1e-6, oversleep=5e-5):
        self.now, self.tick, self.oversleep = 100.0, tick, oversleep
        self.sleeps, self.readings = [], 0

    def perf_counter(self):
        self.now += self.tick
        self.readings += 1
        return self.now

    monotonic = perf_counter

    def sleep(self, d):
        assert d >= 0
        self.sleeps.append(d)
        self.now += d + self.oversleep

    def work(self, s):
        self.now += s


def patch_time(monkeypatch, clock: FakeClock, ready=None) -> FakeClock:
    """``time.perf_counter``, ``monotonic`` and ``sleep`` of this process (an FMU's Python
    code in it too) on ``clock``; a socket's ``recv`` that times out advances it by the
    socket's timeout (what the wait would have lasted), after a real wait of 1 ms at most,
    and so does a ``select.select`` that times out.

    ``ready()`` -- when given, a wait only times out once it says that nothing more will come
    (a scripted peer has answered everything sent to it), and then only if nothing is queued:
    whether an answer makes its deadline no longer depends on how loaded the machine is."""
    monkeypatch.setattr(time, "perf_counter", clock.perf_counter)
    monkeypatch.setattr(time, "monotonic", clock.monotonic)
    monkeypatch.setattr(time, "sleep", clock.sleep)
    real_recv, real_settimeout = socket.socket.recv, socket.socket.settimeout
    timeouts = {}

    def settimeout(sock, value):
        timeouts[id(sock)] = value
        real_settimeout(sock, None if value is None else min(value, 1e-3))

    def recv(sock, *args):
        while True:
            try:
                return real_recv(sock, *args)
            except socket.timeout:
                if ready is None or ready():
                    break
        if ready is not None:            # everything sent to us is queued by now
            real_settimeout(sock, 0.0)
            try:
                return real_recv(sock, *args)
            except BlockingIOError:
                pass
            finally:
                real_settimeout(sock, min(timeouts.get(id(sock)) or 1e-3, 1e-3))
        clock.work(timeouts.get(id(sock)) or 0.0)
        raise socket.timeout("timed out")

    real_select = select.select

    def fake_select(rlist, wlist, xlist, timeout=None):
        """``select.select`` on the clock: ready descriptors at once; a wait that times out
        (after real waits of 1 ms at most, and with ``ready``, only once it says nothing
        more will come) advances the clock by the timeout."""
        if timeout is None:
            return real_select(rlist, wlist, xlist)
        while True:
            got = real_select(rlist, wlist, xlist, min(timeout, 1e-3))
            if any(got):
                return got
            if ready is None or ready():
                break
        if ready is not None:
            got = real_select(rlist, wlist, xlist, 0.0)
            if any(got):
                return got
        clock.work(timeout)
        return got

    monkeypatch.setattr(socket.socket, "settimeout", settimeout)
    monkeypatch.setattr(socket.socket, "recv", recv)
    monkeypatch.setattr(select, "select", fake_select)
    return clock


def patient(monkeypatch, guard: float = 300.0) -> FakeClock:
    """:func:`patch_time` for a run against a peer in another process (``hil/peer.py``), when
    the test is about what is exchanged, not about when: a wait for the peer's answer does
    not time out while the peer is alive, however loaded the machine (so no deadline is
    missed because the peer was not scheduled in time); only after ``guard`` seconds of
    real time (a hang guard: a peer that never answers) do the waits time out again."""
    start = _real_monotonic()
    return patch_time(monkeypatch, FakeClock(),
                      ready=lambda: _real_monotonic() - start > guard)
