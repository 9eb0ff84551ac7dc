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
  detected at once: the step fails, naming the peer, the time and the reason.

When initialization ends the bridge pings the controller and refuses to run if no answer
comes within ``connect_timeout`` seconds (logged at fmi2Error; every doStep then fails): an
unreachable peer fails in bounded time.

Timing, as the in-process controller's (a digital controller's): ``doStep(t_k, h)`` sends the
inputs set at ``t_k`` and waits for the answer; the answer is output from ``t_(k+1)`` on. No
output depends directly on an input, so every master sees the same bridge whatever its
exchange order. Before the first step ``U = 0`` and the gains are NaN.
"""
import math
import socket
import time

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

import exobridge_protocol as proto

INPUTS = (("shoulder.THM", "interaction torque at the shoulder"),
          ("elbow.THM", "interaction torque at the elbow"),
          ("shoulder.TL", "shoulder motor torque"),
          ("elbow.TL", "elbow motor torque"))
GAINS = ("shoulder.Kp", "shoulder.Kd", "elbow.Kp", "elbow.Kd")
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


class UdpBridge(Fmi2Slave):
    """Bridge to an external controller over UDP, with a per-step deadline."""

    author = "exo-cosim testbed"
    description = ("Hardware-in-the-loop bridge: forwards the controller inputs to an external "
                   "controller over UDP (hil/PROTOCOL.md) and applies its voltages, with a "
                   "per-step deadline")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
        self.meta = {}
        self.host = "127.0.0.1"
        self.port = 50700
        self.deadline = 0.0005
        self.connect_timeout = 1.0
        self.hold_last = True
        self.max_consecutive_misses = 20
        self.U_max = 48.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        self._reg(String("host", start=self.host, description="address of the external "
                         "controller (IPv4 or name; loopback by default)", **par))
        self._reg(Integer("port", start=self.port, description="UDP port of the external "
                          "controller", **par), min=1, max=65535)
        self._reg(Real("deadline", start=self.deadline, description="wall-clock time to wait "
                       "for each answer [s]", **par), unit="s", min=0.0, max=MAX_DEADLINE)
        self._reg(Real("connect_timeout", start=self.connect_timeout, description="time to "
                       "wait for the ping answer when initialization ends [s]", **par),
                  unit="s", min=0.0, max=MAX_CONNECT_TIMEOUT)
        self.wall_deadline = 0.0
        self._reg(Real("wall_deadline", start=self.wall_deadline, description="time.monotonic() "
                       "value at which every wait of the bridge ends (0: none); the master "
                       "sets it from its time limit [s]", **par), unit="s", min=0.0)
        self._reg(Boolean("hold_last", start=self.hold_last, description="on a missed "
                          "deadline hold the last voltages (true) or apply zero (false)", **par))
        self._reg(Integer("max_consecutive_misses", start=self.max_consecutive_misses,
                          description="missed deadlines in a row after which the step fails",
                          **par), min=1)
        self._reg(Real("U_max", start=self.U_max, description="largest voltage accepted from "
                       "the controller [V]", **par), unit="V", min=0.0)
        self._in = [0.0] * 4
        for k, (name, text) in enumerate(INPUTS):
            self._reg(Real(name, start=0.0, causality=Fmi2Causality.input,
                           variability=Fmi2Variability.continuous, description=f"{text} [N.m]",
                           getter=lambda k=k: self._in[k],
                           setter=lambda v, k=k: self._set_input(k, v)), unit="N.m")
        self._U = [0.0, 0.0]
        self._gains = [math.nan] * 4
        for k, joint in enumerate(("shoulder", "elbow")):
            self._reg(Real(f"{joint}.U", causality=Fmi2Causality.output,
                           variability=Fmi2Variability.continuous,
                           description=f"{joint} motor voltage from the external controller [V]",
                           getter=lambda k=k: self._U[k]), unit="V", depends=[])
        for k, name in enumerate(GAINS):
            self._reg(Real(name, causality=Fmi2Causality.output,
                           variability=Fmi2Variability.continuous,
                           description=f"gain in use reported by the external controller "
                                       f"(NaN if it reports none) [{'1' if 'Kp' in name else 's'}]",
                           getter=lambda k=k: self._gains[k]),
                      unit="1" if "Kp" in name else "s", depends=[])
        self._count = {name: 0 for name, _ in COUNTERS}
        for name, text in COUNTERS:
            self._reg(Integer(name, causality=Fmi2Causality.output,
                              variability=Fmi2Variability.discrete, description=text,
                              getter=lambda name=name: self._count[name]), depends=[])
        self.rtt = 0.0
        self._reg(Real("rtt", causality=Fmi2Causality.output,
                       variability=Fmi2Variability.continuous,
                       description="round-trip time of the last answered request [s]",
                       getter=lambda: self.rtt), unit="s", depends=[])
        self._sock = None
        self._seq = 0
        self._time = 0.0
        self._last_h = 1e-3
        self._consecutive = 0
        self._failed = None
        self._reset_flag = proto.FLAG_RESET

    def _reg(self, var, unit=None, min=None, max=None, depends=None):
        self.register_variable(var, nested=False)
        self.meta[var.name] = dict(unit=unit, min=min, max=max, depends=depends)

    # ---------------------------------------------------------------- FMI callbacks
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def exit_initialization_mode(self):
        # refusals are logged at fmi2Error and fail every doStep (raising would be fmi2Fatal,
        # which aborts some hosts)
        try:
            self._connect()
        except (ValueError, ConnectionError) as err:
            self._failed = f"refused when initialization ended: {err}"
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)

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
        full = time.perf_counter() + self.connect_timeout
        end = self._wall_end(full)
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
                self._sock.settimeout(remaining)
                try:
                    kind, _, seq, _, _ = proto.unpack_reply(self._sock.recv(256))
                except socket.timeout:
                    break
                except ConnectionRefusedError:   # no peer yet: wait for the next ping, no spin
                    time.sleep(max(0.0, next_ping - time.perf_counter()))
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
        if self._failed is not None:
            return self._fail(f"the bridge failed earlier and stays failed ({self._failed})")
        for (name, _), value in zip(INPUTS, self._in):
            if not math.isfinite(value):
                return self._fail(f"input {name} = {value!r} N.m is not finite at "
                                  f"t = {current_time:.6g} s; the step was rejected")
        self._time = float(current_time)
        self._exchange()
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
    def _set_input(self, k, value):
        self._in[k] = float(value)

    def _exchange(self):
        """Send the inputs of this point and take the controller's answer (once per doStep).

        Never raises: a peer found gone sets the failure that doStep reports, and the held
        voltages stay meanwhile.
        """
        if self._sock is None or self._failed is not None:
            return self._U
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        seq = self._seq
        t0 = time.perf_counter()
        end = self._wall_end(t0 + self.deadline)   # past the run's time limit: no wait
        try:
            self._sock.send(proto.pack_request(seq, self._time, self._last_h, *self._in,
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
            if not all(math.isfinite(u) and abs(u) <= self.U_max for u in U):
                self._count["malformed_packets"] += 1
                continue
            self.rtt = time.perf_counter() - t0
            self._U[:] = U
            self._gains[:] = gains
            self._consecutive = 0
            return self._U

    def _missed(self):
        self._count["missed_deadlines"] += 1
        self._consecutive += 1
        if not self.hold_last:
            self._U[:] = [0.0, 0.0]
        if self._consecutive >= self.max_consecutive_misses:
            self._failed = (f"no valid answer from the external controller at "
                            f"{self.host}:{self.port} for {self._consecutive} steps in a row "
                            f"(deadline {self.deadline:g} s), at t = {self._time:.6g} s; "
                            "it is taken to be gone")
        return self._U

    def _gone(self, why):
        self._failed = (f"the external controller at {self.host}:{self.port} is gone at "
                        f"t = {self._time:.6g} s: {why}")
        if not self.hold_last:
            self._U[:] = [0.0, 0.0]
        return self._U

    def _fail(self, message):
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False

    def _get_fmu_state(self):
        raise NotImplementedError("the bridge cannot roll back the external controller")
