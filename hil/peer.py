"""Stand-in for the controller board: our fuzzy-PD law served behind the UDP protocol.

    .venv/bin/python hil/peer.py [--host 127.0.0.1] [--port 50700] [--pd]
                                 [--set NAME=VALUE ...] [--latency-steps N]
                                 [--rt-priority P|off] [--rt-policy fifo|rr] [--cpu N]
                                 [--no-mlock] [--quiet] [--die-after N]

It answers each request (hil/PROTOCOL.md) with the voltages of ``controller_fmu``'s law,
exactly as the FuzzyPDController FMU computes them, so that a run through the bridge equals a
run with the in-process controller when no deadline is missed. Semantics a board must follow:

* a request for a new communication point ``t`` first commits the previous point (its inputs,
  over the request's ``h``: the step size that led from it to ``t``), then answers
  ``U = law(inputs, state)``;
* a request for the same ``t`` with a new sequence number (inputs set again) answers from the
  uncommitted state: nothing is committed twice;
* a request with the sequence number already answered is a duplicate: the cached answer is
  sent again, nothing is recomputed;
* the reset flag (first request of a run) starts from the initial state;
* a malformed datagram is dropped (counted), never answered: also a well-formed request with
  a NaN or infinite ``t``, ``h`` or input, or one for a new point with ``h <= 0`` (nothing of
  the state changes);
* finite inputs the law overflows on (``U`` or ``dT_HM/dt`` not finite) are answered with
  status bit 1, controller fault, and ``U = 0`` (counted in ``faults``; the state unchanged);
* ``--latency-steps N`` makes a slower board: the answer to the request of point ``k`` carries
  the voltages computed for point ``k - N`` (0 V and NaN gains for the first ``N``), in time
  and with the request's own sequence number: the loop gets ``N`` more steps of delay and the
  bridge counts nothing.

While it serves, the peer runs at real-time priority as the master's ``--realtime`` loop does
(cosim/core/rtsched.py): SCHED_FIFO 50 unless ``--rt-priority P|off`` / ``--rt-policy`` say otherwise,
memory locked (``mlockall``; ``--no-mlock``), on ``--cpu N`` if given, with garbage collection
limited to the objects made while serving (``gc.freeze``). Where that is refused it serves at
normal priority after one warning line. The startup line says what it obtained.

Stops on SIGINT/SIGTERM (the real-time class dropped first) and prints its counters. Bad
options (a port outside 1..65535, ``--latency-steps`` beyond 1000, ...): one line, exit 2. ``--die-after N`` closes its port after answering N requests, as a
board that dies mid-run (for tests: after a known number of steps, whatever the machine's
speed).
"""
from __future__ import annotations

import argparse
import collections
import gc
import math
import signal
import socket
import sys

from cosim import startup

startup.guard(__name__, "peer.py")   # a Ctrl-C while importing: one line, 130
from controller_fmu import fuzzypd_model as law
from cosim.core import expr, rtsched
from cosim.core.errors import ConfigurationError
from hil.bridge_fmu import exobridge_protocol as proto


#: the longest delay a board may play [steps]: a second at 1 kHz
MAX_LATENCY_STEPS = 1000


class BoardController:
    """The board's side of the protocol around the pure control law."""

    def __init__(self, params, latency_steps: int = 0):
        if int(latency_steps) != latency_steps or not 0 <= latency_steps <= MAX_LATENCY_STEPS:
            raise ValueError(f"latency_steps = {latency_steps!r} must be a whole number in "
                             f"0..{MAX_LATENCY_STEPS}")
        self.params = params
        self.latency_steps = int(latency_steps)
        self.counters = dict(requests=0, duplicates=0, malformed=0, faults=0, pings=0)
        self.reset()

    def reset(self):
        self.state = law.initial_state()
        self.point = None        # (t, THM, TL) of the uncommitted point
        self.last_seq = None
        self.last_reply = None
        nothing = (0.0, 0.0, (float("nan"),) * 4, 0)
        self.pipeline = collections.deque([nothing] * self.latency_steps)

    def handle(self, data: bytes):
        """The reply datagram for ``data``, or None when nothing is to be sent."""
        try:
            kind, flags, seq, t, h, (THM1, THM2, TL1, TL2) = proto.unpack_request(data)
        except proto.ProtocolError:
            self.counters["malformed"] += 1
            return None
        if kind == proto.PING:
            self.counters["pings"] += 1
            return proto.pack_reply(seq, 0.0, 0.0, kind=proto.PONG)
        reset = flags & proto.FLAG_RESET
        duplicate = not reset and seq == self.last_seq
        commit = not (reset or duplicate) and self.point is not None and t > self.point[0]
        if not math.isfinite(t + h + THM1 + THM2 + TL1 + TL2) or (commit and not h > 0.0):
            self.counters["malformed"] += 1   # NaN, inf, no step to a new point: dropped,
            return None                       # nothing changed
        self.counters["requests"] += 1
        if reset:
            self.reset()
        elif duplicate:
            self.counters["duplicates"] += 1
            return self.last_reply
        THM, TL = (THM1, THM2), (TL1, TL2)
        state = self.state
        try:
            if commit:
                _, THM0, TL0 = self.point     # commit the previous point with the step size
                state = law.advance(self.params, state, THM0, TL0, h)     # that led here
            ev = law.output(self.params, state, THM, TL)
            finite = math.isfinite(ev.U[0] + ev.U[1] + ev.dTHM[0] + ev.dTHM[1])
        except ValueError:                    # the fuzzy inference given a NaN
            finite = False
        if not finite:       # finite inputs so large that the law overflows: a fault answer,
            self.counters["faults"] += 1      # the drive off, the state as it was
            return proto.pack_reply(seq, 0.0, 0.0, status=proto.STATUS_FAULT)
        self.state, self.point = state, (t, THM, TL)
        status = proto.STATUS_SATURATED if any(ev.saturated) else 0
        gains = (ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1])
        self.pipeline.append((ev.U[0], ev.U[1], gains, status))
        U1, U2, gains, status = self.pipeline.popleft()
        self.last_seq = seq
        self.last_reply = proto.pack_reply(seq, U1, U2, gains, status=status)
        return self.last_reply


def parameters(pd: bool, settings) -> "law.ControllerParameters":
    """The law's parameters: the FMU's defaults, ``fuzzy = false`` with ``--pd``, then ``--set``."""
    values = {"fuzzy": False} if pd else {}
    for item in settings:
        name, sep, value = item.partition("=")
        if not sep:
            raise law.ParameterError(f"--set {item!r}: expected NAME=VALUE, e.g. "
                                     "shoulder.Kp_star=30")
        if name == "fuzzy":
            word = value.strip().lower()
            if word not in ("1", "true", "yes", "0", "false", "no"):
                raise law.ParameterError(f"--set fuzzy: {expr.shown(value)} is not true or "
                                         "false")
            values[name] = word in ("1", "true", "yes")
        else:
            try:
                values[name] = expr.evaluate(value)
            except ValueError as err:
                raise law.ParameterError(f"--set {name}: {err}") from None
    p = law.ControllerParameters.from_flat(values)
    p.validate()
    return p


def serve(sock: socket.socket, board: BoardController, stop=lambda: False) -> None:
    """Answer datagrams until ``stop()`` (checked at least every 0.2 s) or the socket closes."""
    sock.settimeout(0.2)
    while not stop():
        try:
            data, addr = sock.recvfrom(256)
        except socket.timeout:
            continue
        except OSError:
            return
        reply = board.handle(data)
        if reply is not None:
            try:
                sock.sendto(reply, addr)
            except OSError:          # a sender that cannot be answered (port 0, gone): the
                pass                 # board serves on, as a board would


def serve_realtime(sock, board, scheduling: rtsched.Request, stop=lambda: False, warn=None,
                   ready=None) -> dict:
    """:func:`serve` holding ``scheduling`` (a :class:`cosim.core.rtsched.Request`) while it serves,
    dropped on every way out; ``ready(obtained)`` is called once it holds it. Returns what was
    obtained (as the kernel reported it)."""
    gc.collect()
    gc.freeze()          # collections while serving look only at the objects made since
    try:
        with rtsched.Hold(scheduling, warn, prefix="peer") as obtained:
            if ready is not None:
                ready(obtained)
            serve(sock, board, stop)
    finally:
        gc.unfreeze()
    return obtained


def _whole(lo: int, hi: int | None = None):
    """An argparse type: a whole number in ``lo..hi`` (no upper bound if ``hi`` is None)."""
    def whole(text):
        try:
            n = int(text)
        except ValueError:
            n = None
        if n is None or n < lo or (hi is not None and n > hi):
            span = f"in {lo}..{hi}" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"{expr.shown(text)} is not a whole number {span}")
        return n
    return whole


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit status 2
        print(f"peer: error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def main(argv=None) -> int:
    ap = _Parser(prog="peer", description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=_whole(1, 65535), default=50700,
                    help="UDP port to serve on (default 50700)")
    ap.add_argument("--pd", action="store_true", help="conventional PD (fuzzy = false)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="controller parameter by its FMI name, e.g. shoulder.Kp_star=30")
    ap.add_argument("--latency-steps", type=_whole(0, MAX_LATENCY_STEPS), default=0, metavar="N",
                    help="answer each request with the voltages of N requests earlier (a slower "
                         "board: N more steps of delay in the loop; default 0)")
    ap.add_argument("--rt-priority", metavar="P|off", default=str(rtsched.DEFAULT_PRIORITY),
                    help="SCHED_FIFO/RR priority 1..99 while serving (default "
                         f"{rtsched.DEFAULT_PRIORITY}), or off")
    ap.add_argument("--rt-policy", choices=tuple(rtsched.POLICIES), default="fifo")
    ap.add_argument("--cpu", metavar="N", help="serve on CPU N (a list 0,1 or range 0-1 too)")
    ap.add_argument("--no-mlock", action="store_true", help="do not lock memory (mlockall)")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--die-after", type=_whole(0), default=0, metavar="N",
                    help="close the port after answering N requests (a board dying mid-run)")
    args = ap.parse_args(argv)
    try:
        scheduling = rtsched.Request(priority=rtsched.parse_priority(args.rt_priority),
                                     policy=args.rt_policy, lock_memory=not args.no_mlock,
                                     cpus=rtsched.parse_cpus(args.cpu) if args.cpu else None)
        board = BoardController(parameters(args.pd, args.set), args.latency_steps)
    except (law.ParameterError, ConfigurationError, ValueError) as err:
        print(f"peer: error: {err}", file=sys.stderr)
        return 2
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((args.host, args.port))
    except OSError as err:
        print(f"peer: cannot listen on {args.host}:{args.port}: {err.strerror}", file=sys.stderr)
        return 2
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))

    def ready(obtained):
        if not args.quiet:
            print(f"peer: serving the {'PD' if args.pd else 'fuzzy-PD'} law on "
                  f"{args.host}:{args.port} ({rtsched.describe(obtained)})", flush=True)

    try:
        die = args.die_after
        serve_realtime(sock, board, scheduling, ready=ready,
                       stop=lambda: bool(stopping) or 0 < die <= board.counters["requests"])
    finally:
        sock.close()
    if not args.quiet:
        print("peer: " + ", ".join(f"{k} {v}" for k, v in board.counters.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
