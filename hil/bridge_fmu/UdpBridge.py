"""UdpBridge: a controller-contract FMU that forwards each step to an external controller over UDP.

The hardware-in-the-loop stand-in for FuzzyPDController (docs/MODEL.md section 4): same inputs
(``shoulder.THM``, ``elbow.THM``, ``shoulder.TL``, ``elbow.TL``) and the two ``U`` outputs. At
each communication point the bridge sends the inputs to the controller at ``host:port`` (wire
protocol: hil/PROTOCOL.md, ``exobridge_protocol``) and waits at most ``deadline`` seconds of
wall-clock time for the answer with the same sequence number:

* a valid answer in time: ``U`` is the controller's;
* a missed deadline: ``U`` holds its last value (``hold_last = true``) or goes to a safe zero,
  and ``missed_deadlines`` counts it; after ``max_consecutive_misses`` misses in a row the step
  fails: the controller is taken to be gone;
* malformed datagrams (size, CRC, magic, version, type, non-finite or out-of-range ``U``) are
  dropped and counted in ``malformed_packets``; answers with another sequence number
  (duplicated, reordered, late) are dropped and counted in ``stale_packets``;
* a controller whose port is closed (ICMP port unreachable on loopback: the process died) is
  detected at once: the step fails, naming the peer, the time and the reason;
* an answer with status bit 1 (controller fault: it could not compute ``U`` from the inputs,
  e.g. inputs so large that its law overflows) fails the step, naming the inputs sent; ``U``
  goes to zero.

When initialization ends the bridge pings the controller and refuses to run if no answer
comes within ``connect_timeout`` seconds (logged at fmi2Error; every doStep then fails): an
unreachable peer fails in bounded time. SIGINT or SIGTERM (Ctrl-C) ends that wait at once,
with the same refusal saying so (:class:`_Interrupts`).

Timing, as the in-process controller's (a digital controller's): ``doStep(t_k, h)`` sends the
inputs set at ``t_k`` and waits for the answer; the answer is output from ``t_(k+1)`` on. No
output depends directly on an input, so every master sees the same bridge whatever its
exchange order. Before the first step ``U = 0`` and the gains are NaN.
"""
import math
import os
import select
import signal
import socket
import threading
import time

import exobridge_protocol as proto
import exobridge_slave_base as base
from pythonfmu import Boolean, Integer, String

_INF = math.inf
_isfinite = math.isfinite

INPUTS = (("shoulder.THM", "N.m", "interaction torque at the shoulder"),
          ("elbow.THM", "N.m", "interaction torque at the elbow"),
          ("shoulder.TL", "N.m", "shoulder motor torque"),
          ("elbow.TL", "N.m", "elbow motor torque"))
#: the voltages and the gains the controller reports, in value-reference order
OUTPUTS = (("shoulder.U", "V", "shoulder motor voltage from the external controller"),
           ("elbow.U", "V", "elbow motor voltage from the external controller"),
           *((name, "1" if "Kp" in name else "s", "gain in use reported by the external "
              "controller (NaN if it reports none)")
             for name in ("shoulder.Kp", "shoulder.Kd", "elbow.Kp", "elbow.Kd")))
#: the largest waits accepted [s]: a minute for the handshake, a second per step
MAX_CONNECT_TIMEOUT = 60.0
MAX_DEADLINE = 1.0
#: the handshake pings this often [s] (hil/PROTOCOL.md 1)
PING_PERIOD = 0.05
COUNTERS = (("missed_deadlines", "steps whose answer did not come within the deadline"),
            ("stale_packets", "answers dropped for a sequence number not the current one "
                              "(duplicated, reordered or late)"),
            ("malformed_packets", "datagrams dropped as malformed (size, CRC, magic, version, "
                                  "type, non-finite or out-of-range U)"))
#: the Real parameters, read into attributes of the same names when initialization ends
REAL_PARAMETERS = ("deadline", "connect_timeout", "wall_deadline", "U_max")


class _Interrupts:
    """While the handshake waits: SIGINT or SIGTERM ends the wait at once (``caught``: the
    signal's name). The master's handler only sets a flag it reads between steps, and the wait
    runs inside ``fmi2ExitInitializationMode``; so the signal is seen here through the wakeup
    fd (``signal.set_wakeup_fd``: Python's C-level handler writes each signal's number to it),
    which the wait selects on beside the socket. In the main thread only (the one that may set
    it); elsewhere ``fd`` is None and the wait is the plain one. The previous wakeup fd is put
    back on the way out and given the bytes read meanwhile."""

    WATCHED = {int(signal.SIGINT): "SIGINT", int(signal.SIGTERM): "SIGTERM"}

    def __init__(self):
        self.fd = None
        self.caught = None
        self._pair = ()
        self._old = -1
        self._seen = b""

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        r, w = socket.socketpair()
        r.setblocking(False)
        w.setblocking(False)
        try:
            self._old = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
        except (ValueError, OSError):
            r.close()
            w.close()
            return self
        self._pair, self.fd = (r, w), r
        return self

    def check(self):
        """The name of a watched signal received since the last check, else None."""
        try:
            data = self.fd.recv(64)
        except (BlockingIOError, InterruptedError):
            return self.caught
        self._seen += data
        for number in data:
            if number in self.WATCHED:
                self.caught = self.caught or self.WATCHED[number]
        return self.caught

    def __exit__(self, *exc):
        if not self._pair:
            return False
        signal.set_wakeup_fd(self._old)
        if self._old != -1 and self._seen:
            try:
                os.write(self._old, self._seen)
            except OSError:
                pass
        for sock in self._pair:
            sock.close()
        return False


class UdpBridge(base.SlaveBase):
    """Bridge to an external controller over UDP, with a per-step deadline."""

    description = ("Hardware-in-the-loop bridge: forwards the controller inputs to an external "
                   "controller over UDP (hil/PROTOCOL.md) and applies its voltages, with a "
                   "per-step deadline")
    refusals = (ValueError, ConnectionError)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.host = "127.0.0.1"
        self.port = 50700
        self.hold_last = True
        self.max_consecutive_misses = 20
        par = dict(causality=base.PARAMETER, variability=base.FIXED)
        self._register(String("host", start=self.host, description="address of the external "
                              "controller (IPv4 or name; loopback by default)", **par))
        self._register(Integer("port", start=self.port, description="UDP port of the external "
                               "controller", **par), min=1, max=65535)
        real = dict(causality=base.PARAMETER, variability=base.FIXED, unit="s", min=0.0)
        vr = self._real_vr = {}       # the Real parameters' value references
        vr["deadline"] = self._add_real(
            "deadline", 0.0005, description="wall-clock time to wait for each answer [s]",
            max=MAX_DEADLINE, **real)
        vr["connect_timeout"] = self._add_real(
            "connect_timeout", 1.0, description="time to wait for the ping answer when "
            "initialization ends [s]", max=MAX_CONNECT_TIMEOUT, **real)
        vr["wall_deadline"] = self._add_real(
            "wall_deadline", 0.0, description="time.monotonic() value at which every wait of "
            "the bridge ends (0: none); the master sets it from its time limit [s]", **real)
        self._register(Boolean("hold_last", start=self.hold_last, description="on a missed "
                               "deadline hold the last voltages (true) or apply zero (false)",
                               **par))
        self._register(Integer("max_consecutive_misses", start=self.max_consecutive_misses,
                               description="missed deadlines in a row after which the step "
                               "fails", **par), min=1)
        vr["U_max"] = self._add_real("U_max", 48.0, "V", "largest voltage accepted from the "
                                     "controller [V]", min=0.0, **par)
        self._add_inputs(INPUTS)
        self._add_outputs(OUTPUTS)
        o = self._out_slice.start
        self._v[o + 2:o + 6] = [math.nan] * 4      # no gains reported yet
        self._count = {name: 0 for name, _ in COUNTERS}
        for name, text in COUNTERS:
            self._register(Integer(name, causality=base.OUTPUT, variability=base.DISCRETE,
                                   description=text,
                                   getter=lambda name=name: self._count[name]), depends=())
        self._rtt_vr = self._add_real("rtt", 0.0, "s", "round-trip time of the last answered "
                                      "request", base.OUTPUT, base.CONTINUOUS, depends=())
        self._sock = None
        self._seq = 0
        self._last_h = 1e-3
        self._consecutive = 0
        self._reset_flag = proto.FLAG_RESET

    # ---------------------------------------------------------------- FMI callbacks
    def _start(self):
        v = self._v
        for name in REAL_PARAMETERS:
            setattr(self, name, v[self._real_vr[name]])
        self._connect()

    def _connect(self):
        for name in ("deadline", "connect_timeout", "U_max", "wall_deadline"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"parameter {name} = {value!r} must be finite and >= 0")
        for name, high in (("deadline", MAX_DEADLINE), ("connect_timeout", MAX_CONNECT_TIMEOUT)):
            if getattr(self, name) > high:
                raise ValueError(f"parameter {name} = {getattr(self, name)!r} s is more than "
                                 f"{high:g} s")
        if not 1 <= int(self.port) <= 65535:
            raise ValueError(f"parameter port = {self.port} must be in 1..65535")
        if int(self.max_consecutive_misses) < 1:
            raise ValueError(f"parameter max_consecutive_misses = {self.max_consecutive_misses} "
                             "must be >= 1")
        try:
            addr = socket.getaddrinfo(self.host, int(self.port), socket.AF_INET,
                                      socket.SOCK_DGRAM)[0][4]
        except socket.gaierror as err:
            raise ConnectionError(f"cannot resolve controller host {self.host!r}: {err}; set "
                                  "parameter host to an address or name") from None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(addr)
        self._ping(addr)

    def _wall_end(self, end):
        """``end`` (a perf_counter value), brought forward to :attr:`wall_deadline`."""
        if self.wall_deadline > 0.0:
            return min(end, time.perf_counter() + (self.wall_deadline - time.monotonic()))
        return end

    def _ping(self, addr):
        with _Interrupts() as interrupts:
            try:
                self._handshake(addr, interrupts)
            except KeyboardInterrupt:      # a master that left SIGINT to Python's default
                interrupts.caught = "SIGINT"
            if interrupts.caught:
                self._sock.close()
                self._sock = None
                raise ConnectionError(
                    f"interrupted ({interrupts.caught}) while waiting for the external "
                    f"controller at {addr[0]}:{addr[1]}; the handshake was stopped")

    def _handshake(self, addr, interrupts):
        """Ping until the pong (hil/PROTOCOL.md 1), at most connect_timeout; return at once
        when ``interrupts`` catches a signal."""
        full = time.perf_counter() + self.connect_timeout
        end = self._wall_end(full)
        watched = () if interrupts.fd is None else (interrupts.fd,)
        while True:
            next_ping = min(time.perf_counter() + PING_PERIOD, end)
            try:
                self._sock.send(proto.pack_request(0, self._time, 0.0, 0, 0, 0, 0,
                                                   kind=proto.PING))
            except ConnectionRefusedError:
                pass
            while True:
                remaining = next_ping - time.perf_counter()
                if remaining <= 0:
                    break
                ready = select.select((self._sock, *watched), (), (), remaining)[0]
                if watched and watched[0] in ready and interrupts.check():
                    return
                if self._sock not in ready:
                    continue
                try:
                    kind, _, seq, _, _ = proto.unpack_reply(self._sock.recv(256))
                except ConnectionRefusedError:   # no peer yet: wait for the next ping, no spin
                    ready = select.select(watched, (), (),
                                          max(0.0, next_ping - time.perf_counter()))[0]
                    if ready and interrupts.check():
                        return
                    break
                except proto.ProtocolError:
                    self._count["malformed_packets"] += 1
                    continue
                if kind == proto.PONG and seq == 0:
                    return
            if time.perf_counter() >= end:
                self._sock.close()
                self._sock = None
                if end < full:
                    raise ConnectionError(
                        f"no answer from the external controller at {addr[0]}:{addr[1]} "
                        "before the run's time limit (wall_deadline); start the peer "
                        "(python -m hil.peer) or set parameters host/port")
                raise ConnectionError(
                    f"no answer from the external controller at {addr[0]}:{addr[1]} within "
                    f"connect_timeout = {self.connect_timeout:g} s; start the peer "
                    "(python -m hil.peer) or set parameters host/port")

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        inputs = self._v[self._in_slice]
        if not (_isfinite(sum(inputs)) or self._inputs_finite(INPUTS, inputs, current_time)):
            return False
        self._time = float(current_time)
        self._exchange(inputs)
        if self._failed is not None:
            return self._fail(self._failed)
        self._last_h = float(step_size)   # the step that ends at the next point
        self._time = current_time + step_size
        return True

    def terminate(self):
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # ---------------------------------------------------------------- the exchange
    def _exchange(self, inputs):
        """Send the inputs of this point and take the controller's answer (once per doStep).

        Never raises: a peer found gone sets the failure that doStep reports, and the held
        voltages stay meanwhile.
        """
        if self._sock is None or self._failed is not None:
            return
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        seq = self._seq
        t0 = time.perf_counter()
        end = self._wall_end(t0 + self.deadline)   # past the run's time limit: no wait
        try:
            self._sock.send(proto.pack_request(seq, self._time, self._last_h, *inputs,
                                               flags=self._reset_flag))
        except ConnectionRefusedError:
            return self._gone("connection refused")
        self._reset_flag = 0
        while True:
            remaining = end - time.perf_counter()
            if remaining <= 0.0:
                return self._missed()
            self._sock.settimeout(remaining)
            try:
                data = self._sock.recv(256)
            except socket.timeout:
                return self._missed()
            except ConnectionRefusedError:
                return self._gone("its port is closed (connection refused)")
            try:
                kind, status, rseq, U, gains = proto.unpack_reply(data)
            except proto.ProtocolError:
                self._count["malformed_packets"] += 1
                continue
            if kind != proto.REPLY:          # a pong now: wrong type (PROTOCOL.md 4)
                self._count["malformed_packets"] += 1
                continue
            if rseq != seq:
                self._count["stale_packets"] += 1
                continue
            if status & proto.STATUS_FAULT:  # the controller could not compute U: stop
                return self._faulted(inputs)
            if not all(math.isfinite(u) and abs(u) <= self.U_max for u in U):
                self._count["malformed_packets"] += 1
                continue
            v, o = self._v, self._out_slice.start
            v[self._rtt_vr] = time.perf_counter() - t0
            v[o:o + 2] = U
            v[o + 2:o + 6] = gains
            self._consecutive = 0
            return

    def _missed(self):
        self._count["missed_deadlines"] += 1
        self._consecutive += 1
        if not self.hold_last:
            o = self._out_slice.start
            self._v[o:o + 2] = (0.0, 0.0)
        if self._consecutive >= self.max_consecutive_misses:
            self._failed = (f"no valid answer from the external controller at "
                            f"{self.host}:{self.port} for {self._consecutive} steps in a row "
                            f"(deadline {self.deadline:g} s), at t = {self._time:.6g} s; "
                            "it is taken to be gone")

    def _faulted(self, inputs):
        sent = self._values_text(INPUTS, inputs)
        self._failed = (f"the external controller at {self.host}:{self.port} reports a fault "
                        f"at t = {self._time:.6g} s (reply status bit 1): it could not compute "
                        f"U from the inputs sent ({sent}); check what feeds them")
        o = self._out_slice.start            # the drive off and no gains, as the in-process
        self._v[o:o + 6] = (0.0, 0.0, math.nan, math.nan, math.nan, math.nan)   # controller's

    def _gone(self, why):
        self._failed = (f"the external controller at {self.host}:{self.port} is gone at "
                        f"t = {self._time:.6g} s: {why}")
        if not self.hold_last:
            o = self._out_slice.start
            self._v[o:o + 2] = (0.0, 0.0)

    def _get_fmu_state(self):
        raise NotImplementedError("the bridge cannot roll back the external controller")
