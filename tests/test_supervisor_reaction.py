"""Tier 1: the supervisor's check S11 and its reaction to a trip (supervisor_fmu/README.md
sections 3 and 5), on the consistent sample stream of test_supervisor_model.py: which drive
command each violation leads to, the fallback law's first voltage against an independent
computation, escalation to torque off, reset, the state."""
import dataclasses
import math

import pytest

from test_supervisor_model import H, P, Signals, feed

from supervisor_fmu import safetysupervisor_model as sm


def react(p, sig, n, reaction=None, sup=None, **change):
    """``n`` samples through the checks and the reaction: ``[(t, x, outputs, commands)]``."""
    sup = sup or sm.Supervisor(p)
    reaction = reaction or sm.Reaction(p)
    out = []
    for _ in range(n):
        t, x = sig.sample(**change)
        o = sup.sample(t, x)
        out.append((t, x, o, reaction.step(t, x, o)))
    return out, sup, reaction


def growing(p, rate):
    """A shoulder T_HM that moves by ``rate`` N.m a sample from the stream's ~+10 N.m (the
    plausibility check S9 widened so that it stays quiet)."""
    p = dataclasses.replace(p, THM_tol=1e6)
    state = {"k": 0}

    def thm(v):
        state["k"] += 1
        return v + rate * state["k"]
    return p, thm


def test_a_saturated_command_against_the_wearers_growing_torque_trips_after_opp_samples():
    """-U_max against a shoulder T_HM of +10 N.m that keeps growing: tripped at the
    opp_samples-th such sample; +U_max (with the wearer), or against a torque that shrinks,
    never."""
    p, thm = growing(P, 0.2)
    sup, sig = sm.Supervisor(p), Signals(p)
    feed(sup, sig, 5)
    n = p.opp_samples
    outs = feed(sup, sig, n, U=lambda k: [-p.U_max, sig.command(k)[1]], **{"shoulder.THM": thm})
    assert not any(o.tripped for _, o in outs[:-1])
    t, last = outs[-1]
    assert (last.reason, last.reason_joint, last.trip_time) == (sm.OPPOSES, 1, t)
    for U, rate in ((lambda k: [p.U_max, sig.command(k)[1]], 0.2),
                    (lambda k: [-p.U_max, sig.command(k)[1]], -0.2)):
        p, thm = growing(P, rate)
        sup, sig = sm.Supervisor(p), Signals(p)
        outs = feed(sup, sig, 3 * n, U=U, **{"shoulder.THM": thm})
        assert not any(o.tripped for _, o in outs)


def test_opp_samples_zero_switches_the_check_off():
    p = dataclasses.replace(P, opp_samples=0)
    sup, sig = sm.Supervisor(p), Signals(p)
    outs = feed(sup, sig, 3 * P.opp_samples, U=lambda k: [-P.U_max, sig.command(k)[1]])
    assert not any(o.tripped for _, o in outs)


def bias(v):
    return v + 5.0


def test_no_trip_keeps_the_controller_on_the_drives():
    rows, _, _ = react(P, Signals(), 50)
    assert all(c == sm.Commands() for *_, c in rows)


def test_a_torque_sensor_fault_hands_the_drives_to_the_law_on_the_load_cell():
    """S9 (T_HM biased): from the trip on, both selectors set, STO off, the law closed on
    J^T(q_M) F_HM; its first voltage the one that makes T_u at this speed: RA T_u/Kt + Ke dq
    (the integrator starts there, README Eq. S12)."""
    sig = Signals()
    rows, _, _ = react(P, sig, 5)
    rows, sup, reaction = react(P, sig, 3, **{"shoulder.THM": bias})
    (t0, x0, o0, c0), (t1, x1, o1, c1) = rows[0], rows[1]
    assert c0 == sm.Commands() and o1.reason == sm.THM_IMPLAUSIBLE
    assert (c1.mode, c1.channel, c1.fallback, c1.sto) == (sm.MODE_FALLBACK,
                                                          sm.CHANNEL_LOAD_CELL, 1.0, 0.0)
    for j, (Kp, Kd) in enumerate(((P.shoulder_Kp_fb, P.shoulder_Kd_fb),
                                  (P.elbow_Kp_fb, P.elbow_Kd_fb))):
        def cell(x):
            q1, q12 = x[sm.Q1], x[sm.Q1] + x[sm.Q2]
            J = ((P.l1 * math.cos(q1) + P.l2 * math.cos(q12),
                  P.l1 * math.sin(q1) + P.l2 * math.sin(q12)),
                 (P.l2 * math.cos(q12), P.l2 * math.sin(q12)))[j]
            return J[0] * x[sm.FX] + J[1] * x[sm.FY] + x[sm.TZ]
        T_u = Kp * cell(x1) + Kd * (cell(x1) - cell(x0)) / H
        expected = P.RA * T_u / P.Kt + P.Ke * x1[sm.DQ1 + j]
        assert c1.U[j] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    c2 = rows[2][3]
    assert c2.mode == sm.MODE_FALLBACK and c2.U != c1.U and all(abs(u) <= P.U_max for u in c2.U)


def test_a_frozen_encoder_closes_the_law_on_the_joint_torque_sensors():
    sig = Signals()
    react_rows, sup, reaction = react(P, sig, 5)
    rows, _, _ = react(P, sig, P.frozen_samples + 1, sup=sup, reaction=reaction,
                       **{"shoulder.qM": 0.3})
    o, c = rows[-1][2], rows[-1][3]
    assert o.reason == sm.FROZEN and o.reason_joint == 1
    assert (c.mode, c.channel) == (sm.MODE_FALLBACK, sm.CHANNEL_JOINT_SENSORS)


@pytest.mark.parametrize("change, reason", [
    ({"elbow.iA": math.nan}, sm.NON_FINITE),                   # the current sensor
    ({"U": [4.0, -4.0], "applied": [0.0, 0.0]}, sm.MOTOR_IMPLAUSIBLE),   # both drives disobey
])
def test_where_the_law_cannot_run_the_reaction_is_torque_off(change, reason):
    sig = Signals()
    _, sup, reaction = react(P, sig, 5)
    rows, _, _ = react(P, sig, 4, sup=sup, reaction=reaction, **change)
    tripped = [(o, c) for *_, o, c in rows if o.tripped]
    assert tripped and tripped[0][0].reason == reason
    assert all(c == sm.Commands(sto=1.0, mode=sm.MODE_TORQUE_OFF) for _, c in tripped)


def one_drive_reference(p, i, samples):
    """Eq. S13 of supervisor_fmu/README.md written out from the README, independently of
    safetysupervisor_onedrive: the healthy joint ``i``'s voltages over ``samples`` (``[(t,
    x)]``, the first the takeover, preceded by one sample), the torques from the load cell."""
    j = ("shoulder", "elbow")[i]
    Kp, Kd, Ki = (getattr(p, f"{j}_{n}_one") for n in ("Kp", "Kd", "Ki"))
    kappa, kappa_d = getattr(p, f"{j}_kappa_one"), getattr(p, f"{j}_kappa_d_one")

    def tau(x):
        q1, q12 = x[sm.Q1], x[sm.Q1] + x[sm.Q2]
        shoulder = ((p.l1 * math.cos(q1) + p.l2 * math.cos(q12)) * x[sm.FX]
                    + (p.l1 * math.sin(q1) + p.l2 * math.sin(q12)) * x[sm.FY] + x[sm.TZ])
        elbow = p.l2 * math.cos(q12) * x[sm.FX] + p.l2 * math.sin(q12) * x[sm.FY] + x[sm.TZ]
        return (shoulder, elbow)[i], (shoulder, elbow)[1 - i]

    (t0, x0), (t1, x1) = samples[0], samples[1]
    ti, td = tau(x1)
    pi, pd = tau(x0)
    dt = t1 - t0
    e, s_prev = ti - kappa * td, pi - kappa_d * pd
    D = ((ti - kappa_d * td) - s_prev) / dt
    held = p.Kt * x1[sm.I1 + i]                 # the motor torque at the takeover
    w = (held - Kp * e - Kd * D) / Ki           # so that T_u = held
    z = p.RA * x1[sm.I1 + i] + p.Ke * x1[sm.DQ1 + i]    # U = RA i + Ke dq: the current kept
    out = []
    for (ta, xa), (tb, xb) in zip(samples[:-1], samples[1:]):
        ti, td = tau(xb)
        pi, pd = tau(xa)
        dt = tb - ta
        e = ti - kappa * td
        T_u = Kp * e + Kd * ((ti - kappa_d * td) - (pi - kappa_d * pd)) / dt + Ki * w
        T_i = T_u - p.Kt * xb[sm.I1 + i]
        v = p.Kp2_fb * T_i + z
        out.append(max(-p.U_max, min(p.U_max, v)))
        if abs(v) < p.U_max:
            z += dt * p.Ki2_fb * T_i
            w += dt * e
    return out


#: Eq. S13 on the elbow (not shipped: a dead shoulder gets torque off by default)
ELBOW_LAW = dataclasses.replace(P, elbow_Kp_one=0.7, elbow_Kd_one=0.02, elbow_Ki_one=1.0,
                                elbow_kappa_one=0.7, elbow_kappa_d_one=0.65)


@pytest.mark.parametrize("dead", [1, 2])
def test_a_dead_drive_is_switched_off_alone_and_the_other_runs_the_one_drive_law(dead):
    """S10 on one joint (its drive applies 0 V whatever it is told): that drive's STO alone,
    the other's selector set, Eq. S13 on the load cell; its voltages those of the README's
    equations computed independently (and at the takeover the one that keeps the current:
    no jump in the motor torque). The shoulder's law is shipped; the elbow's is given."""
    P = ELBOW_LAW if dead == 1 else globals()["P"]
    sig = Signals()
    react(P, sig, 5)
    healthy = 2 - dead
    U = lambda k: [3.0 * u for u in sig.command(k)]        # noqa: E731  (6 V, -3 V)
    applied = lambda k: [0.0 if j == dead - 1 else U(k)[j] for j in (0, 1)]    # noqa: E731
    rows, sup, reaction = react(P, sig, 3, U=U, applied=applied)
    tripped = [r for r in rows if r[2].tripped]
    assert tripped and tripped[0][2].reason == sm.MOTOR_IMPLAUSIBLE
    assert tripped[0][2].reason_joint == dead
    before = rows[rows.index(tripped[0]) - 1]
    more, _, _ = react(P, sig, 6, sup=sup, reaction=reaction, U=U, applied=applied)
    seq = [(before[0], before[1])] + [(t, x) for t, x, *_ in tripped + more]
    cmds = [c for *_, c in tripped + more]
    assert all((c.mode, c.channel, c.off) == (sm.MODE_ONE_DRIVE, sm.CHANNEL_LOAD_CELL, dead)
               for c in cmds)
    assert all(c.U[dead - 1] == 0.0 for c in cmds)
    expected = one_drive_reference(P, healthy, seq)
    got = [c.U[healthy] for c in cmds]
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)
    x = seq[1][1]
    assert got[0] == pytest.approx(P.RA * x[sm.I1 + healthy] + P.Ke * x[sm.DQ1 + healthy],
                                   rel=1e-12)
    assert len(set(got)) == len(got), "the law moves the voltage every sample"
    reals = sm.real_outputs(tripped[0][2], cmds[0])
    sto = (1.0, 0.0) if dead == 1 else (0.0, 1.0)
    assert reals[:2] == sto and reals[4:6] == (1.0 - sto[0], 1.0 - sto[1])
    assert reals[6 + dead - 1] == 0.0 and reals[6 + healthy] == got[0]
    copy = sm.Reaction.from_json(P, reaction.to_json())
    twin = sm.Supervisor.from_json(P, sup.to_json())
    for _ in range(5):
        t, x = sig.sample(U=U, applied=applied)
        assert reaction.step(t, x, sup.sample(t, x)) == copy.step(t, list(x),
                                                                  twin.sample(t, list(x)))


def test_the_one_drive_law_escalates_to_torque_off_when_its_current_turns_non_finite():
    sig = Signals()
    react(P, sig, 5)
    U = lambda k: [3.0 * u for u in sig.command(k)]    # noqa: E731
    applied = lambda k: [U(k)[0], 0.0]                 # noqa: E731  the elbow dead
    rows, sup, reaction = react(P, sig, 3, U=U, applied=applied)
    assert rows[-1][3].mode == sm.MODE_ONE_DRIVE
    rows, _, _ = react(P, sig, 2, sup=sup, reaction=reaction, U=U, applied=applied,
                       **{"shoulder.iA": math.nan})
    assert rows[-1][3] == sm.Commands(sto=1.0, mode=sm.MODE_TORQUE_OFF)


def test_a_dead_shoulder_gets_torque_off_by_default():
    """The elbow's one-drive gains are 0 by default: no law on the elbow, both drives off."""
    assert sm.OneDriveLaw.gains(P, 1) == (0.0,) * 5
    sig = Signals()
    react(P, sig, 5)
    U = lambda k: [3.0 * u for u in sig.command(k)]    # noqa: E731
    rows, _, _ = react(P, sig, 3, U=U, applied=lambda k: [0.0, U(k)[1]])
    tripped = [(o, c) for *_, o, c in rows if o.tripped]
    assert tripped and tripped[0][0].reason_joint == 1
    assert all(c == sm.Commands(sto=1.0, mode=sm.MODE_TORQUE_OFF) for _, c in tripped)


def test_safe_state_zero_reacts_with_torque_off_and_monitoring_does_not_react():
    for p, expected in ((dataclasses.replace(P, safe_state=0),
                         sm.Commands(sto=1.0, mode=sm.MODE_TORQUE_OFF)),
                        (dataclasses.replace(P, enforce=False), sm.Commands())):
        sig = Signals(p)
        react(p, sig, 5)
        rows, _, _ = react(p, sig, 3, **{"shoulder.THM": bias})
        assert rows[-1][2].tripped == 1.0 and rows[-1][3] == expected


def test_a_non_finite_measurement_under_the_law_escalates_to_torque_off_until_reset():
    sig = Signals()
    _, sup, reaction = react(P, sig, 5)
    rows, _, _ = react(P, sig, 3, sup=sup, reaction=reaction, **{"shoulder.THM": bias})
    assert rows[-1][3].mode == sm.MODE_FALLBACK
    rows, _, _ = react(P, sig, 1, sup=sup, reaction=reaction, Fx=math.inf)
    assert rows[-1][3].mode == sm.MODE_TORQUE_OFF
    rows, _, _ = react(P, sig, 5, sup=sup, reaction=reaction)
    assert all(c.mode == sm.MODE_TORQUE_OFF for *_, c in rows)        # latched
    p = dataclasses.replace(P, reset=1)
    sup.set_parameters(p)
    reaction.set_parameters(p)
    rows, _, _ = react(p, sig, 2, sup=sup, reaction=reaction)
    assert rows[-1][2].tripped == 0.0 and rows[-1][3] == sm.Commands()


def test_the_reaction_state_round_trips():
    sig = Signals()
    _, sup, reaction = react(P, sig, 5)
    react(P, sig, 3, sup=sup, reaction=reaction, **{"shoulder.THM": bias})
    copy = sm.Reaction.from_json(P, reaction.to_json())
    twin = sm.Supervisor.from_json(P, sup.to_json())
    for _ in range(10):
        t, x = sig.sample(**{"shoulder.THM": bias})
        a = reaction.step(t, x, sup.sample(t, x))
        b = copy.step(t, list(x), twin.sample(t, list(x)))
        assert a == b


def test_the_reaction_parameter_is_checked():
    with pytest.raises(sm.ParameterError, match="safe_state = 2 is not a reaction"):
        sm.Supervisor(dataclasses.replace(P, safe_state=2))


def test_a_limit_check_closes_the_law_on_the_other_channel():
    """S2 (the load cell reads 500 N): the law on the joint torque sensors; S3 (a joint torque
    sensor reads 500 N.m): on the load cell."""
    for change, channel in (({"Fx": 500.0}, sm.CHANNEL_JOINT_SENSORS),
                            ({"elbow.THM": 500.0}, sm.CHANNEL_LOAD_CELL)):
        sig = Signals()
        _, sup, reaction = react(P, sig, 5)
        rows, _, _ = react(P, sig, 1, sup=sup, reaction=reaction, **change)
        assert rows[-1][2].reason in (sm.FORCE, sm.TORQUE)
        assert (rows[-1][3].mode, rows[-1][3].channel) == (sm.MODE_FALLBACK, channel)


def test_a_speed_glitch_starts_the_law_from_the_encoders_difference():
    """S5 (the elbow's speed sensor reads 20 rad/s): the first voltage is RA T_u/Kt + Ke w
    with w the encoder's (q_k - q_(k-1))/dt, not the glitched 20 rad/s."""
    sig = Signals()
    _, sup, reaction = react(P, sig, 5)
    before = sig.sample()
    sup.sample(*before)
    reaction.step(*before, sup.out)
    rows, _, _ = react(P, sig, 1, sup=sup, reaction=reaction, **{"elbow.dqM": 20.0})
    t, x, o, c = rows[-1]
    assert o.reason == sm.SPEED and c.mode == sm.MODE_FALLBACK
    w = (x[sm.Q2] - before[1][sm.Q2]) / (t - before[0])
    assert abs(w - 20.0) > 10.0
    glitched = sm.Reaction(P)
    glitched.last, glitched.t_last = before[1], before[0]
    glitched.tau_prev = list(glitched.measured(before[1], sm.CHANNEL_LOAD_CELL))
    expected = glitched._law(t, x, sm.CHANNEL_LOAD_CELL, True, (x[sm.DQ1], w))
    assert c.U == expected.U


def runaway(p, sig, n, reaction, sup, speed_sign=-1.0):
    """``n`` samples of a shoulder command at -U_max against a growing T_HM of ~+10 N.m, the
    shoulder moving the way the command drives it (dq < 0: ``speed_sign`` -1)."""
    _, thm = growing(p, 0.2)
    return react(p, sig, n, sup=sup, reaction=reaction,
                 U=lambda k: [-p.U_max, sig.command(k)[1]],
                 **{"shoulder.THM": thm, "shoulder.dqM": lambda v: speed_sign * abs(v)})


def test_an_s11_trip_first_brakes_the_runaway_joint_at_full_reverse_voltage():
    """README §5: after an S11 trip the runaway joint gets -sign(U) U_max while its opposing
    torque grows and it still moves the way the command drove it, then the law (started
    bumpless); the other joint has the law from the first sample, as without the stop."""
    p = dataclasses.replace(P, THM_tol=1e6, iA_tol=1e6)      # S9, S10 quiet on this stream
    sig = Signals(p)
    _, sup, reaction = react(p, sig, 5)
    rows, _, _ = runaway(p, sig, p.opp_samples + 3, reaction, sup)
    tripped = [(o, c) for *_, o, c in rows if o.tripped]
    assert tripped[0][0].reason == sm.OPPOSES and len(tripped) == 4
    assert all(c.mode == sm.MODE_FALLBACK and c.U[0] == p.U_max for _, c in tripped)
    assert reaction.stop == [-1.0, 0.0]
    rows, _, _ = runaway(p, sig, 1, reaction, sup, speed_sign=1.0)   # it no longer runs away
    assert reaction.stop == [0.0, 0.0] and rows[-1][3].mode == sm.MODE_FALLBACK
    # the same trip without the stop phase: the law on both joints at once
    q = dataclasses.replace(p, stop_time_max=0.0)
    sig = Signals(q)
    _, sup, plain = react(q, sig, 5)
    rows2, _, _ = runaway(q, sig, q.opp_samples, plain, sup)
    first = rows2[-1][3]
    assert first.mode == sm.MODE_FALLBACK and first.U[0] != q.U_max
    assert first.U[1] == tripped[0][1].U[1]


def test_the_stop_phase_ends_after_stop_time_max():
    p = dataclasses.replace(P, THM_tol=1e6, iA_tol=1e6, stop_time_max=0.003)
    sig = Signals(p)
    _, sup, reaction = react(p, sig, 5)
    rows, _, _ = runaway(p, sig, p.opp_samples + 6, reaction, sup)
    braked = [c.U[0] == p.U_max for *_, o, c in rows if o.tripped]
    assert braked[:4] == [True] * 4 and not any(braked[4:])   # trip sample + 3 ms
