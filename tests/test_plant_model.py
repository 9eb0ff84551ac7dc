"""Tier 1: the plant's pure physics (exoplant_model) against analytic and independent references."""
import gzip
import math
import struct
from pathlib import Path

import numpy as np
import pytest

import exoplant_model as em
import plant_reference as ref
from cosim import testing

needs_core = testing.needs_core(em.load_core() is not None, em.CORE_LIBRARY)

REFERENCE_FILE = Path(__file__).parent / "reference" / "plant_seed_motion.csv.gz"
H = 1e-3


def load_reference():
    """{m_load: (U[k], q[k])} from the reference file (see make_plant_reference.py)."""
    data = np.loadtxt(gzip.open(REFERENCE_FILE, "rt"), delimiter=",", skiprows=1)
    out = {}
    for load in np.unique(data[:, 0]):
        rows = data[data[:, 0] == load]
        out[float(load)] = (rows[:-1, 2:4], rows[:, 4:6])
    return out


@pytest.fixture(scope="module")
def reference():
    return load_reference()


def run_stepper(stepper, U, qH, dqH):
    x = (qH[0, 0], qH[0, 1], 0.0, 0.0, 0.0, 0.0)
    q = [x[:2]]
    for k in range(len(U)):
        x = stepper.step(x, (U[k, 0], U[k, 1], qH[k, 0], qH[k, 1], dqH[k, 0], dqH[k, 1]), H)
        q.append(x[:2])
    return np.array(q)


@pytest.mark.slow
def test_reference_file_is_what_the_reference_computes(reference):
    """The stored trajectory is the live reference's (first 150 steps at 5 kg)."""
    U, q = reference[5.0]
    _, qH, dqH = ref.seed_motion(150, H)
    X = ref.simulate(dict(ref.DEFAULTS, m_load=5.0), [qH[0, 0], qH[0, 1], 0, 0, 0, 0],
                     U[:150], qH, dqH, H)
    np.testing.assert_allclose(X[:, :2], q[:151], rtol=0, atol=1e-12,
                               err_msg="reference file is stale: rerun make_plant_reference.py")


@pytest.mark.parametrize("use_core", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("m_load", [0.0, 5.0, 10.0])
def test_stepper_agrees_with_independent_reference(reference, m_load, use_core):
    if use_core:
        testing.require_core(em.load_core() is not None, em.CORE_LIBRARY)
    U, q_ref = reference[m_load]
    _, qH, dqH = ref.seed_motion(len(U), H)
    stepper = em.Stepper(em.PlantParameters(m_load=m_load), use_core=use_core)
    q = run_stepper(stepper, U, qH, dqH)
    err = np.abs(q - q_ref).max(axis=0)
    assert err[0] <= 1e-6 and err[1] <= 1e-6, f"max |q - q_ref| = {err} rad at {m_load} kg"


@needs_core
def test_compiled_core_is_bit_identical_to_python_twin():
    rng = np.random.default_rng(7)
    p = em.PlantParameters(m_load=3.0, b=0.2, Jr=0.01)
    c, py = em.Stepper(p, use_core=True), em.Stepper(p, use_core=False)
    assert c.compiled and not py.compiled
    x = (0.3, 0.8, 0.0, 0.0, 0.0, 0.0)
    for _ in range(200):
        u = tuple(rng.uniform(-20, 20, 2)) + tuple(rng.uniform(-1, 1, 4))
        xc, xp = c.step(x, u, H), py.step(x, u, H)
        assert xc == xp
        x = xc


def _bits(values):
    return [struct.pack("<d", float(v)) for v in values]


@needs_core
def test_compiled_outputs_are_bit_identical_to_python_twin():
    """exoplant_outputs (exoplant_core.c) is exoplant_model.outputs to the bit: random poses
    and states, signed zeros, and the non-finite poses whose forces are NaN."""
    rng = np.random.default_rng(11)
    p = em.PlantParameters(m_load=3.0, b=0.2, Jr=0.01)
    c = em.Stepper(p, use_core=True)
    assert c.compiled
    special = [(0.0, -0.0), (-0.0, -0.0), (math.nan, 0.1), (math.inf, 0.2), (0.3, -math.inf),
               (1e300, 1e300)]
    for k in range(400):
        x = tuple(rng.normal(size=6) * rng.choice([1e-3, 1.0, 50.0]))
        qH = tuple(rng.normal(size=2)) if k >= 2 * len(special) else special[k % len(special)]
        if k % len(special) == 0 and k < 2 * len(special):
            x = (-0.0, -0.0, -0.0, 0.0, -0.0, 0.0)
        if k == 3:
            x = (math.nan, 0.2) + x[2:]
        want = em.outputs(p, x, qH)
        assert len(want) == len(em.OUTPUT_NAMES)
        assert _bits(c.outputs(x, *qH)) == _bits(want), (x, qH)
        assert _bits(em.Stepper(p, use_core=False).outputs(x, *qH)) == _bits(want)


@needs_core
def test_stepper_outputs_follow_its_state_and_any_state_given():
    """The compiled stepper keeps the last state it returned in its core; outputs of that
    state, of another state, and after a step from another state are all the twin's."""
    p = em.PlantParameters()
    c = em.Stepper(p, use_core=True)
    x0 = (0.3, 0.8, 0.1, -0.2, 0.5, -0.5)
    x1 = c.step(x0, (1.0, -1.0, 0.3, 0.8, 0.1, 0.0), H)
    assert _bits(c.outputs(x1, 0.3, 0.8)) == _bits(em.outputs(p, x1, (0.3, 0.8)))
    assert _bits(c.outputs(x0, 0.3, 0.8)) == _bits(em.outputs(p, x0, (0.3, 0.8)))
    assert _bits(c.outputs(list(x1), 0.2, 0.8)) == _bits(em.outputs(p, x1, (0.2, 0.8)))
    py = em.Stepper(p, use_core=False)
    assert c.step(x1, (1.0, -1.0, 0.3, 0.8, 0.1, 0.0), H) == py.step(
        x1, (1.0, -1.0, 0.3, 0.8, 0.1, 0.0), H)


@needs_core
def test_divergence_beyond_the_limits_is_refused_alike():
    """A step that ends beyond Stepper.LIMITS, still finite (q1 > 1000 rad), is refused by
    both back ends (the compiled one checks the limits in C) with the same message."""
    p = em.PlantParameters(K_stop=0.0, D_stop=0.0)
    messages = []
    for use_core in (True, False):
        s = em.Stepper(p, use_core=use_core)
        with pytest.raises(em.DivergenceError, match=r"diverged \(q1=1000\.\d+, q2=") as err:
            s.step((1000.5, 0.8, 0.0, 0.0, 0.0, 0.0), (0.0,) * 6, H)
        messages.append(str(err.value))
        x = s.step((0.3, 0.8, 0.0, 0.0, 0.0, 0.0), (0.0,) * 6, H)     # goes on from any state
        assert abs(x[0] - 0.3) < 1e-2
    assert messages[0] == messages[1]


def test_derivatives_match_first_principles():
    """The closed forms of docs/MODEL.md equal M, C, G, J derived from the geometry."""
    rng = np.random.default_rng(3)
    for m_load in (0.0, 7.5):
        p = em.PlantParameters(m_load=m_load, b=0.1, Jr=0.002)
        d = dict(ref.DEFAULTS, m_load=m_load, b=0.1, Jr=0.002)
        for _ in range(20):
            x, U, qH = rng.normal(size=6), rng.normal(size=2) * 10, rng.normal(size=2)
            a = np.array(em.derivatives(p, x, U, qH))
            np.testing.assert_allclose(a, ref.rhs(d, x, U, qH), rtol=1e-11, atol=1e-9)


def test_energy_is_conserved_without_motors_spring_and_friction():
    # the free arm starts beyond the elbow's stop (q2 = -0.7 rad) and swings through every
    # pose: no stops either (K_stop = D_stop = 0; the stops' energy balance is tested below)
    p = em.PlantParameters(Kt=0.0, Ke=0.0, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0, b=0.0, m_load=2.0,
                           K_stop=0.0, D_stop=0.0)
    stepper = em.Stepper(p)
    x = (1.2, -0.7, 0.5, -1.0, 0.0, 0.0)
    e0 = em.energy(p, x)
    drift = 0.0
    for _ in range(10000):                     # 10 s
        x = stepper.step(x, (0.0,) * 6, H)
        drift = max(drift, abs(em.energy(p, x) - e0))
    scale = abs(e0) + 0.5 * (abs(em.gravity(p, math.pi / 2, 0.0)[0]))
    assert drift / scale <= 1e-6, f"relative energy drift {drift / scale:.3g} over 10 s"


def test_energy_formula_is_independent_potential():
    p = em.PlantParameters(m_load=4.0)
    d = dict(ref.DEFAULTS, m_load=4.0)
    for q in [(0.1, 0.2), (1.0, -0.5), (2.5, 1.5)]:
        assert em.energy(p, (*q, 0.0, 0.0)) == pytest.approx(ref.potential(d, np.array(q)),
                                                             abs=1e-12)


@pytest.mark.parametrize("pose", [(0.6, 0.9), (-0.4, 1.3), (1.4, 0.2)])
def test_holding_current_keeps_the_arm_still(pose):
    p = em.PlantParameters(m_load=5.0)
    i1, i2 = em.holding_current(p, *pose)
    x = (*pose, 0.0, 0.0, i1, i2)
    stepper = em.Stepper(p)
    for _ in range(1000):
        x = stepper.step(x, (p.RA * i1, p.RA * i2, *pose, 0.0, 0.0), H)
    np.testing.assert_allclose(x[:2], pose, atol=1e-12, err_msg="arm moved under its holding current")
    np.testing.assert_allclose(x[2:], (0, 0, i1, i2), atol=1e-10)


def test_interaction_is_zero_when_poses_coincide_and_pulls_toward_the_wearer():
    p = em.PlantParameters()
    rng = np.random.default_rng(11)
    for _ in range(200):
        qM = rng.uniform(-2, 2, 2)
        F, T = em.interaction(p, qM, qM)
        assert F == (0.0, 0.0, 0.0) and T == (0.0, 0.0)
        delta = rng.normal(size=2) * 1e-3
        _, T = em.interaction(p, qM, qM + delta)
        # T_HM ~ J^T K_f J delta: positive work toward the wearer, never away
        assert float(np.dot(T, delta)) > 0.0
        np.testing.assert_allclose(T, ref.interaction_torque(ref.DEFAULTS, qM, qM + delta),
                                   rtol=1e-9, atol=1e-12)


def test_jacobian_matches_finite_differences_of_the_pose():
    p = em.PlantParameters()
    rng = np.random.default_rng(5)
    eps = 1e-6
    for _ in range(50):
        q = rng.uniform(-3, 3, 2)
        JT = np.array(em.jacobian_transpose(p, *q))
        fd = np.empty((2, 3))
        for k in range(2):
            dq = np.zeros(2)
            dq[k] = eps
            fd[k] = (np.array(em.end_pose(p, *(q + dq))) - np.array(em.end_pose(p, *(q - dq)))) / (2 * eps)
        np.testing.assert_allclose(JT, fd, atol=1e-8, err_msg=f"J^T at q={q}")


def test_locked_rotor_current_is_U_over_RA():
    # no torque (Kt = 0) and no wearer force: the rotor cannot turn, the current settles at U/RA
    p = em.PlantParameters(Kt=0.0, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0, RA=2.0)
    x = (0.0,) * 6
    stepper = em.Stepper(p)
    for _ in range(50):                        # 50 electrical time constants LA/RA
        x = stepper.step(x, (12.0, -6.0, 0.0, 0.0, 0.0, 0.0), 1e-3)
    assert x[4] == pytest.approx(12.0 / 2.0, rel=1e-12)
    assert x[5] == pytest.approx(-6.0 / 2.0, rel=1e-12)


def test_free_speed_is_U_over_Ke():
    # no gravity, spring or friction, and no mass on link 2 (only its rotational inertia), so
    # that M is constant and no Coriolis torque is left: each joint runs up to U = Ke dq; a free
    # rotor turns through 6 rad in the 3 s, so no stops (K_stop = D_stop = 0)
    p = em.PlantParameters(g=0.0, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0, Ke=4.0, m2=0.0, K_stop=0.0,
                           D_stop=0.0)
    x = (0.0,) * 6
    stepper = em.Stepper(p)
    for _ in range(3000):
        x = stepper.step(x, (8.0, 2.0, 0.0, 0.0, 0.0, 0.0), 1e-3)
    assert x[2] == pytest.approx(8.0 / 4.0, rel=1e-9)
    assert x[3] == pytest.approx(2.0 / 4.0, rel=1e-9)
    assert abs(x[4]) < 1e-8 and abs(x[5]) < 1e-8


@pytest.mark.parametrize("changes, match", [
    (dict(m1=-1.0), r"m1 = -1.0 kg is not physical: it must be >= 0"),
    (dict(l2=0.0), r"l2 = 0.0 m is not physical: it must be > 0"),
    (dict(LA=0.0), r"LA = 0.0 H is not physical: it must be > 0"),
    (dict(RA=-1.0), r"RA = -1.0 Ohm is not physical: it must be > 0"),
    (dict(m_load=-5.0), r"m_load = -5.0 kg is not physical: it must be >= 0"),
    (dict(lc1=0.5), r"lc1 = 0.5 m is not physical: the centre of mass must lie on the link"),
    (dict(Kf_x=math.nan), r"Kf_x = nan is not finite"),
])
def test_non_physical_parameters_are_refused(changes, match):
    with pytest.raises(em.ParameterError, match=match):
        em.Stepper(em.PlantParameters(**changes))


def test_a_diverging_state_is_an_error_not_garbage():
    # an inductance so small that RK4 at 0.1 ms is unstable: the state blows up
    stepper = em.Stepper(em.PlantParameters(LA=1e-9, R_brake=0.0))   # the drive on: STO unused
    x = (0.0,) * 6
    with pytest.raises(em.DivergenceError, match=r"the plant state diverged \(q1="):
        for _ in range(100):
            x = stepper.step(x, (10.0, 10.0, 0.0, 0.0, 0.0, 0.0), H)


def test_substeps_follow_the_communication_step():
    assert em.substeps(1e-3) == em.SUBSTEPS_PER_MS
    assert em.substeps(2.5e-3) == math.ceil(2.5 * em.SUBSTEPS_PER_MS)
    assert em.substeps(1e-6) == 1


def test_the_gravity_terms_come_from_one_pair_of_factors():
    """Eq. P1c typed once (gravity_factors): the torques, the potential and the folded
    constants of the compiled core all use the same two numbers."""
    p = em.PlantParameters(m_load=4.0)
    a, c = em.gravity_factors(p)
    q1, q2 = 0.4, 0.9
    assert em.gravity(p, q1, q2) == (a * math.sin(q1) + c * math.sin(q1 + q2),
                                     c * math.sin(q1 + q2))
    assert em.energy(p, (q1, q2, 0.0, 0.0)) == -a * math.cos(q1) - c * math.cos(q1 + q2)
    constants = dict(zip(em.CORE_CONSTANTS, em.core_constants(p)))
    assert (constants["Ga"], constants["Gc"]) == (a, c)
