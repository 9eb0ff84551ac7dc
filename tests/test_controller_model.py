"""Tier 1: the control law's pure functions against analytic results (README Eqs. 1-7)."""
import json
import math

import numpy as np
import pytest

import fuzzypd_model as m
import fuzzypd_rules as rules

H = 1e-3


def pd(**changes):
    """Conventional PD with round numbers, changes by FMI name."""
    values = {"fuzzy": False, "shoulder.Kp_star": 10.0, "shoulder.Kd_star": 0.05,
              "elbow.Kp_star": 8.0, "elbow.Kd_star": 0.02, "shoulder.Kp2": 0.25,
              "shoulder.Ki2": 150.0, "elbow.Kp2": 0.2, "elbow.Ki2": 100.0}
    values.update(changes)
    return m.ControllerParameters.from_flat(values)


# ------------------------------------------------------------------ parameters
def test_defaults_come_from_the_tuned_gains_file():
    tuned = m.load_tuned_gains()
    p = m.ControllerParameters()
    for joint in m.JOINTS:
        g = getattr(p, joint)
        assert g.Kp_star == tuned["fuzzy_pd"][joint]["Kp_star"]
        assert g.Kd_star == tuned["fuzzy_pd"][joint]["Kd_star"]
        assert g.Kp2 == tuned["inner_loop"][joint]["Kp2"]
        assert g.Ki2 == tuned["inner_loop"][joint]["Ki2"]
    assert p.fuzzy is True and p.U_max == 48.0 and p.T_f == 0.0


def test_every_tuned_case_loads_as_a_conventional_pd():
    tuned = m.load_tuned_gains()
    for case in tuned["conventional_pd"]:
        p = m.conventional_pd_parameters(case["m_load"], case["frequency"])
        assert p.fuzzy is False
        assert p.shoulder.Kp_star == case["shoulder"]["Kp"]
        assert p.elbow.Kd_star == case["elbow"]["Kd"]
    with pytest.raises(KeyError, match="no conventional PD tuned for m_load = 3 kg"):
        m.conventional_pd_parameters(3.0, 1 / 3)


@pytest.mark.parametrize("name, value, match", [
    ("shoulder.Kp_star", -1.0, r"shoulder.Kp_star = -1.0 1 is not admissible: it must be >= 0"),
    ("elbow.Ki2", -5.0, r"elbow.Ki2 = -5.0 V/\(N.m.s\) is not admissible"),
    ("U_max", 0.0, r"U_max = 0.0 V is not admissible: it must be > 0"),
    ("T_f", math.nan, r"T_f = nan is not finite"),
])
def test_inadmissible_parameters_are_refused_by_name(name, value, match):
    with pytest.raises(m.ParameterError, match=match):
        m.make_law(pd(**{name: value}))


def test_unknown_parameter_name_is_refused():
    with pytest.raises(m.ParameterError, match="unknown controller parameter.*shoulder.Kp_typo"):
        m.ControllerParameters.from_flat({"shoulder.Kp_typo": 1.0})


# ------------------------------------------------------------------ law
def test_sign_drives_the_motor_with_the_wearer():
    """Eq. 4: T_HM > 0 (wearer ahead, positive) gives T_u > 0 and U > 0."""
    ev = m.output(pd(), m.initial_state(), (2.0, -1.0), (0.0, 0.0))
    assert ev.T_u[0] == pytest.approx(10.0 * 2.0) and ev.U[0] > 0
    assert ev.T_u[1] == pytest.approx(8.0 * -1.0) and ev.U[1] < 0


def test_output_is_a_function_of_inputs_and_state_and_leaves_the_state_alone():
    p, s = pd(), m.initial_state()
    a = m.output(p, s, (1.0, 0.5), (0.3, 0.1))
    b = m.output(p, s, (1.0, 0.5), (0.3, 0.1))
    c = m.output(p, s, (1.2, 0.5), (0.3, 0.1))
    assert a == b and c.U[0] != a.U[0]
    # Eqs. 4-6 at the first point: D = 0, z = 0
    np.testing.assert_allclose(a.U[0], 0.25 * (10.0 * 1.0 - 0.3), rtol=1e-15)
    np.testing.assert_allclose(a.U[1], 0.2 * (8.0 * 0.5 - 0.1), rtol=1e-15)


def test_first_output_is_the_law_at_zero_inputs_with_no_voltage():
    for p in (pd(), m.ControllerParameters()):
        ev = m.first_output(m.make_law(p))
        assert ev == m.output(p, m.initial_state(), (0.0, 0.0), (0.0, 0.0))
        assert ev.U == (0.0, 0.0)


def test_derivative_is_zero_first_then_backward_difference():
    p = pd()
    s = m.initial_state()
    assert m.output(p, s, (1.0, 2.0), (0, 0)).dTHM == (0.0, 0.0)       # k = 0: no previous
    s = m.advance(p, s, (1.0, 2.0), (0, 0), H)
    ev = m.output(p, s, (1.5, 1.0), (0, 0))
    np.testing.assert_allclose(ev.dTHM, (0.5 / H, -1.0 / H), rtol=1e-12, err_msg="Eq. 2")
    np.testing.assert_allclose(ev.T_u, (10 * 1.5 + 0.05 * 500.0, 8 * 1.0 + 0.02 * -1000.0),
                               rtol=1e-12, err_msg="Eq. 4")
    # a different step size is used for the difference
    s = m.advance(p, s, (1.5, 1.0), (0, 0), 2 * H)
    np.testing.assert_allclose(m.output(p, s, (1.6, 1.0), (0, 0)).dTHM[0], 0.1 / (2 * H),
                               rtol=1e-12)


def test_derivative_filter_is_first_order_with_time_constant_T_f():
    T_f = 5e-3
    p = pd(T_f=T_f)
    s = m.advance(p, m.initial_state(), (0.0, 0.0), (0, 0), H)
    # ramp T_HM = r t: the filtered derivative approaches r as 1 - (T_f/(T_f+h))^k
    r = 3.0
    for k in range(1, 200):
        ev = m.output(p, s, (r * k * H, 0.0), (0, 0))
        s = m.commit(p, s, ev, (r * k * H, 0.0), H)
    expected = r * (1.0 - (T_f / (T_f + H)) ** 199)
    np.testing.assert_allclose(ev.dTHM[0], expected, rtol=1e-10, err_msg="Eq. 2, filtered")


def test_pi_step_response_matches_its_analytic_form_until_the_limit():
    """Eqs. 5-7: constant T_i = T0 gives U(t_k) = Kp2 T0 + Ki2 T0 t_k, then U = U_max."""
    p = pd(**{"shoulder.Kp_star": 0.0, "shoulder.Kd_star": 0.0})
    Kp2, Ki2, U_max = p.shoulder.Kp2, p.shoulder.Ki2, p.U_max
    T0 = 0.8                              # T_i = T_u - T_L with T_u = 0, T_L = -T0
    s = m.initial_state()
    U = []
    for k in range(600):
        ev = m.output(p, s, (0.0, 0.0), (-T0, 0.0))
        U.append(ev.U[0])
        s = m.commit(p, s, ev, (0.0, 0.0), H)
    t = np.arange(600) * H
    analytic = np.minimum(Kp2 * T0 + Ki2 * T0 * t, U_max)
    np.testing.assert_allclose(U, analytic, rtol=0, atol=1e-11, err_msg="PI step response")
    assert U[-1] == U_max and analytic[0] < U_max        # the limit is reached in the run


def test_anti_windup_recovers_as_soon_as_the_error_reverses():
    """Saturate for 2 s, then reverse T_i: U leaves the limit at once (conditional
    integration), where an unclamped integrator would stay saturated for seconds."""
    p = pd(**{"shoulder.Kp_star": 0.0, "shoulder.Kd_star": 0.0})
    Kp2, Ki2, U_max = p.shoulder.Kp2, p.shoulder.Ki2, p.U_max
    s = m.initial_state()
    for _ in range(2000):
        ev = m.output(p, s, (0.0, 0.0), (-5.0, 0.0))          # T_i = +5 N.m
        s = m.commit(p, s, ev, (0.0, 0.0), H)
    assert ev.U[0] == U_max
    assert s.z[0] <= U_max                                   # integrator bounded
    z_sat = s.z[0]
    naive_z = Ki2 * 5.0 * 2000 * H                           # 1500 V without anti-windup
    # reverse: T_i = -1 N.m
    U_after = []
    for _ in range(50):
        ev = m.output(p, s, (0.0, 0.0), (1.0, 0.0))
        U_after.append(ev.U[0])
        s = m.commit(p, s, ev, (0.0, 0.0), H)
    assert U_after[0] < U_max, "no recovery on the first step after the reversal"
    np.testing.assert_allclose(U_after[0], min(U_max, z_sat - Kp2 * 1.0), rtol=1e-12)
    # the naive integrator would need (naive_z - U_max) / (Ki2 * 1) seconds to come back
    assert (naive_z - U_max) / Ki2 > 5.0


def test_anti_windup_negative_limit_and_bound():
    p = pd(**{"elbow.Kp_star": 0.0, "elbow.Kd_star": 0.0})
    s = m.initial_state()
    for _ in range(3000):
        ev = m.output(p, s, (0.0, 0.0), (0.0, 10.0))           # T_i = -10 N.m
        s = m.commit(p, s, ev, (0.0, 0.0), H)
    assert ev.U[1] == -p.U_max and -p.U_max <= s.z[1] < 0


def test_conventional_pd_keeps_its_gains():
    p = pd()
    s = m.initial_state()
    rng = np.random.default_rng(0)
    for _ in range(500):
        THM = tuple(rng.normal(0, 20, 2))
        ev = m.output(p, s, THM, (0.0, 0.0))
        assert ev.Kp1 == (10.0, 8.0) and ev.Kd1 == (0.05, 0.02)
        assert ev.saturated == (False, False)
        s = m.commit(p, s, ev, THM, H)
    assert s.saturation_count == (0, 0)


def test_fuzzy_gains_are_the_scheduler_output_on_T_e_and_its_rate():
    """Eqs. 1-3: the fuzzy inputs are T_e = -T_HM and dT_e/dt = -D."""
    p = m.ControllerParameters.from_flat({
        "fuzzy": True, "shoulder.Kp_star": 10.0, "shoulder.Te_scale": 1.5,
        "shoulder.dTe_scale": 0.2, "shoulder.dKp_scale": 0.5, "shoulder.dKd_scale": 0.1})
    s = m.advance(p, m.initial_state(), (1.0, 0.2), (0, 0), H)
    ev = m.output(p, s, (1.001, 0.2), (0, 0))
    infer = rules.make_fast_inference(rules.SHOULDER_FUZZY)
    dKp, dKd, sat = infer(-1.5 * 1.001, -0.2 * (0.001 / H))
    np.testing.assert_allclose(ev.Kp1[0], 10.0 + 0.5 * dKp, rtol=1e-14)
    np.testing.assert_allclose(ev.Kd1[0], p.shoulder.Kd_star + 0.1 * dKd, rtol=1e-14)
    assert ev.saturated[0] == sat


LITERAL = {f"{j}.{k}": 1.0 for j in m.JOINTS
           for k in ("Te_scale", "dTe_scale", "dKp_scale", "dKd_scale")}


def test_saturated_fuzzy_inputs_are_counted_on_commit():
    p = m.ControllerParameters.from_flat(dict(LITERAL, fuzzy=True))    # docs/MODEL.md literally
    s = m.initial_state()
    for THM in ((0.0, 0.0), (9.0, 0.1), (0.0, 0.1), (0.0, 0.1)):
        ev = m.output(p, s, THM, (0.0, 0.0))
        s = m.commit(p, s, ev, THM, H)
    # shoulder: |T_e| = 9 > 5 at k = 1, |dT_e| = 9000 > 3 at k = 1 and 2; elbow: 100 > 1 at k = 1
    assert s.saturation_count == (2, 1)


@pytest.mark.parametrize("THM, TL, match", [
    ((math.nan, 0.0), (0.0, 0.0), r"input shoulder.THM = nan N.m is not finite"),
    ((0.0, math.inf), (0.0, 0.0), r"input elbow.THM = inf N.m is not finite"),
    ((0.0, 0.0), (-math.inf, 0.0), r"input shoulder.TL = -inf N.m is not finite"),
    ((0.0, 0.0), (0.0, math.nan), r"input elbow.TL = nan N.m is not finite"),
])
def test_non_finite_inputs_are_refused_by_name(THM, TL, match):
    with pytest.raises(m.NonFiniteInputError, match=match):
        m.output(m.ControllerParameters(), m.initial_state(), THM, TL)


def test_step_size_must_be_positive():
    with pytest.raises(ValueError, match="communicationStepSize = 0.0 s must be finite and > 0"):
        m.advance(pd(), m.initial_state(), (0, 0), (0, 0), 0.0)


def test_state_round_trips_through_json():
    p = m.ControllerParameters()
    s = m.initial_state()
    for k in range(20):
        s = m.advance(p, s, (math.sin(k), 8 * math.cos(k)), (0.1, 0.2), H)
    back = m.ControllerState.from_json(json.loads(json.dumps(s.to_json())))
    assert back == s and isinstance(back.z, tuple) and isinstance(back.saturation_count[0], int)
