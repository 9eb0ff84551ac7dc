"""The wearer's motion: pure model (Eq. 9 and recordings) and the HumanMotion FMU through FMPy."""
import math

import numpy as np
import pytest

import humanmotion_model as hm
from conftest import extracted_fmu
from fmi_helpers import FmiLog


def test_sinusoid_is_eq9_with_exact_derivatives():
    A, f = math.pi / 3, 1 / 3
    for t in np.linspace(0.01, 3, 97):
        q1, q2, d1, d2 = hm.sinusoid(A, f, t)
        assert q1 == pytest.approx(A * math.sin(2 * math.pi * f * t), abs=1e-15)
        assert q2 == pytest.approx(A * abs(math.sin(2 * math.pi * f * t)), abs=1e-15)
        eps = 1e-7
        a, b = hm.sinusoid(A, f, t + eps), hm.sinusoid(A, f, t - eps)
        assert d1 == pytest.approx((a[0] - b[0]) / (2 * eps), rel=1e-6, abs=1e-7)
        if abs(math.sin(2 * math.pi * f * t)) > 1e-3:     # away from the kinks of |sin|
            assert d2 == pytest.approx((a[1] - b[1]) / (2 * eps), rel=1e-6, abs=1e-7)


def test_elbow_velocity_at_a_kink_is_the_right_hand_derivative():
    A, f = 1.0, 0.5
    t = 1.0                                                # sin(2 pi 0.5 1) = 0
    _, _, d1, d2 = hm.sinusoid(A, f, t)
    assert d1 < 0 and d2 == pytest.approx(-d1)
    eps = 1e-6
    right = (hm.sinusoid(A, f, t + eps)[1] - hm.sinusoid(A, f, t)[1]) / eps
    assert d2 == pytest.approx(right, rel=1e-5)


# ------------------------------------------------------------------ Eq. H4: the onset
def test_envelope_is_the_quintic_smoothstep():
    T = 0.4
    assert hm.envelope(T, 0.0) == (0.0, 0.0) and hm.envelope(T, -1.0) == (0.0, 0.0)
    assert hm.envelope(T, T) == (1.0, 0.0) and hm.envelope(T, 5.0) == (1.0, 0.0)
    assert hm.envelope(T, T / 2) == pytest.approx((0.5, 30 / 16 / T), rel=1e-15)
    s = np.linspace(1e-4, T - 1e-4, 201)
    r = np.array([hm.envelope(T, x)[0] for x in s])
    dr = np.array([hm.envelope(T, x)[1] for x in s])
    assert np.all(np.diff(r) > 0), "r rises monotonically from 0 to 1"
    d = 1e-6      # r' is the derivative of r (central differences)
    num = np.array([(hm.envelope(T, x + d)[0] - hm.envelope(T, x - d)[0]) / (2 * d) for x in s])
    np.testing.assert_allclose(dr, num, atol=1e-7, err_msg="r' against central differences")
    x = s / T     # and r is 10 x^3 - 15 x^4 + 6 x^5
    np.testing.assert_allclose(r, 10 * x**3 - 15 * x**4 + 6 * x**5, rtol=1e-13)


def test_onset_starts_at_rest_and_is_the_source_after_it():
    A, f, T = math.pi / 3, 1 / 3, 0.5
    m = hm.paper_motion(A, f, T, reversal=0.0)
    assert m(0.0) == (0.0, 0.0, 0.0, 0.0), "the wearer starts at rest"
    for t in (T, 0.5 + 1e-9, 0.77, 1.5, 2.999):      # from the onset's end: Eq. 9 bit for bit
        assert m(t) == hm.sinusoid(A, f, t), t
    d = 1e-7      # dq_H is the derivative of q_H through the onset (central differences)
    for t in np.linspace(0.01, T - 0.01, 25):
        num = [(a - b) / (2 * d) for a, b in zip(m(t + d)[:2], m(t - d)[:2])]
        np.testing.assert_allclose(m(t)[2:], num, atol=1e-6, err_msg=f"dq_H at t = {t}")
    qs = np.array([m(t)[:2] for t in np.linspace(0, T, 501)])
    assert np.all(qs[:, 1] >= 0.0), "the elbow stays on its side of the kink (A |sin| >= 0)"


def test_onset_fades_in_from_the_pose_at_the_start_time():
    A, f, t0 = 0.8, 0.5, 0.3
    m = hm.paper_motion(A, f, 0.25, t0)
    q1, q2, _, _ = hm.sinusoid(A, f, t0, hm.REVERSAL)
    assert m(t0) == (q1, q2, 0.0, 0.0)
    assert m(t0 + 0.25) == hm.sinusoid(A, f, t0 + 0.25, hm.REVERSAL)


def test_no_onset_is_the_paper_motion_from_the_first_instant():
    m = hm.paper_motion(0.5, 0.5, 0.0, reversal=0.0)
    for t in (0.0, 1e-3, 0.25, 1.0):
        assert m(t) == hm.sinusoid(0.5, 0.5, t)


@pytest.mark.parametrize("onset", [-0.1, math.nan, math.inf])
def test_an_unusable_onset_is_refused(onset):
    with pytest.raises(hm.MotionError, match=r"parameter onset = .* s is not usable: it must "
                                             r"be finite and >= 0"):
        hm.paper_motion(0.5, 0.5, onset)


# ------------------------------------------------------------------ Eq. H5: the reversal
def turn_numbers(A, f, T_r):
    """Eq. H5's quartic ``b0 + b2 v^2 + b4 v^4`` from its matching conditions at ``v = 1``
    (``x = w T_r / 2``: ``A sin x``, slope ``A x cos x``, curvature ``-A x^2 sin x``), solved
    as a linear system rather than by the model's closed form."""
    x = math.pi * f * T_r
    s, c = math.sin(x), math.cos(x)
    M = np.array([[1, 1, 1], [0, 2, 4], [0, 2, 12]], float)
    rhs = np.array([A * s, A * x * c, -A * x * x * s])
    return np.linalg.solve(M, rhs)            # b0, b2, b4: value, slope, curvature at v = 1


@pytest.mark.parametrize("A, f, T_r", [(math.pi / 3, 1 / 3, 0.2), (math.pi / 3, 0.5, 0.2),
                                        (0.8, 0.5, 1.0), (1.0, 2.0, 0.1)])
def test_reversal_is_the_quartic_that_meets_the_sinusoid(A, f, T_r):
    b0, b2, b4 = turn_numbers(A, f, T_r)
    half = T_r / 2
    for k in (1, 2, 5):                       # the reversals at t = k / (2 f)
        tk = k / (2 * f)
        q1, q2, d1, d2 = hm.sinusoid(A, f, tk, T_r)
        assert q2 == pytest.approx(b0, rel=1e-12) and abs(d2) < 1e-12, k
        assert q1 == pytest.approx(A * math.sin(2 * math.pi * f * tk), abs=1e-15)
        assert hm.acceleration(A, f, tk, T_r)[1] == pytest.approx(2 * b2 / half ** 2, rel=1e-12)
        for v in (-0.7, -0.2, 0.3, 0.9):
            q = hm.sinusoid(A, f, tk + v * half, T_r)[1]
            assert q == pytest.approx(b0 + b2 * v ** 2 + b4 * v ** 4, rel=1e-12), (k, v)
    assert b0 > 0.0, "the elbow turns short of full extension"


@pytest.mark.parametrize("A, f, T_r", [(math.pi / 3, 1 / 3, 0.2), (math.pi / 3, 0.5, 0.2),
                                        (0.8, 0.5, 1.0)])
def test_reversal_keeps_q_dq_and_ddq_continuous_and_the_peak(A, f, T_r):
    for tk in (1 / (2 * f), 1 / f, 2 / f):
        for edge in (tk - T_r / 2, tk + T_r / 2):       # inside and outside the window
            inside = [hm.kinematics(A, f, edge + e, T_r) for e in (-1e-11, 1e-11)]
            for (qa, da, aa), (qb, db, ab) in [inside]:
                np.testing.assert_allclose(qa, qb, atol=1e-9, err_msg=f"q at {edge}")
                np.testing.assert_allclose(da, db, atol=1e-8, err_msg=f"dq at {edge}")
                np.testing.assert_allclose(aa, ab, atol=1e-6, err_msg=f"ddq at {edge}")
    t = np.linspace(1 / (4 * f), 2 / f + 1 / (4 * f), 40001)    # peak to peak, 4 turns
    k = np.array([hm.kinematics(A, f, x, T_r) for x in t])
    q2, dq2, ddq2 = k[:, 0, 1], k[:, 1, 1], k[:, 2, 1]
    assert q2.max() == pytest.approx(A, rel=1e-8), "the peak is still A"
    assert q2.min() > 0.0, "the elbow stays on its side of full extension"
    dt = t[1] - t[0]      # dq and ddq are the derivatives (central differences)
    np.testing.assert_allclose(dq2[1:-1], (q2[2:] - q2[:-2]) / (2 * dt), atol=2e-4,
                               err_msg="dq_H2 against the slope of q_H2")
    # (the jerk steps at the windows' edges, C2 not C3: an O(dt) error of the differences)
    np.testing.assert_allclose(ddq2[1:-1], (dq2[2:] - dq2[:-2]) / (2 * dt), atol=5e-2,
                               err_msg="ddq_H2 against the slope of dq_H2")
    w, x = 2 * math.pi * f, math.pi * f * T_r     # bounded: the quartic's at the turn, or
    turn = A * w * w * (3 * math.cos(x) / x + math.sin(x)) / 2     # the sinusoid's A w^2
    assert np.abs(ddq2).max() == pytest.approx(max(turn, A * w * w), rel=1e-9)


def test_reversal_leaves_the_paper_motion_outside_its_windows_bit_for_bit():
    A, f, T_r = math.pi / 3, 1 / 3, 0.2
    for t in np.linspace(0, 3, 3001):
        d = t - round(2 * f * t) / (2 * f)
        if abs(d) >= T_r / 2:
            assert hm.sinusoid(A, f, t, T_r) == hm.sinusoid(A, f, t), t
            assert hm.acceleration(A, f, t, T_r) == hm.acceleration(A, f, t), t


def test_no_reversal_is_the_paper_sin_bit_for_bit():
    A, f = math.pi / 3, 0.5
    for t in np.linspace(0, 3, 3001):
        w = 2 * math.pi * f
        q1, q2, d1, d2 = hm.sinusoid(A, f, t, 0.0)
        assert (q1, q2, d1) == (A * math.sin(w * t), A * abs(math.sin(w * t)),
                                A * w * math.cos(w * t)), t
        assert hm.acceleration(A, f, t, 0.0) == (-A * w * w * math.sin(w * t),
                                                 -A * w * w * abs(math.sin(w * t))), t
    m = hm.paper_motion(A, f, 0.0, reversal=0.0)
    assert m(1.0) == hm.sinusoid(A, f, 1.0), "the velocity step at the kink, as before"


def test_the_start_is_not_a_turn():
    """The kink at t = 0 is where the motion starts (from rest through the onset, at the
    paper's full extension), not a reversal: the arm and the wearer start at the same pose."""
    A, f, T_r = math.pi / 3, 0.5, 0.2
    for t in np.linspace(-T_r, T_r, 41):
        assert hm.kinematics(A, f, t, T_r) == hm.kinematics(A, f, t), t
    assert hm.paper_motion(A, f, reversal=T_r)(0.0) == (0.0, 0.0, 0.0, 0.0)


def test_the_default_reversal_is_in_the_fmus_motion():
    A, f = math.pi / 3, 1 / 3
    m = hm.paper_motion(A, f)
    assert hm.PARAMETER_INFO["reversal"]["default"] == hm.REVERSAL > 0.0
    assert m(1.5) == hm.sinusoid(A, f, 1.5, hm.REVERSAL) and m(1.5)[3] == 0.0


@pytest.mark.parametrize("reversal, f, match", [
    (-0.1, 0.5, r"parameter reversal = -0.1 s is not usable: it must be finite and >= 0 "
                r"\(0 for the paper's \|sin\|\)"),
    (math.nan, 0.5, r"parameter reversal = nan s is not usable"),
    (math.inf, 0.0, r"parameter reversal = inf s is not usable"),
    (1.5, 0.5, r"parameter reversal = 1.5 s is longer than half the period at frequency = "
               r"0.5 Hz \(1 s\): the elbow's turns would overlap; make it at most 1 s, or 0"),
])
def test_an_unusable_reversal_is_refused(reversal, f, match):
    with pytest.raises(hm.MotionError, match=match):
        hm.paper_motion(0.5, f, 0.0, reversal=reversal)


def write_csv(path, rows, header="time,shoulder.qH,elbow.qH"):
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return str(path)


def test_recording_interpolates_and_holds_outside(tmp_path):
    rec = hm.load_recording(write_csv(tmp_path / "m.csv", [(0, 0, 0), (1, 1, 2), (3, 0, 2)]))
    assert rec.sample(0.5) == (0.5, 1.0, 1.0, 2.0)
    assert rec.sample(2.0) == (0.5, 2.0, -0.5, 0.0)
    assert rec.sample(-1.0) == (0.0, 0.0, 0.0, 0.0)
    assert rec.sample(5.0) == (0.0, 2.0, 0.0, 0.0)


@pytest.mark.parametrize("content, match", [
    ("", r"the file is empty"),
    ("t,a,b\n0,0,0\n", r"missing column\(s\) time, shoulder.qH, elbow.qH"),
    ("time,shoulder.qH,elbow.qH\n0,0,0\n", r"needs at least 2 samples, has 1"),
    ("time,shoulder.qH,elbow.qH\n0,0,0\n1,x,0\n", r"line 3: expected numbers"),
    ("time,shoulder.qH,elbow.qH\n0,0,0\n0,1,0\n", r"time must increase strictly"),
    ("time,shoulder.qH,elbow.qH\n0,0,0\n1,nan,0\n", r"not finite"),
])
def test_bad_recordings_are_refused_with_the_reason(tmp_path, content, match):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(hm.MotionError, match=match):
        hm.load_recording(str(path))


def test_missing_recording_names_the_path():
    with pytest.raises(hm.MotionError, match=r"cannot read the motion recording '/nope.csv'"):
        hm.load_recording("/nope.csv")


# ------------------------------------------------------------------ through FMPy
human = extracted_fmu("HumanMotion")


OUT = ("shoulder.qH", "elbow.qH", "shoulder.dqH", "elbow.dqH")


def run(fmu, params=None, strings=None, steps=100, h=1e-3, log=None, t0=0.0):
    s = fmu.slave("human", log)
    try:
        s.setupExperiment(startTime=t0)
        s.enterInitializationMode()
        for name, value in (params or {}).items():
            s.setReal([fmu.vr[name]], [value])
        for name, value in (strings or {}).items():
            s.setString([fmu.vr[name]], [value])
        s.exitInitializationMode()
        vrs = [fmu.vr[n] for n in OUT]
        rows = [s.getReal(vrs)]
        for k in range(steps):
            s.doStep(t0 + k * h, h)
            rows.append(s.getReal(vrs))
        s.terminate()
        return np.array(rows)
    finally:
        s.freeInstance()


@pytest.mark.fmu
def test_human_fmu_gives_eq9(human):
    rows = run(human, dict(amplitude=0.5, frequency=0.5, onset=0.0, reversal=0.0), steps=300)
    expect = np.array([hm.sinusoid(0.5, 0.5, k * 1e-3) for k in range(301)])
    np.testing.assert_allclose(rows, expect, atol=1e-13)


@pytest.mark.fmu
def test_human_fmu_replays_a_recording(human, tmp_path):
    t = np.arange(0, 0.2001, 0.01)
    path = write_csv(tmp_path / "rec.csv", [(ti, math.sin(ti), 0.5 * ti) for ti in t])
    rows = run(human, dict(onset=0.0), strings={"recording": path}, steps=200)
    for k in (0, 37, 150, 200):
        expect = hm.load_recording(path).sample(k * 1e-3)
        np.testing.assert_allclose(rows[k], expect, atol=1e-13, err_msg=f"step {k}")


@pytest.mark.fmu
def test_human_fmu_fades_in_by_default(human):
    onset = hm.PARAMETER_INFO["onset"]["default"]
    rows = run(human, steps=700)
    expect = hm.paper_motion(math.pi / 3, 1 / 3, onset)
    np.testing.assert_allclose(rows, [expect(k * 1e-3) for k in range(701)], atol=1e-13)
    assert list(rows[0]) == [0.0, 0.0, 0.0, 0.0]


@pytest.mark.fmu
def test_human_fmu_fades_in_from_its_start_time_and_a_recording(human, tmp_path):
    t = np.arange(0, 1.0001, 0.01)
    path = write_csv(tmp_path / "rec.csv", [(ti, math.sin(ti), 0.5 + 0.5 * ti) for ti in t])
    rows = run(human, dict(onset=0.2), strings={"recording": path}, steps=300, t0=0.1)
    expect = hm.Onset(hm.load_recording(path).sample, 0.2, 0.1)
    times = [0.1] + [(0.1 + k * 1e-3) + 1e-3 for k in range(300)]   # the FMU's t + h
    np.testing.assert_allclose(rows, [expect(t) for t in times], atol=1e-13)
    assert rows[0][2:].tolist() == [0.0, 0.0]


@pytest.mark.fmu
def test_human_fmu_refuses_a_negative_onset(human):
    from fmpy.fmi1 import FMICallException
    log = FmiLog()
    with pytest.raises(FMICallException, match=r"fmi2ExitInitializationMode failed"):
        run(human, dict(onset=-1.0), log=log)
    assert any("parameter onset = -1.0 s is not usable" in m for _, st, m in log.messages)


@pytest.mark.fmu
def test_human_fmu_turns_the_elbow_by_eq_h5(human):
    rows = run(human, dict(amplitude=0.5, frequency=0.5, onset=0.0, reversal=0.3), steps=1200)
    expect = np.array([hm.sinusoid(0.5, 0.5, k * 1e-3, 0.3) for k in range(1201)])
    np.testing.assert_allclose(rows, expect, atol=1e-13)
    assert rows[1000, 3] == 0.0 and rows[1000, 1] > 0.0, "at rest at the turn, short of 0"


@pytest.mark.fmu
@pytest.mark.parametrize("params, message", [
    (dict(reversal=-1.0), "parameter reversal = -1.0 s is not usable: it must be finite"),
    (dict(reversal=2.0, frequency=0.5),
     "parameter reversal = 2.0 s is longer than half the period at frequency = 0.5 Hz (1 s)"),
])
def test_human_fmu_refuses_an_unusable_reversal(human, params, message):
    from fmpy.fmi1 import FMICallException
    log = FmiLog()
    with pytest.raises(FMICallException, match=r"fmi2ExitInitializationMode failed"):
        run(human, params, log=log)
    assert any(message in m for _, st, m in log.messages), log.messages


@pytest.mark.fmu
def test_run_refuses_an_unusable_reversal_with_one_line(ssp_path, tmp_path):
    from cli_helpers import RUN, call, one_line
    p = call(RUN, "default", "--set", "human.reversal=5", "--no-plots", "--out", tmp_path / "r")
    one_line(p, 2, r"^run.py: error: instance 'human' failed at t = 0 s during initialization: "
                   r".*parameter reversal = 5.0 s is longer than half the period at frequency "
                   r"= 0.333333 Hz \(1.5 s\): the elbow's turns would overlap; make it at most "
                   r"1.5 s, or 0 for the paper's \|sin\|$")

@pytest.mark.fmu
def test_human_fmu_refuses_a_bad_recording_when_initialization_ends(human, tmp_path):
    from fmpy.fmi1 import FMICallException
    path = tmp_path / "bad.csv"
    path.write_text("time,shoulder.qH\n0,0\n1,1\n")
    log = FmiLog()
    with pytest.raises(FMICallException,
                       match=r"fmi2ExitInitializationMode failed with status 3 \(error\)"):
        run(human, strings={"recording": str(path)}, log=log)
    first = [m for _, st, m in log.messages if st == 3][0]
    assert "refused when initialization ended" in first and "missing column(s) elbow.qH" in first
