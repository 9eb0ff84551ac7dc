"""Stand-in for the controller board: our fuzzy-PD law served behind the UDP protocol.

    .venv/bin/python hil/peer.py [--host 127.0.0.1] [--port 50700] [--pd]
                                 [--set NAME=VALUE ...] [--quiet] [--die-after N]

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
* a malformed datagram is dropped (counted), never answered.

Stops on SIGINT/SIGTERM and prints its counters. ``--die-after N`` closes its port after
answering N requests, as a board that dies mid-run (for tests: after a known number of steps,
whatever the machine's speed).
"""
from __future__ import annotations

import argparse
import signal
import socket
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for folder in ("controller_fmu", "hil/bridge_fmu"):
    if str(ROOT / folder) not in sys.path:
        sys.path.insert(0, str(ROOT / folder))

import exobridge_protocol as proto  # noqa: E402
import fuzzypd_model as law  # noqa: E402


class BoardController:
    """The board's side of the protocol around the pure control law."""

    def __init__(self, params):
        self.params = params
        self.counters = dict(requests=0, duplicates=0, malformed=0, pings=0)
        self.reset()

    def reset(self):
        self.state = law.initial_state()
        self.point = None        # (t, THM, TL) of the uncommitted point
        self.last_seq = None
        self.last_reply = None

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
        self.counters["requests"] += 1
        if flags & proto.FLAG_RESET:
            self.reset()
        elif seq == self.last_seq:
            self.counters["duplicates"] += 1
            return self.last_reply
        THM, TL = (THM1, THM2), (TL1, TL2)
        if self.point is not None and t > self.point[0]:
            _, THM0, TL0 = self.point         # commit the previous point with the step size
            self.state = law.advance(self.params, self.state, THM0, TL0, h)   # that led here
        self.point = (t, THM, TL)
        try:
            ev = law.output(self.params, self.state, THM, TL)
        except law.NonFiniteInputError:
            self.counters["malformed"] += 1
            return None
        status = proto.STATUS_SATURATED if any(ev.saturated) else 0
        gains = (ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1])
        self.last_seq = seq
        self.last_reply = proto.pack_reply(seq, ev.U[0], ev.U[1], gains, status=status)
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
            values[name] = value.strip().lower() in ("1", "true", "yes")
        else:
            try:
                values[name] = float(value)
            except ValueError:
                raise law.ParameterError(f"--set {name}: {value!r} is not a number") from None
    p = law.ControllerParameters.from_flat(values)
    p.validate()
    return p


def serve(sock: socket.socket, board: BoardController, stop=lambda: False) -> None:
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
            sock.sendto(reply, addr)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=50700)
    ap.add_argument("--pd", action="store_true", help="conventional PD (fuzzy = false)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="controller parameter by its FMI name, e.g. shoulder.Kp_star=30")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--die-after", type=int, default=0, metavar="N",
                    help="close the port after answering N requests (a board dying mid-run)")
    args = ap.parse_args(argv)
    try:
        board = BoardController(parameters(args.pd, args.set))
    except (law.ParameterError, ValueError) as err:
        print(f"peer: {err}", file=sys.stderr)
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
    if not args.quiet:
        print(f"peer: serving the {'PD' if args.pd else 'fuzzy-PD'} law on "
              f"{args.host}:{args.port}", flush=True)
    die = args.die_after
    serve(sock, board, stop=lambda: bool(stopping) or 0 < die <= board.counters["requests"])
    sock.close()
    if not args.quiet:
        print("peer: " + ", ".join(f"{k} {v}" for k, v in board.counters.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
