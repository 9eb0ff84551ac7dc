"""Hardware-in-the-loop path: the wire protocol, the board stand-in and the UdpBridge FMU.

The bridge is driven through FMPy against (a) the real peer program (hil/peer.py) in its own
process and (b) a scripted fake board in a thread that misbehaves on purpose.
"""
import math
import os
import socket
import sys
import threading

import pytest

from conftest import ROOT, extracted_fmu
import fmi_helpers
from fake_clock import FakeClock, patch_time, patient
from fmi_helpers import FmiLog, SlaveRun, free_port

from controller_fmu import fuzzypd_model as law
from fmpy.fmi1 import FMICallException
from hil import peer as peer_program
from hil.bridge_fmu import exobridge_protocol as proto

H = 1e-3
INPUTS = ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")


def torque_sequence(n):
    """A plausible sequence of measured torques (N.m) for open-loop drives of the bridge."""
    return [(2.0 * math.sin(7.0 * k * H), 0.7 * math.cos(5.0 * k * H),
             1.5 * math.sin(3.0 * k * H), -0.4 * math.sin(11.0 * k * H)) for k in range(n)]


# ------------------------------------------------------------------ protocol and board
def test_protocol_round_trip_and_layout():
    data = proto.pack_request(7, 0.25, 1e-3, 1.0, -2.0, 3.0, -4.0, flags=proto.FLAG_RESET)
    assert len(data) == 64 and data[:4] == b"EXO1"
    assert proto.unpack_request(data) == (proto.REQUEST, 1, 7, 0.25, 1e-3, (1.0, -2.0, 3.0, -4.0))
    reply = proto.pack_reply(7, 12.5, -3.0, (1, 2, 3, 4), status=proto.STATUS_SATURATED)
    assert proto.unpack_reply(reply) == (proto.REPLY, 1, 7, (12.5, -3.0), (1.0, 2.0, 3.0, 4.0))


@pytest.mark.parametrize("mangle, match", [
    (lambda d: d[:40], r"40 bytes, expected 64"),
    (lambda d: d[:10] + bytes([d[10] ^ 1]) + d[11:], r"CRC mismatch"),
    (lambda d: proto._seal(b"EXO2" + d[4:-4]), r"bad magic"),
    (lambda d: proto._seal(d[:4] + bytes([9]) + d[5:-4]), r"protocol version 9"),
    (lambda d: proto._seal(d[:5] + bytes([proto.REPLY]) + d[6:-4]), r"type 2 is not a request"),
])
def test_protocol_rejects_malformed_datagrams(mangle, match):
    data = proto.pack_request(1, 0.0, 1e-3, 0, 0, 0, 0)
    with pytest.raises(proto.ProtocolError, match=match):
        proto.unpack_request(mangle(data))


def test_board_commits_each_point_once_and_answers_duplicates_from_cache():
    params = law.ControllerParameters()
    board = peer_program.BoardController(params)
    state = law.initial_state()
    seq = 0
    for k, (a, b, c, d) in enumerate(torque_sequence(50)):
        seq += 1
        reply = board.handle(proto.pack_request(seq, k * H, H, a, b, c, d,
                                                flags=proto.FLAG_RESET if k == 0 else 0))
        ev = law.output(params, state, (a, b), (c, d))
        assert proto.unpack_reply(reply)[3] == ev.U
        assert board.handle(proto.pack_request(seq, k * H, H, a, b, c, d)) == reply  # duplicate
        if k % 10 == 3:   # inputs set again at the same point: answered, not committed twice
            seq += 1
            again = board.handle(proto.pack_request(seq, k * H, H, a, b, c, d))
            assert proto.unpack_reply(again)[3] == ev.U
        state = law.advance(params, state, (a, b), (c, d), H)
    assert board.counters["duplicates"] == 50



@pytest.mark.parametrize("latency", [1, 3])
def test_a_late_board_answers_each_point_with_the_voltages_of_n_points_earlier(latency):
    params = law.ControllerParameters()
    board = peer_program.BoardController(params, latency_steps=latency)
    prompt = peer_program.BoardController(params)
    answers, late = [], []
    for k, (a, b, c, d) in enumerate(torque_sequence(30)):
        req = proto.pack_request(k + 1, k * H, H, a, b, c, d,
                                 flags=proto.FLAG_RESET if k == 0 else 0)
        answers.append(proto.unpack_reply(prompt.handle(req)))
        kind, _, seq, U, gains = proto.unpack_reply(board.handle(req))
        assert kind == proto.REPLY and seq == k + 1       # in time, its own sequence number
        late.append((U, gains))
    for k in range(latency):
        assert late[k][0] == (0.0, 0.0) and all(math.isnan(g) for g in late[k][1])
    for k in range(latency, 30):
        assert late[k] == (answers[k - latency][3], answers[k - latency][4])


def test_a_board_latency_must_be_a_whole_number_of_steps():
    with pytest.raises(ValueError, match=r"latency_steps = -1 must be a whole number in "
                                         r"0\.\.1000"):
        peer_program.BoardController(law.ControllerParameters(), latency_steps=-1)


def answers(board, requests):
    """The board's replies to ``(seq, t, h, THM1, THM2, TL1, TL2)`` requests, unpacked (None:
    not answered)."""
    out = []
    for k, (seq, t, h, *inputs) in enumerate(requests):
        reply = board.handle(proto.pack_request(seq, t, h, *inputs,
                                                flags=proto.FLAG_RESET if k == 0 else 0))
        out.append(None if reply is None else proto.unpack_reply(reply))
    return out


@pytest.mark.parametrize("bad", [
    (math.nan, 0.0, 0.0, 0.0), (0.0, math.inf, 0.0, 0.0), (0.0, 0.0, -math.inf, 0.0),
    (0.0, 0.0, 0.0, math.nan)])
def test_a_board_drops_and_counts_non_finite_inputs_and_keeps_its_state(bad):
    """Issue 24, case 5: a well-formed request (valid CRC) with NaN or inf inputs killed the
    peer (NonFiniteInputError from law.advance at the next point). It is malformed: dropped,
    counted, nothing committed; the next requests are answered as if it never came."""
    good = [(k + 1, k * H, H, *x) for k, x in enumerate(torque_sequence(6))]
    bad_request = (3, 2 * H, H, *bad)        # seq 3 at t_2, then seq 4 sets t_2 again
    clean = answers(peer_program.BoardController(law.ControllerParameters()), good)
    board = peer_program.BoardController(law.ControllerParameters())
    got = answers(board, good[:2] + [bad_request, (4, 2 * H, H, *good[2][3:])] + [
        (seq + 1, t, h, *x) for seq, t, h, *x in good[3:]])
    assert got[2] is None
    assert [a[3] for a in got[:2] + got[3:]] == [a[3] for a in clean]
    assert board.counters == dict(requests=6, duplicates=0, malformed=1, faults=0, pings=0)


def test_a_board_drops_a_request_for_a_new_point_without_a_step_or_time():
    board = peer_program.BoardController(law.ControllerParameters())
    got = answers(board, [(1, 0.0, 0.0, 1, 0, 0, 0), (2, H, 0.0, 1, 0, 0, 0),
                          (3, H, -H, 1, 0, 0, 0), (4, math.nan, H, 1, 0, 0, 0),
                          (5, H, math.inf, 1, 0, 0, 0), (6, H, H, 1, 0, 0, 0)])
    assert got[0] is not None and got[1:5] == [None] * 4 and got[5][0] == proto.REPLY
    assert board.counters["malformed"] == 4 and board.counters["requests"] == 2


def test_a_board_answers_inputs_that_overflow_its_law_with_a_fault():
    """Finite inputs so large that the law overflows (dT_HM/dt = inf): the answer says
    controller fault (status bit 1) with the drive off, and the state stays as it was."""
    board = peer_program.BoardController(law.ControllerParameters())
    got = answers(board, [(1, 0.0, 0.0, 0, 0, 0, 0), (2, H, H, 1e306, 0, 0, 0),
                          (3, H, H, 1.0, 0, 0, 0)])
    kind, status, seq, U, gains = got[1]
    assert (kind, status, seq, U) == (proto.REPLY, proto.STATUS_FAULT, 2, (0.0, 0.0))
    state = law.advance(law.ControllerParameters(), law.initial_state(), (0, 0), (0, 0), H)
    assert got[2][3] == law.output(law.ControllerParameters(), state, (1.0, 0), (0, 0)).U
    assert board.counters["faults"] == 1


def test_the_peer_program_survives_a_non_finite_datagram_and_counts_it():
    """Through a real UDP socket to hil/peer.py in its own process: the NaN request gets no
    answer (the pong sent after it is the first datagram back), the peer serves on, and its
    counters say so when it stops."""
    import signal
    import subprocess
    from conftest import start_peer
    port, proc = start_peer("--rt-priority", "off")
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(30.0)                  # a hang guard only: the answers come at once
            s.connect(("127.0.0.1", port))
            s.send(proto.pack_request(1, 0.0, 0.0, math.nan, 0, 0, 0, flags=proto.FLAG_RESET))
            s.send(proto.pack_request(0, 0.0, 0.0, 0, 0, 0, 0, kind=proto.PING))
            assert proto.unpack_reply(s.recv(256))[:3] == (proto.PONG, 0, 0)
            s.send(proto.pack_request(2, 0.0, 0.0, 0.5, 0, 0, 0, flags=proto.FLAG_RESET))
            kind, _, seq, U, _ = proto.unpack_reply(s.recv(256))
            assert (kind, seq) == (proto.REPLY, 2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0 and "Traceback" not in err, err
    assert out.splitlines()[-1] == "peer: requests 1, duplicates 0, malformed 1, faults 0, pings 1"

# ------------------------------------------------------------------ the bridge FMU
bridge = extracted_fmu("UdpBridge")


class BridgeRun(SlaveRun):
    def __init__(self, fmu, port, log=None, **params):
        super().__init__(fmu, "controller", log, INPUTS)
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self.s.setInteger([fmu.vr["port"]], [port])
        for name, value in params.items():
            if isinstance(value, bool):
                self.s.setBoolean([fmu.vr[name]], [value])
            elif isinstance(value, int):
                self.s.setInteger([fmu.vr[name]], [value])
            else:
                self.s.setReal([fmu.vr[name]], [value])
        self.s.exitInitializationMode()
        self.vU = [fmu.vr["shoulder.U"], fmu.vr["elbow.U"]]
        self.U = self.s.getReal(self.vU)
        assert self.U == [0.0, 0.0], "the bridge outputs 0 V before its first answer"

    def step(self, inputs):
        """Set the inputs at t_k and step: the answer to them is the output at t_(k+1)."""
        self.s.setReal(self.vin, list(inputs))
        assert self.s.getReal(self.vU) == self.U, "an output followed an input before doStep"
        self.s.doStep(self.k * H, H)
        self.k += 1
        self.U = self.s.getReal(self.vU)
        return self.U

    def counters(self):
        names = ("missed_deadlines", "stale_packets", "malformed_packets")
        return dict(zip(names, self.s.getInteger([self.fmu.vr[n] for n in names])))


@pytest.mark.fmu
@pytest.mark.parametrize("deadline", [0.5, 1e-5])
def test_bridge_against_the_peer_equals_the_in_process_law(bridge, peer, monkeypatch, deadline):
    """On the patient clock no answer misses its deadline, however loaded the machine: not
    even one of 10 us (what the tests with ``patient`` rely on: every wait of the bridge is on
    the clock it patches; on the real clock most 10 us deadlines are missed)."""
    port, _ = peer
    patient(monkeypatch)
    run = BridgeRun(bridge, port, deadline=deadline)
    params, state = law.ControllerParameters(), law.initial_state()
    try:
        for THM1, THM2, TL1, TL2 in torque_sequence(400):
            U = run.step((THM1, THM2, TL1, TL2))
            ev = law.output(params, state, (THM1, THM2), (TL1, TL2))
            assert tuple(U) == ev.U, f"step {run.k}: bridge {U} != law {ev.U}"
            state = law.advance(params, state, (THM1, THM2), (TL1, TL2), H)
        assert run.counters() == dict(missed_deadlines=0, stale_packets=0, malformed_packets=0)
    finally:
        run.close()


@pytest.mark.fmu
def test_a_peer_that_dies_is_detected_within_one_deadline(bridge, peer, monkeypatch):
    port, proc = peer
    log = FmiLog()
    run = BridgeRun(bridge, port, log=log, deadline=0.2)
    try:
        for inputs in torque_sequence(20):
            run.step(inputs)
        proc.kill()
        proc.wait()
        clock = patch_time(monkeypatch, FakeClock())      # the bridge's waits, counted
        t0 = clock.now
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            run.step((0.1, 0.1, 0.0, 0.0))
        assert clock.now - t0 < 0.2                       # within its one deadline
        assert "is gone at t = 0.02 s" in log.text() and "connection refused" in log.text()
    finally:
        monkeypatch.undo()
        run.close()


@pytest.mark.fmu
def test_an_unreachable_peer_fails_initialization_in_bounded_time(bridge, monkeypatch):
    log = FmiLog()
    s = bridge.slave("controller", log)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setInteger([bridge.vr["port"]], [free_port()])
        s.setReal([bridge.vr["connect_timeout"]], [0.3])
        clock = patch_time(monkeypatch, FakeClock())      # its pings and waits, counted
        t0 = clock.now
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with "
                                                   "status 3"):
            s.exitInitializationMode()          # refused: fmi2Error, never hangs
        monkeypatch.undo()
        # it gave up when its whole connect_timeout had passed on its clock, not later
        assert 0.3 <= clock.now - t0 < 0.3 + 1e-3
        assert "no answer from the external controller at 127.0.0.1:" in log.text()
        assert "within connect_timeout = 0.3 s" in log.text()
        assert any(st == 3 for _, st, _ in log.messages)
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
            s.doStep(0.0, H)                    # FMI's error state: refused
    finally:
        s.freeInstance()


class FakeBoard(threading.Thread):
    """A board that answers pings, then follows a script: seq -> list of (late, datagram).
    A late datagram goes out just before the board's answers to the next request, that is
    after the bridge gave up waiting for it.

    Used with :meth:`lockstep`: the bridge's clock is fake and its wait for an answer ends
    as a missed deadline only once the board has served every datagram the bridge sent and
    nothing is queued, so the script, not the machine's load, decides what is late."""

    def __init__(self, script):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.script = script
        self.running = True
        self.served = self.sent = 0       # datagrams from the bridge: served, sent to it
        self.held = []

    def lockstep(self, monkeypatch):
        real_send = socket.socket.send

        def send(sock, data, *args):      # the bridge's requests and pings (connected)
            self.sent += 1
            return real_send(sock, data, *args)

        monkeypatch.setattr(socket.socket, "send", send)
        patch_time(monkeypatch, FakeClock(), ready=lambda: self.served >= self.sent)
        return self

    def run(self):
        while self.running:
            try:
                data, addr = self.sock.recvfrom(256)
            except socket.timeout:
                continue
            except OSError:
                return
            kind, _, seq, _, _, _ = proto.unpack_request(data)
            if kind == proto.PING:
                self.sock.sendto(proto.pack_reply(seq, 0, 0, kind=proto.PONG), addr)
            else:
                for datagram in self.held:
                    self.sock.sendto(datagram, addr)
                self.held = []
                for late, datagram in self.script(seq):
                    if late:
                        self.held.append(datagram)
                    else:
                        self.sock.sendto(datagram, addr)
            self.served += 1

    def stop(self):
        self.running = False
        self.join(1.0)
        self.sock.close()


def good(seq, U=(1.0, -1.0)):
    return proto.pack_reply(seq, U[0], U[1])


def misbehaving(seq):
    """Step 1 good, then one fault kind per step; the good answer after the fault if any."""
    if seq == 1:
        return [(0, good(1, (5.0, -5.0)))]
    fault = (seq - 2) % 7
    if fault == 0:            # short datagram, then the real answer
        return [(0, good(seq)[:30]), (0, good(seq, (2.0, 2.0)))]
    if fault == 1:            # bad CRC
        bad = bytearray(good(seq))
        bad[20] ^= 0xFF
        return [(0, bytes(bad)), (0, good(seq, (3.0, 3.0)))]
    if fault == 2:            # duplicated answer
        return [(0, good(seq, (4.0, 4.0))), (0, good(seq, (4.0, 4.0)))]
    if fault == 3:            # reordered: an old answer first
        return [(0, good(seq - 1, (99.0, 99.0))), (0, good(seq, (6.0, 6.0)))]
    if fault == 4:            # late: after the deadline -> a miss (and a stale packet later)
        return [(True, good(seq, (7.0, 7.0)))]
    if fault == 5:            # out-of-range voltage
        return [(0, good(seq, (1e6, 0.0))), (0, good(seq, (8.0, 8.0)))]
    return []                 # silence: a miss


@pytest.mark.fmu
@pytest.mark.parametrize("hold_last", [True, False])
def test_bad_packets_are_rejected_and_counted_while_the_plant_stays_safe(bridge, hold_last,
                                                                        monkeypatch):
    board = FakeBoard(misbehaving).lockstep(monkeypatch)
    board.start()
    run = BridgeRun(bridge, board.port, deadline=0.01, hold_last=hold_last)
    try:
        U = [run.step((0.0, 0.0, 0.0, 0.0)) for _ in range(15)]     # seq 1..15: two rounds
    finally:
        run.close()
        board.stop()
    assert U[0] == [5.0, -5.0]
    assert U[1] == [2.0, 2.0] and U[2] == [3.0, 3.0] and U[3] == [4.0, 4.0]
    assert U[4] == [6.0, 6.0], "the reordered old answer must not be applied"
    assert U[5] == ([6.0, 6.0] if hold_last else [0.0, 0.0]), "late: hold or zero"
    assert U[6] == [8.0, 8.0], "the out-of-range answer must be dropped"
    assert U[7] == ([8.0, 8.0] if hold_last else [0.0, 0.0]), "silence: hold or zero"
    assert all(abs(u) <= 48.0 for pair in U for u in pair), "a voltage beyond U_max was applied"


@pytest.mark.fmu
def test_counters_of_rejected_packets(bridge, monkeypatch):
    board = FakeBoard(misbehaving).lockstep(monkeypatch)
    board.start()
    run = BridgeRun(bridge, board.port, deadline=0.01)
    try:
        for _ in range(8):                 # seq 1..8: one of each fault kind
            run.step((0.0, 0.0, 0.0, 0.0))
        run.step((0.0, 0.0, 0.0, 0.0))     # seq 9: short datagram + good
        counters = run.counters()
    finally:
        run.close()
        board.stop()
    # malformed: short (seq 2), bad CRC (seq 3), out of range (seq 7), short (seq 9)
    # stale: duplicate (seq 4), reordered (seq 5), late answer of seq 6 read at seq 7
    # missed: late (seq 6), silence (seq 8)
    assert counters == dict(missed_deadlines=2, stale_packets=3, malformed_packets=4)


@pytest.mark.fmu
def test_a_silent_peer_ends_the_run_after_max_consecutive_misses(bridge, monkeypatch):
    board = FakeBoard(lambda seq: [(0, good(seq))] if seq < 5 else []).lockstep(monkeypatch)
    board.start()
    log = FmiLog()
    run = BridgeRun(bridge, board.port, log=log, deadline=0.005, max_consecutive_misses=3)
    try:
        with pytest.raises(FMICallException):
            for _ in range(20):
                run.step((0.0, 0.0, 0.0, 0.0))
        assert run.k == 6      # steps 5, 6, 7 missed; the third fails its doStep
        assert "for 3 steps in a row" in log.text()
    finally:
        run.close()
        board.stop()


@pytest.mark.fmu
def test_non_finite_input_is_not_sent_and_fails_the_step(bridge, peer, monkeypatch):
    port, _ = peer
    patient(monkeypatch)                  # no answer misses its deadline under load
    log = FmiLog()
    run = BridgeRun(bridge, port, log=log, deadline=0.5)
    try:
        run.step((0.1, 0.1, 0, 0))
        with pytest.raises(FMICallException):
            run.step((math.nan, 0.1, 0, 0))
        assert "input shoulder.THM = nan N.m is not finite" in log.text()
    finally:
        run.close()


@pytest.mark.fmu
def test_a_peer_answering_a_fault_fails_the_step_naming_the_inputs(bridge, peer, monkeypatch):
    """Inputs the peer's law overflows on (finite, so the bridge sends them): the peer
    answers controller fault, and the bridge fails the step saying so, the drive off."""
    port, _ = peer
    patient(monkeypatch)                  # no answer misses its deadline under load
    log = FmiLog()
    run = BridgeRun(bridge, port, log=log, deadline=0.5)
    try:
        run.step((0.0, 0.0, 0.0, 0.0))
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            run.step((1e306, 0.0, 0.0, 0.0))
        assert run.s.getReal(run.vU) == [0.0, 0.0]
        assert ("reports a fault at t = 0.001 s (reply status bit 1): it could not compute U "
                "from the inputs sent (shoulder.THM = 1e+306 N.m, elbow.THM = 0.0 N.m, "
                "shoulder.TL = 0.0 N.m, elbow.TL = 0.0 N.m); check what feeds them"
                in log.text()), log.text()
        assert sum(run.counters().values()) == 0, "a fault answer is neither malformed nor late"
    finally:
        run.close()


@pytest.mark.fmu
def test_a_bridge_refuses_max_consecutive_misses_below_one(bridge, peer):
    port, _ = peer
    log = FmiLog()
    s = bridge.slave("controller", log)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setInteger([bridge.vr["port"], bridge.vr["max_consecutive_misses"]], [port, 0])
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            s.exitInitializationMode()
        assert "parameter max_consecutive_misses = 0 must be >= 1" in log.text()
    finally:
        s.freeInstance()


def pong_then_good(seq):
    """A pong (wrong type during a request: malformed, hil/PROTOCOL.md 4), then the answer."""
    return [(0, proto.pack_reply(seq, 0, 0, kind=proto.PONG)), (0, good(seq, (2.5, -2.5)))]


@pytest.mark.fmu
def test_a_pong_answering_a_request_is_counted_as_malformed_not_stale(bridge, monkeypatch):
    board = FakeBoard(pong_then_good).lockstep(monkeypatch)
    board.start()
    run = BridgeRun(bridge, board.port, deadline=0.05)
    try:
        U = [run.step((0.0, 0.0, 0.0, 0.0)) for _ in range(3)]
        counters = run.counters()
    finally:
        run.close()
        board.stop()
    assert U == [[2.5, -2.5]] * 3
    assert counters == dict(missed_deadlines=0, stale_packets=0, malformed_packets=3)


# ------------------------------------------------------------------ the peer's scheduling
@fmi_helpers.needs_rt()
def test_the_peer_serves_at_real_time_priority_and_drops_it_when_it_stops():
    from cosim.core import rtsched
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    seen, ready = [], []

    def stop():           # called by the serving loop: read the policy from inside it
        seen.append((os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
                     os.sched_getparam(0).sched_priority))
        return True
    try:
        got = peer_program.serve_realtime(sock, peer_program.BoardController(
            law.ControllerParameters()), rtsched.Request(priority=44, policy="rr"), stop=stop,
            ready=ready.append)
    finally:
        sock.close()
    assert seen == [(os.SCHED_RR, 44)]
    assert ready == [got] and got["policy"] == "SCHED_RR" and got["memory_locked_kb"] > 0
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert rtsched.current()["memory_locked_kb"] == 0


@pytest.mark.parametrize("args, match", [
    (["--rt-priority", "0"], r"^peer: error: --rt-priority 0: a real-time priority is a whole "
                             r"number 1\.\.99 \(higher runs first\), or 'off'$"),
    (["--rt-priority", "100"], r"^peer: error: --rt-priority 100: a real-time priority"),
    (["--cpu", "BEYOND"], r"^peer: error: --cpu BEYOND: CPU BEYOND is not one this process may "
                          r"run on \(CPUs here: "),
    (["--rt-policy", "deadline"], r"^peer: error: argument --rt-policy: invalid choice: "
                                  r"'deadline'"),
    # issue 24, case 10: --port 70000 was an OverflowError traceback
    (["--port", "70000"], r"^peer: error: argument --port: '70000' is not a whole number in "
                          r"1\.\.65535 \(see --help\)$"),
    (["--port", "0"], r"^peer: error: argument --port: '0' is not a whole number in 1\.\.65535"),
    (["--latency-steps", "100000000000"], r"^peer: error: argument --latency-steps: "
                                          r"'100000000000' is not a whole number in 0\.\.1000"),
    (["--die-after", "-5"], r"^peer: error: argument --die-after: '-5' is not a whole number "
                            r">= 0 \(see --help\)$"),
    (["--set", "fuzzy=maybe"], r"^peer: error: --set fuzzy: 'maybe' is not true or false$"),
    (["--set", "T_f=" + "+".join(["1"] * 3000)], r"^peer: error: --set T_f: '1\+1.*'\.\.\. "
                                                r"\(5999 characters\) is longer than the 200"),
    (["--cpu", "0-99999999999"], r"^peer: error: --cpu 0-99999999999: a range of more than "
                                 r"1024 CPUs"),
])
def test_bad_peer_options_are_refused_in_one_line(capsys, monkeypatch, args, match):
    import re
    beyond = str(max(os.sched_getaffinity(0)) + 1)      # --cpu 7 on a 2-core machine
    monkeypatch.setattr(peer_program, "serve_realtime",   # accepted: fail, do not serve
                        lambda *a, **k: pytest.fail(f"{args} were accepted"))
    try:                  # argparse's own errors exit, ours return the status
        status = peer_program.main([a.replace("BEYOND", beyond) for a in args])
    except SystemExit as stop:
        status = stop.code
    assert status == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and re.search(match.replace("BEYOND", beyond), err[0]), err


def test_a_peer_refused_real_time_scheduling_warns_once_and_serves():
    import subprocess
    import unprivileged
    port = free_port()
    proc = subprocess.Popen(unprivileged.command(sys.executable, str(ROOT / "hil" / "peer.py"),
                                                 "--port", port),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert f"serving the fuzzy-PD law on 127.0.0.1:{port} (SCHED_OTHER (normal priority), " \
               "memory not locked, CPUs" in line, line
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(10.0)
            s.sendto(proto.pack_request(0, 0.0, 0.0, 0, 0, 0, 0, kind=proto.PING),
                     ("127.0.0.1", port))
            assert proto.unpack_reply(s.recv(256))[0] == proto.PONG
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("peer: warning: real-time scheduling refused:")
    assert "RLIMIT_RTPRIO 0" in lines[0] and "limits.conf" in lines[0]
