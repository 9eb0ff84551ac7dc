"""The plant's safe torque off (README Eq. P10) and joint stops (Eq. P11) against analytic
references: the armature's decay, the motor's energy after STO, the Kelvin-Voigt contact's
restitution and penetration, the energy an impact dissipates, the depth a drive reaches."""
import math

import numpy as np
import pytest

import exoplant_model as em
from conftest import built_fmu
from cosim import testing
from fmi_helpers import FmiLog, Fmu

#: plant_fmu/README.md "Joint stops": the deepest a joint goes into a stop when the drives
#: (+-U_max), gravity and a load up to 10 kg push it there, the wearer detached
MAX_PENETRATION = 0.02   # rad
U_MAX = 48.0


def run(p, x, inputs, steps, h):
    """States at the communication points, inputs held; ``inputs`` a tuple or ``f(k, x)``."""
    stepper = em.Stepper(p)
    xs = [x]
    for k in range(steps):
        x = stepper.step(x, inputs(k, x) if callable(inputs) else inputs, h)
        xs.append(x)
    return np.array(xs)


# ------------------------------------------------------------------------ safe torque off
@pytest.mark.parametrize("R_brake", [0.0, 4.0])
def test_sto_current_decays_with_the_armature_time_constant(R_brake):
    """A rotor that cannot turn (Kt = 0, arm hanging at the wearer's pose): after STO the
    current is i0 exp(-t (RA + R_brake)/LA), from its value at the trip."""
    p = em.PlantParameters(Kt=0.0, R_brake=R_brake)
    h = 1e-3
    on = run(p, (0.0,) * 6, (12.0, -6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 30, h)
    x0 = tuple(on[-1])
    np.testing.assert_allclose(x0[4:], (12.0, -6.0), rtol=1e-9)    # settled at U / RA
    off = run(p, x0, (12.0, -6.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0), 10, h)
    t = np.arange(11) * h
    decay = np.exp(-t * (p.RA + R_brake) / p.LA)
    np.testing.assert_array_equal(off[:, :4], 0.0)      # nothing moved
    # RK4's error on the decay: (lambda dt)^5 / 120 per 0.1 ms sub-step, relative; lambda dt
    # = 0.1 shorted, 0.5 through 4 Ohm (README "Safe torque off": 0.03 % of i0 after 1 ms)
    for j in (4, 5):
        np.testing.assert_allclose(off[:, j], x0[j] * decay, rtol=2e-5,
                                   atol=5e-5 * abs(x0[j]) if R_brake else 0.0)


def test_sto_only_acts_at_or_above_one_half():
    p = em.PlantParameters(Kt=0.0)
    x = (0.0, 0.0, 0.0, 0.0, 5.0, 5.0)
    a = run(p, x, (5.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.4999, 0.5), 3, 1e-3)
    assert a[-1, 4] == pytest.approx(5.0, rel=1e-12)       # STO 0.4999: the drive is on
    assert a[-1, 5] < 5.0 * math.exp(-2.9)                  # STO 0.5: off


@pytest.mark.parametrize("m_load", [0.0, 10.0])
@pytest.mark.parametrize("pose", [(0.6, 0.9), (-0.4, 1.3), (1.4, 0.2)])
def test_sto_on_an_arm_at_rest_brakes_and_never_drives(pose, m_load):
    """Held at rest by its holding current, the arm gets STO: the current follows the shorted
    armature, i(t) = i0 e^(-t/tau) - (Ke/LA) int_0^t e^(-(t-s)/tau) dq(s) ds, and the motors'
    work from the trip on never exceeds what the inductance stored (LA i0^2 / 2): the energy
    identity int T_L dq = LA (i0^2 - i^2)/2 - int RA i^2 holds (Kt = Ke), and here the work is
    not positive at all, the motors only brake."""
    p = em.PlantParameters(m_load=m_load, R_brake=0.0)    # the shorted armature
    i0 = em.holding_current(p, *pose)
    h = 1e-5                                   # one RK4 sub-step per communication step
    X = run(p, (*pose, 0.0, 0.0, *i0), (0.0, 0.0, *pose, 0.0, 0.0, 1.0, 1.0), 3000, h)
    t = np.arange(len(X)) * h
    tau = p.LA / p.RA
    assert np.abs(X[:, 2:4]).max() > 0.05, "the arm should start to fall"
    decay = math.exp(-h / tau)
    for j in range(2):
        dq, i = X[:, 2 + j], X[:, 4 + j]
        conv = np.zeros(len(t))          # int_0^t e^(-(t-s)/tau) dq(s) ds, trapezoid rule
        for k in range(1, len(t)):
            conv[k] = decay * conv[k - 1] + 0.5 * h * (decay * dq[k - 1] + dq[k])
        ref = i0[j] * np.exp(-t / tau) - p.Ke / p.LA * conv
        np.testing.assert_allclose(i, ref, rtol=0, atol=1e-4 * max(abs(i0[j]), 0.1),
                                   err_msg="armature current after STO")
    power = p.Kt * (X[:, 4] * X[:, 2] + X[:, 5] * X[:, 3])
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * h)])
    ohmic = p.RA * (X[:, 4] ** 2 + X[:, 5] ** 2)
    loss = np.concatenate([[0.0], np.cumsum(0.5 * (ohmic[1:] + ohmic[:-1]) * h)])
    magnetic = 0.5 * p.LA * (X[:, 4] ** 2 + X[:, 5] ** 2)
    stored = magnetic[0]
    np.testing.assert_allclose(work, stored - magnetic - loss, rtol=0,
                               atol=1e-3 * max(stored, 1e-6), err_msg="energy identity")
    assert work.max() <= stored
    assert work.max() <= 1e-12, f"the motors did {work.max():.3g} J of work after STO"


# ------------------------------------------------------------------------ joint stops
def test_the_stop_law_pushes_only_in_contact():
    lo, hi, K, D = -0.5, 2.6, 2e5, 100.0
    assert em.stop_torque(0.3, 50.0, lo, hi, K, D) == 0.0          # inside: nothing
    assert em.stop_torque(lo, -5.0, lo, hi, K, D) == 0.0           # at the edge: nothing
    assert em.stop_torque(lo - 0.01, 0.0, lo, hi, K, D) == pytest.approx(K * 0.01)
    assert em.stop_torque(lo - 0.01, -1.0, lo, hi, K, D) == pytest.approx(K * 0.01 + D)
    assert em.stop_torque(lo - 0.01, 30.0, lo, hi, K, D) == 0.0    # leaving fast: no pull
    assert em.stop_torque(hi + 0.01, 1.0, lo, hi, K, D) == pytest.approx(-(K * 0.01 + D))
    assert em.stop_torque(hi + 0.01, -30.0, lo, hi, K, D) == 0.0


def test_inside_the_range_the_stops_change_nothing_to_the_bit():
    rng = np.random.default_rng(16)
    with_stops = em.PlantParameters(m_load=4.0, b=0.3)
    without = with_stops.with_(K_stop=0.0, D_stop=0.0, q1_min=-1e3, q1_max=1e3, q2_min=-1e3,
                               q2_max=1e3)
    for use_core in (True, False):
        a, b = em.Stepper(with_stops, use_core=use_core), em.Stepper(without, use_core=use_core)
        x = (0.2, 0.7, 0.0, 0.0, 0.0, 0.0)
        for _ in range(300):
            u = tuple(rng.uniform(-10, 10, 2)) + tuple(rng.uniform(-0.5, 0.5, 2)) + (0.0, 0.0)
            xa, xb = a.step(x, u, 1e-3), b.step(x, u, 1e-3)
            assert xa == xb
            x = xa
        assert with_stops.q2_min < x[1] < with_stops.q2_max


@testing.needs_core(em.load_core() is not None, em.CORE_LIBRARY)
def test_compiled_core_equals_python_twin_with_sto_and_stops():
    rng = np.random.default_rng(17)
    p = em.PlantParameters(m_load=6.0, b=0.5, Jr=0.01, R_brake=3.0)
    c, py = em.Stepper(p, use_core=True), em.Stepper(p, use_core=False)
    x = (p.q1_max - 0.01, p.q2_min + 0.01, 2.0, -2.0, 5.0, -5.0)    # driven into two stops
    contact = sto = 0
    for k in range(400):
        flags = tuple(float(v) for v in rng.integers(0, 2, 2)) if k % 50 > 25 else (0.0, 0.0)
        u = (40.0, -40.0) + tuple(rng.uniform(-0.2, 0.2, 4)) + flags
        xc, xp = c.step(x, u, 1e-3), py.step(x, u, 1e-3)
        assert xc == xp, f"step {k}"
        x = xc
        contact += x[0] > p.q1_max or x[1] < p.q2_min
        sto += sum(flags) > 0
    assert contact > 100 and sto > 50, "the comparison must cover contact and STO"


def one_joint_plant(**extra):
    """Two independent rotors: no link-2 mass, no load, no gravity, wearer, motors or
    friction, so that M = diag(I1 + m1 lc1^2 + Jr, Jr) is constant and nothing couples them."""
    return em.PlantParameters(m2=0.0, I2=0.0, lc2=0.0, m_load=0.0, g=0.0, Kf_x=0.0, Kf_y=0.0,
                              Kf_z=0.0, Kt=0.0, Ke=0.0, b=0.0, Jr=0.05, **extra)


def kelvin_voigt(m, K, D, v0):
    """The contact m d'' + D d' + K d = 0, d(0) = 0, d'(0) = v0, ending where the contact force
    K d + D d' reaches 0: ``(coefficient of restitution, deepest penetration)``."""
    s = D / (2 * m)
    w = math.sqrt(K / m - s * s)
    # K d + D d' = v0 e^(-s t) [(K - D s)/w sin(w t) + D cos(w t)] = 0, first root t > 0
    t_end = (math.pi - math.atan2(D * w, K - D * s)) / w
    rate = v0 * math.exp(-s * t_end) * (math.cos(w * t_end) - s / w * math.sin(w * t_end))
    t_deep = math.atan2(w, s) / w
    deep = v0 / w * math.exp(-s * t_deep) * math.sin(w * t_deep)
    return -rate / v0, deep


@pytest.mark.parametrize("joint, side", [(0, "max"), (0, "min"), (1, "max"), (1, "min")])
def test_an_impact_has_the_restitution_and_depth_of_the_kelvin_voigt_contact(joint, side):
    p = one_joint_plant()
    m = (p.I1 + p.m1 * p.lc1 ** 2 + p.Jr, p.Jr)[joint]
    edge = getattr(p, f"q{joint + 1}_{side}")
    v0 = 3.0 if side == "max" else -3.0
    x = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    x[joint] = edge + (1e-12 if side == "max" else -1e-12)   # contact from the first stage on
    x[2 + joint] = v0
    h = 1e-5
    X = run(p, tuple(x), (0.0,) * 8, 2000, h)
    e, deep = kelvin_voigt(m, p.K_stop, p.D_stop, abs(v0))
    q, dq = X[:, joint], X[:, 2 + joint]
    depth = np.max(q - edge) if side == "max" else np.max(edge - q)
    assert depth == pytest.approx(deep, rel=2e-3)
    assert abs(dq[-1]) / abs(v0) == pytest.approx(e, rel=2e-3)
    assert 0.0 < e < 1.0 and np.sign(dq[-1]) == -np.sign(v0), "it bounces back, slower"
    # out of contact the rotor coasts: no force outside the range
    free = (q < edge) if side == "max" else (q > edge)
    assert free[-1] and np.ptp(dq[-200:]) == 0.0
    other = X[:, 1 - joint]
    assert np.all(other == 0.0), "the other joint did not move"


def stop_work(p, X, h):
    """The stop torques at the samples ``X`` and their cumulative work (trapezoid rule; in an
    interval in which a joint enters a stop, from the crossing on, where the damper's force
    jumps from 0 to D |dq|)."""
    S = np.array([[em.stop_torque(x[0], x[2], p.q1_min, p.q1_max, p.K_stop, p.D_stop),
                   em.stop_torque(x[1], x[3], p.q2_min, p.q2_max, p.K_stop, p.D_stop)]
                  for x in X])
    seg = np.zeros(len(X) - 1)
    for j in (0, 1):
        lo, hi = getattr(p, f"q{j + 1}_min"), getattr(p, f"q{j + 1}_max")
        q, dq = X[:, j], X[:, 2 + j]
        P = S[:, j] * dq
        part = 0.5 * (P[1:] + P[:-1]) * h
        for edge, outside, beyond in ((lo, q < lo, -1e-15), (hi, q > hi, 1e-15)):
            for k in np.flatnonzero(~outside[:-1] & outside[1:]):
                th = (q[k] - edge) / (q[k] - q[k + 1])
                v = dq[k] + th * (dq[k + 1] - dq[k])
                tau = em.stop_torque(edge + beyond, v, lo, hi, p.K_stop, p.D_stop)
                part[k] = 0.5 * (tau * v + P[k + 1]) * (1.0 - th) * h
        seg += part
    return S, np.concatenate([[0.0], np.cumsum(seg)])


def test_an_impact_of_the_coupled_arm_dissipates_what_the_stop_absorbs():
    """The whole arm with a 2 kg load, gravity on, swings its shoulder back (from q1 = -1 rad
    at -6 rad/s) and its forearm whips into the elbow's lower stop, again and again: the
    mechanical energy lost over each contact equals the work of the stop torques (energy
    balance), is positive (dissipation), and every rebound is slower than its impact; out of
    contact the energy is constant."""
    p = em.PlantParameters(m_load=2.0, Kt=0.0, Ke=0.0, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0, b=0.0)
    h = 1e-5
    X = run(p, (-1.0, 0.0, -6.0, 0.0, 0.0, 0.0), (0.0,) * 8, 30000, h)
    S, work = stop_work(p, X, h)
    E = np.array([em.energy(p, x) for x in X])
    inside = (X[:, 1] >= p.q2_min) & (X[:, 0] >= p.q1_min) & (X[:, 0] <= p.q1_max) & \
        (X[:, 1] <= p.q2_max)
    starts = np.flatnonzero(inside[:-1] & ~inside[1:])
    ends = np.flatnonzero(~inside[:-1] & inside[1:]) + 1
    complete = [(a, ends[ends > a][0]) for a in starts if np.any(ends > a)]
    assert len(complete) >= 2, "the forearm should hit its stop at least twice in 0.3 s"
    for a, b in complete:
        lost = E[a] - E[b]
        assert lost > 0.0
        assert work[b] - work[a] == pytest.approx(-lost, rel=1e-3), "energy balance"
        joint = int(np.argmax([np.abs(S[a:b, 0]).max(), np.abs(S[a:b, 1]).max()]))
        v_in, v_out = abs(X[a, 2 + joint]), abs(X[b, 2 + joint])
        assert v_out < v_in, "coefficient of restitution below 1"
    free = np.all(S == 0.0, axis=1)
    assert np.ptp(E[:complete[0][0]][free[:complete[0][0]]]) <= 1e-9 * abs(E[0])
    drift = np.abs((E - E[0]) - work).max()
    assert drift <= 1e-3 * np.abs(work).max(), "energy = initial energy + the stops' work"


@pytest.mark.parametrize("m_load", [0.0, 10.0])
@pytest.mark.parametrize("joint, sign", [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)])
def test_a_drive_at_its_limit_goes_no_deeper_than_the_documented_depth(joint, sign, m_load):
    """The motor at +-U_max runs the joint into its stop from mid-range (and keeps pushing),
    gravity and the load on, the wearer detached: the penetration stays below the depth
    plant_fmu/README.md documents."""
    p = em.PlantParameters(m_load=m_load, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0)
    U = [0.0, 0.0]
    U[joint] = sign * U_MAX
    X = run(p, (0.3, 1.0, 0.0, 0.0, 0.0, 0.0), (*U, 0.3, 1.0, 0.0, 0.0, 0.0, 0.0), 1500, 1e-3)
    q = X[:, joint]
    lo, hi = getattr(p, f"q{joint + 1}_min"), getattr(p, f"q{joint + 1}_max")
    depth = np.maximum(lo - q, q - hi).max()
    assert depth > 0.0, "the joint should reach its stop"
    assert depth <= MAX_PENETRATION
    static = (p.Kt * U_MAX / p.RA) / p.K_stop
    assert depth > static, "and the impact goes deeper than the stall torque alone"


# ------------------------------------------------------------------------ the FMU
@pytest.mark.fmu
def test_the_fmu_brakes_on_its_sto_inputs_and_keeps_its_earlier_value_references():
    fmu = Fmu(built_fmu("ExoPlant"))
    try:
        names = [sv.name for sv in fmu.md.modelVariables]
        vr = fmu.vr
        # the value references of the variables that existed before STO and the stops
        first = [n for n in em.PARAMETER_INFO if n not in em.ADDED_PARAMETERS]
        assert [vr[n] for n in first] == list(range(len(first)))
        assert vr["shoulder.U"] == len(first) and vr["Tz"] == len(first) + 6 + 12
        assert vr["shoulder.STO"] == vr["Tz"] + 1 and vr["elbow.STO"] == vr["Tz"] + 2
        assert names.index("shoulder.STO") > names.index("Tz")
        log = FmiLog()
        s = fmu.slave("plant", log)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal([vr["Kt"], vr["R_brake"]], [0.0, 0.0])     # the shorted armature: tau = LA/RA
        s.exitInitializationMode()
        ins = [vr[n] for n in ("shoulder.U", "elbow.U", "shoulder.STO", "elbow.STO")]
        current = [vr["shoulder.iA"], vr["elbow.iA"]]
        for k in range(30):
            s.setReal(ins, [12.0, 12.0, 0.0, 0.0])
            s.doStep(k * 1e-3, 1e-3)
        i0 = s.getReal(current)
        for k in range(30, 33):
            s.setReal(ins, [12.0, 12.0, 1.0, 0.0])     # the shoulder off, the elbow on
            s.doStep(k * 1e-3, 1e-3)
        i3 = s.getReal(current)
        s.terminate()
        s.freeInstance()
    finally:
        fmu.cleanup()
    assert i3[0] == pytest.approx(i0[0] * math.exp(-3.0), rel=2e-5)
    assert i3[1] == pytest.approx(i0[1], rel=1e-12)


def _drive(fmu, log, steps, values):
    """A plant instance through FMPy, ``values(k)`` -> {input name: value} set before step k;
    returns the currents after every step, or the step at which doStep failed."""
    vr = fmu.vr
    s = fmu.slave("plant", log)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    currents = []
    try:
        for k in range(steps):
            v = values(k)
            s.setReal([vr[n] for n in v], list(v.values()))
            try:
                s.doStep(k * 1e-3, 1e-3)
            except Exception:
                return k
            currents.append(s.getReal([vr["shoulder.iA"], vr["elbow.iA"]]))
        s.terminate()
        return currents
    finally:
        s.freeInstance()


@pytest.mark.fmu
def test_the_fallback_selector_applies_u_fallback_and_refuses_what_is_not_finite():
    """Eq. P12: with a joint's selector set, its drive applies U_fallback instead of U -- the
    same currents to the bit as a run given that voltage on U; the other joint keeps U; the
    new inputs come after every earlier variable (their value references unchanged); a
    non-finite selector, or a non-finite U_fallback it selects, fails the step naming it."""
    fmu = Fmu(built_fmu("ExoPlant"))
    try:
        names = [sv.name for sv in fmu.md.modelVariables]
        assert names[-4:] == ["shoulder.fallback", "elbow.fallback", "shoulder.U_fallback",
                              "elbow.U_fallback"]
        plain = _drive(fmu, FmiLog(), 20, lambda k: {"shoulder.U": 6.0 + k, "elbow.U": -3.0})
        selected = _drive(fmu, FmiLog(), 20, lambda k: {
            "shoulder.U": 40.0, "elbow.U": -3.0, "shoulder.fallback": 1.0,
            "shoulder.U_fallback": 6.0 + k, "elbow.U_fallback": 45.0})
        assert selected == plain
        unselected = _drive(fmu, FmiLog(), 5, lambda k: {"shoulder.U": 6.0,
                                                          "shoulder.U_fallback": math.nan})
        assert isinstance(unselected, list)          # not selected: not applied, not checked
        for change, name in (({"shoulder.fallback": math.nan}, "shoulder.fallback"),
                             ({"elbow.fallback": 1.0, "elbow.U_fallback": math.inf},
                              "elbow.U_fallback")):
            log = FmiLog()
            failed = _drive(fmu, log, 5, lambda k: change if k == 2 else {})
            assert failed == 2
            assert f"input {name} = " in log.text() and "is not finite" in log.text()
    finally:
        fmu.cleanup()
