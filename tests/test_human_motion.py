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
    m = hm.paper_motion(A, f, T)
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
    q1, q2, _, _ = hm.sinusoid(A, f, t0)
    assert m(t0) == (q1, q2, 0.0, 0.0)
    assert m(t0 + 0.25) == hm.sinusoid(A, f, t0 + 0.25)


def test_no_onset_is_the_paper_motion_from_the_first_instant():
    m = hm.paper_motion(0.5, 0.5, 0.0)
    for t in (0.0, 1e-3, 0.25, 1.0):
        assert m(t) == hm.sinusoid(0.5, 0.5, t)


@pytest.mark.parametrize("onset", [-0.1, math.nan, math.inf])
def test_an_unusable_onset_is_refused(onset):
    with pytest.raises(hm.MotionError, match=r"parameter onset = .* s is not usable: it must "
                                             r"be finite and >= 0"):
        hm.paper_motion(0.5, 0.5, onset)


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
    rows = run(human, dict(amplitude=0.5, frequency=0.5, onset=0.0), steps=300)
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
