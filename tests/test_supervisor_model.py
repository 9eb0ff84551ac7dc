"""Tier 1: the safety supervisor's logic (supervisor_fmu/safetysupervisor_model.py): each check
trips with its code, joint and timing, the latch holds, a reset clears it only when healthy."""
import dataclasses
import math

import pytest

from conftest import ROOT

from supervisor_fmu import safetysupervisor_model as sm

H = 1e-3
P = sm.SupervisorParameters()


class Signals:
    """A healthy, consistent sample stream: the arm turning slowly, the load cell's force
    changing, T_HM = J^T(q_M) F_HM exactly, the current the exact solution of the armature
    model for the commanded (and applied) voltage, every signal changing every sample."""

    def __init__(self, p=P, q=(0.3, 0.8), dq=(0.5, -0.3)):
        self.p, self.k = p, 0
        self.q, self.dq0 = list(q), list(dq)
        self.dq = list(dq)
        self.i = [0.0, 0.0]
        self.applied = [0.0, 0.0]     # the voltage the plant applies over the next interval

    def command(self, k):
        return [2.0 + 0.01 * math.sin(k), -1.0 + 0.01 * math.cos(k)]

    def sample(self, **change):
        """The sample at t_k (keyword overrides by input name: a value or a function of the
        true value; ``U`` both joints' commands and ``applied`` the voltages the drives
        apply, each a list or a function of k), then advance the plant by one interval (the
        speed held over it)."""
        k = self.k
        self.dq = [w + 0.01 * math.sin(0.2 * k + j) for j, w in enumerate(self.dq0)]
        F = (40.0 + math.sin(0.1 * k), -20.0 + math.cos(0.1 * k), 0.5 + 0.1 * math.sin(0.3 * k))
        q1, q2 = self.q
        x = [0.0] * len(sm.INPUTS)
        x[sm.FX], x[sm.FY], x[sm.TZ] = F
        x[sm.Q1], x[sm.Q2] = q1, q2
        x[sm.DQ1], x[sm.DQ2] = self.dq
        U = change.pop("U", self.command)
        U = U(k) if callable(U) else U
        x[sm.U1], x[sm.U2] = U
        x[sm.I1], x[sm.I2] = self.i
        (r1, _), (r2, _) = sm.torque_residuals(self.p, x)      # residual of THM = 0
        x[sm.THM1], x[sm.THM2] = -r1, -r2
        names = [n for n, *_ in sm.INPUTS]
        applied = change.pop("applied", U)
        applied = applied(k) if callable(applied) else applied
        for name, value in change.items():
            x[names.index(name)] = value(x[names.index(name)]) if callable(value) else value
        # the plant over [t_k, t_k+1]: the exact armature solution at constant speed
        a = math.exp(-H * self.p.RA / self.p.LA)
        self.i = [a * i + (1 - a) * (u - self.p.Ke * w) / self.p.RA
                  for i, u, w in zip(self.i, applied, self.dq)]
        self.q = [q + w * H for q, w in zip(self.q, self.dq)]
        self.k += 1
        return k * H, x


def feed(sup, sig, n, **change):
    """``n`` samples into the supervisor; the outputs after each."""
    return [(t, sup.sample(t, x)) for t, x in (sig.sample(**change) for _ in range(n))]


def healthy(out):
    return (out.sto, out.tripped, out.trip_time, out.reason, out.reason_joint) == \
        (0.0, 0.0, -1.0, 0, 0)


def test_a_healthy_stream_never_trips():
    sup, sig = sm.Supervisor(P), Signals()
    assert all(healthy(o) for _, o in feed(sup, sig, 2000))


def test_the_outputs_before_the_first_sample_enable_the_drives():
    assert healthy(sm.initial_outputs()) and sm.initial_outputs().reals() == (0, 0, 0, -1)


@pytest.mark.parametrize("change, code, joint", [
    (dict(Fx=P.F_max + 1.0), sm.FORCE, 0),
    (dict(Fy=lambda v: -1.01 * P.F_max), sm.FORCE, 0),
    (dict(**{"shoulder.THM": P.shoulder_THM_max + 0.1}), sm.TORQUE, 1),
    (dict(**{"elbow.THM": -P.elbow_THM_max - 0.1}), sm.TORQUE, 2),
    (dict(**{"shoulder.qM": P.shoulder_q_max + 1e-6}), sm.RANGE, 1),
    (dict(**{"elbow.qM": P.elbow_q_min - 1e-6}), sm.RANGE, 2),
    (dict(**{"shoulder.dqM": -(P.shoulder_dq_max + 0.1)}), sm.SPEED, 1),
    (dict(**{"elbow.dqM": P.elbow_dq_max + 0.1}), sm.SPEED, 2),
    (dict(Tz=math.nan), sm.NON_FINITE, 0),
    (dict(**{"elbow.iA": math.inf}), sm.NON_FINITE, 2),
    (dict(**{"shoulder.U": -math.inf}), sm.NON_FINITE, 1),
    # finite values whose sum overflows: judged one by one, not refused as non-finite
    (dict(Fx=1e308, Fy=1e308), sm.FORCE, 0),
    (dict(**{"shoulder.THM": 1e308, "elbow.THM": 1e308}), sm.TORQUE, 1),
])
def test_an_out_of_range_or_non_finite_sample_trips_at_once(change, code, joint):
    """Detected at the sample that shows it (trip_time = that sample's time); the outputs of
    that sample, which hold from the next one on, are the safe state."""
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 50)
    t, out = feed(sup, sig, 1, **change)[0]
    assert (out.sto, out.tripped, out.trip_time, out.reason, out.reason_joint) == \
        (1.0, 1.0, t, code, joint), sm.REASON_NAMES[code]


def test_of_several_violations_at_one_sample_the_lowest_code_is_latched():
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 5)
    _, out = feed(sup, sig, 1, Fx=2 * P.F_max, **{"elbow.qM": 5.0, "shoulder.U": math.nan})[0]
    assert out.reason == sm.NON_FINITE


@pytest.mark.parametrize("signal, joint", [("shoulder.qM", 1), ("elbow.THM", 2), ("Fy", 0),
                                           ("elbow.iA", 2)])
def test_a_frozen_sensor_trips_after_frozen_samples_unchanged_intervals(signal, joint):
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 20)
    held = {}

    def hold(v):
        held.setdefault("v", v)
        return held["v"]

    outs = feed(sup, sig, P.frozen_samples + 2, **{signal: hold})
    # sample 0 of the hold is the last fresh value; after N more it was unchanged N intervals
    first = next(k for k, (_, o) in enumerate(outs) if o.tripped)
    assert first == P.frozen_samples
    assert (outs[first][1].reason, outs[first][1].reason_joint) == (sm.FROZEN, joint)
    assert outs[first][1].trip_time == outs[first][0]


def test_a_command_that_stops_changing_trips_on_its_age():
    """A hung board: the command bit-identical (and applied); tripped once it is older than
    age_max."""
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 20)
    frozen = sig.command(sig.k)
    outs = feed(sup, sig, 10, U=frozen)
    first = next(k for k, (_, o) in enumerate(outs) if o.tripped)
    # the command last changed at sample 0 of the hold: its age is k h at sample k
    assert first == round(P.age_max / H) + 1
    assert (outs[first][1].reason, outs[first][1].reason_joint) == (sm.AGE, 1)


def test_a_command_at_its_limit_trips_after_sat_time_max_not_on_its_age():
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 20)
    n = round(P.sat_time_max / H)
    outs = feed(sup, sig, n + 3, U=lambda k: [P.U_max, sig.command(k)[1]])
    first = next(k for k, (_, o) in enumerate(outs) if o.tripped)
    assert first == n + 1, "saturated for longer than sat_time_max, never an age violation"
    assert (outs[first][1].reason, outs[first][1].reason_joint) == (sm.SATURATED, 1)


def test_saturation_that_changes_sign_restarts_the_timer():
    p = dataclasses.replace(P, opp_samples=0)   # (S11) off: the commands oppose the stream's T_HM
    sup, sig = sm.Supervisor(p), Signals(p)
    feed(sup, sig, 5)
    n = round(P.sat_time_max / H)
    outs = (feed(sup, sig, n - 5, U=lambda k: [P.U_max, sig.command(k)[1]])
            + feed(sup, sig, n - 5, U=lambda k: [-P.U_max, sig.command(k)[1]]))
    assert not any(o.tripped for _, o in outs)


@pytest.mark.parametrize("signal, corrupt, joint", [
    ("elbow.THM", lambda v: v + 2.0, 2),            # bias
    ("shoulder.THM", lambda v: 2.0 * v, 1),         # gain x 2 (the shoulder carries 10 N.m)
])
def test_a_torque_sensor_that_disagrees_with_the_load_cell_trips(signal, corrupt, joint):
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 20)
    outs = feed(sup, sig, 5, **{signal: corrupt})
    first = next(k for k, (_, o) in enumerate(outs) if o.tripped)
    assert first == P.plausibility_samples - 1
    assert (outs[first][1].reason, outs[first][1].reason_joint) == (sm.THM_IMPLAUSIBLE, joint)


def test_a_torque_residual_within_the_tolerance_does_not_count():
    sup, sig = sm.Supervisor(P), Signals()
    outs = feed(sup, sig, 200, **{"shoulder.THM": lambda v: v + 0.9 * P.THM_tol})
    assert not any(o.tripped for _, o in outs)


def test_a_dead_motor_trips_on_the_armature_model():
    """The shoulder's drive gives no voltage (the armature shorted) while the controller asks
    for 2 V: the current no longer follows LA di/dt = U - RA i - Ke dq."""
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 20)
    outs = feed(sup, sig, 5, applied=lambda k: [0.0, sig.command(k)[1]])
    first = next(k for k, (_, o) in enumerate(outs) if o.tripped)
    # the first wrong current is seen one sample after the first wrong interval
    assert first == P.plausibility_samples
    assert (outs[first][1].reason, outs[first][1].reason_joint) == (sm.MOTOR_IMPLAUSIBLE, 1)


def test_the_safe_state_is_latched_and_the_first_reason_kept():
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 10)
    t0, out = feed(sup, sig, 1, Fx=2 * P.F_max)[0]
    later = feed(sup, sig, 100) + feed(sup, sig, 1, **{"elbow.qM": 9.0})
    assert all((o.sto, o.tripped, o.trip_time, o.reason) == (1.0, 1.0, t0, sm.FORCE)
               for _, o in later)


def with_reset(p, n):
    return dataclasses.replace(p, reset=n)


def test_a_reset_clears_the_latch_only_when_every_check_passes():
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 10)
    feed(sup, sig, 1, Fx=2 * P.F_max)
    sup.set_parameters(with_reset(P, 1))            # requested while the force is still high
    _, out = feed(sup, sig, 1, Fx=2 * P.F_max)[0]
    assert out.tripped and out.reason == sm.FORCE
    _, out = feed(sup, sig, 1)[0]                   # healthy again, but that reset was used up
    assert out.tripped
    sup.set_parameters(with_reset(P, 2))            # a new request at a healthy sample
    _, out = feed(sup, sig, 1)[0]
    assert healthy(out)
    t, out = feed(sup, sig, 1, **{"shoulder.qM": 9.0})[0]    # and it trips again afresh
    assert (out.tripped, out.reason, out.trip_time) == (1.0, sm.RANGE, t)


def test_a_reset_after_safe_torque_off_is_not_refused_by_the_braking_current():
    """While STO held the drives off the current followed the shorted armature, not the
    command: the motor check skips those intervals, so a healthy reset clears the latch."""
    sup, sig = sm.Supervisor(P), Signals()
    feed(sup, sig, 10)
    feed(sup, sig, 1, Fx=2 * P.F_max)
    feed(sup, sig, 20, applied=[0.0, 0.0])           # STO: nothing applied
    sup.set_parameters(with_reset(P, 1))
    _, out = feed(sup, sig, 1, applied=[0.0, 0.0])[0]
    assert healthy(out)


def test_monitor_only_reports_the_trip_without_torque_off():
    p = sm.SupervisorParameters(enforce=False)
    sup, sig = sm.Supervisor(p), Signals(p)
    feed(sup, sig, 10)
    t, out = feed(sup, sig, 1, Fx=2 * P.F_max)[0]
    assert (out.sto, out.tripped, out.trip_time, out.reason) == (0.0, 1.0, t, sm.FORCE)


def test_the_state_round_trips_through_json():
    import json
    a, sig = sm.Supervisor(P), Signals()
    feed(a, sig, 30)
    b = sm.Supervisor.from_json(P, json.loads(json.dumps(a.to_json())))
    samples = [sig.sample(**({"elbow.qM": 9.0} if k == 40 else {})) for k in range(60)]
    for t, x in samples:
        oa, ob = a.sample(t, x), b.sample(t, x)
        assert (oa.reals(), oa.reason, oa.reason_joint) == (ob.reals(), ob.reason, ob.reason_joint)
    assert a.to_json() == b.to_json()


@pytest.mark.parametrize("changes, match", [
    (dict(F_max=0.0), r"F_max = 0.0 N is not admissible: it must be > 0"),
    (dict(elbow_q_min=2.0), r"elbow.q_min = 2.0 rad and elbow.q_max = 1.6 rad are not a range"),
    (dict(frozen_samples=-1), r"frozen_samples = -1 samples is not admissible: it must be >= 0"),
    (dict(plausibility_samples=0), r"plausibility_samples = 0 samples is not admissible"),
    (dict(age_max=math.nan), r"age_max = nan is not finite"),
])
def test_inadmissible_parameters_are_refused(changes, match):
    with pytest.raises(sm.ParameterError, match=match):
        sm.Supervisor(sm.SupervisorParameters(**changes))


def test_flat_names_round_trip_and_unknown_ones_are_refused():
    flat = P.flat()
    assert "shoulder.q_min" in flat and "reset" in flat and "enforce" in flat
    assert sm.SupervisorParameters.from_flat(flat) == P
    with pytest.raises(sm.ParameterError, match="unknown supervisor parameter"):
        sm.SupervisorParameters.from_flat({"F_mx": 1.0})


def test_every_reason_code_is_documented_once():
    assert sorted(sm.REASONS) == list(range(12))
    readme = (ROOT / "supervisor_fmu" / "README.md").read_text()
    for code, (name, _) in sm.REASONS.items():
        assert f"| {code} | `{name}` |" in readme, f"reason {code} ({name}) not in the README"


def test_safe_state_time_needs_both_drives_off_and_the_current_down():
    t = [0.0, 0.001, 0.002, 0.003, 0.004]
    sto = ([0, 1, 1, 1, 1], [0, 1, 1, 1, 1])
    dq = ([1.0] * 5, [1.0] * 5)
    i = ([10.0, 10.0, 3.0, 0.4, 0.1], [5.0, 5.0, 1.0, 0.2, 0.0])
    assert sm.safe_state_time(t, sto, i, dq) == 0.003    # both <= 5 % of their value at STO
    i_braking = ([10.0, -2.0, -2.0, -2.0, -2.0], [5.0, 5.0, 0.2, 0.0, 0.0])
    assert sm.safe_state_time(t, sto, i_braking, dq) == 0.002   # braking counts as safe
    fb = ([0, 0, 1, 1, 1], [0, 0, 0, 0, 0])                     # shoulder on the fallback law
    assert sm.safe_state_time(t, ([0] * 5, sto[1]), i, dq, fallback=fb) == 0.003
    assert sm.safe_state_time(t, ([0] * 5, [0] * 5), i, dq, fallback=(fb[0], fb[0])) == 0.002
    assert sm.safe_state_time(t, ([0] * 5, [1] * 5), i, dq) is None    # one drive still on
