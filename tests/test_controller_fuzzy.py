"""Tier 1: the fuzzy scheduler's fast path against scikit-fuzzy's own answers (README F1-F9).

skfuzzy's ``ControlSystemSimulation.compute`` is the reference. On 10,000 random inputs per
joint (inside and outside the universes) it is evaluated with array inputs, which is the same
``compute`` (one ``find_memberships`` and ``defuzz`` per element); that this batched path gives
the scalar answers is shown on 150 points per joint with one scalar ``compute`` per point.
"""
import math

import numpy as np
import pytest
from skfuzzy import control as ctrl
from skfuzzy import defuzz, interp_membership

import fuzzypd_rules as rules

# skfuzzy 0.5 calls np.maximum with 3 positional arguments (its own code, deprecated in numpy 2)
pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")

TOL = 1e-9          # fast path vs skfuzzy, on dKp [1] and dKd [s] (the brief's bound)
SPECS = (rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY)


@pytest.fixture(scope="module", params=SPECS, ids=lambda s: s.joint)
def system(request):
    spec = request.param
    cs, variables = rules.build_control_system(spec)
    return spec, cs, variables


def _random_inputs(spec, n, seed):
    """Half inside the universes, half up to 60 % beyond each end; plus exact grid points."""
    rng = np.random.default_rng(seed)
    (e_lo, e_hi), (d_lo, d_hi) = spec.T_e, spec.dT_e
    inside = n // 2
    te = np.concatenate([rng.uniform(e_lo, e_hi, inside),
                         rng.uniform(1.6 * e_lo, 1.6 * e_hi, n - inside)])
    dte = np.concatenate([rng.uniform(d_lo, d_hi, inside),
                          rng.uniform(1.6 * d_lo, 1.6 * d_hi, n - inside)])
    # peaks, midpoints and ends of the input sets, all combinations (81 points)
    e_pts = np.linspace(e_lo, e_hi, 9)
    d_pts = np.linspace(d_lo, d_hi, 9)
    ge, gd = np.meshgrid(e_pts, d_pts)
    return np.concatenate([te, ge.ravel()]), np.concatenate([dte, gd.ravel()])


def _skfuzzy_batch(cs, te, dte):
    sim = ctrl.ControlSystemSimulation(cs)
    sim.input["T_e"] = te
    sim.input["dT_e"] = dte
    sim.compute()
    return np.asarray(sim.output["delta_Kp"]), np.asarray(sim.output["delta_Kd"])


def test_table_1_is_decoded_as_in_model_md():
    # rows dT_e, columns T_e, term indices NM=0 .. PM=4 (docs/MODEL.md section 2)
    assert rules.DELTA_KP_RULES == ((0, 0, 1, 2, 3), (0, 1, 2, 3, 4), (0, 1, 2, 3, 4),
                                    (0, 1, 2, 3, 4), (1, 2, 3, 4, 4))
    assert rules.DELTA_KD_RULES == ((0, 1, 2, 3, 4), (0, 1, 2, 3, 4), (0, 1, 2, 3, 4),
                                    (1, 2, 3, 4, 4), (1, 2, 3, 4, 4))


def test_universes_are_the_papers():
    assert rules.SHOULDER_FUZZY.T_e == (-5.0, 5.0) and rules.SHOULDER_FUZZY.dT_e == (-3.0, 3.0)
    assert rules.SHOULDER_FUZZY.dKp == (0.0, 10.0) and rules.SHOULDER_FUZZY.dKd == (0.0, 0.2)
    assert rules.ELBOW_FUZZY.T_e == (-2.0, 2.0) and rules.ELBOW_FUZZY.dT_e == (-1.0, 1.0)
    assert rules.ELBOW_FUZZY.dKp == (0.0, 10.0) and rules.ELBOW_FUZZY.dKd == (0.0, 0.5)


def test_skfuzzy_system_has_five_even_triangles_and_25_rules(system):
    spec, cs, variables = system
    assert len(list(cs.rules)) == 25
    for label, (lo, hi) in (("T_e", spec.T_e), ("dT_e", spec.dT_e), ("delta_Kp", spec.dKp),
                            ("delta_Kd", spec.dKd)):
        var = variables[label]
        assert len(var.universe) == rules.UNIVERSE_POINTS
        assert tuple(var.terms) == rules.TERMS
        for k, term in enumerate(var.terms.values()):
            peak = lo + k * (hi - lo) / 4
            np.testing.assert_allclose(interp_membership(var.universe, term.mf, peak), 1.0,
                                       atol=1e-12, err_msg=f"{label}.{term.label} peak")
            for other in (peak - (hi - lo) / 4, peak + (hi - lo) / 4):
                if lo <= other <= hi:
                    np.testing.assert_allclose(interp_membership(var.universe, term.mf, other),
                                               0.0, atol=1e-12,
                                               err_msg=f"{label}.{term.label} foot")


@pytest.mark.slow
def test_fast_path_equals_skfuzzy_compute_on_10000_random_inputs(system):
    spec, cs, _ = system
    te, dte = _random_inputs(spec, 10_000, seed=7 if spec.joint == "shoulder" else 11)
    assert len(te) >= 10_000
    ref_kp, ref_kd = _skfuzzy_batch(cs, te, dte)
    infer = rules.make_fast_inference(spec)
    fast = np.array([infer(float(a), float(b))[:2] for a, b in zip(te, dte)])
    np.testing.assert_allclose(fast[:, 0], ref_kp, rtol=0, atol=TOL,
                               err_msg=f"{spec.joint} dKp: fast path vs skfuzzy compute")
    np.testing.assert_allclose(fast[:, 1], ref_kd, rtol=0, atol=TOL,
                               err_msg=f"{spec.joint} dKd: fast path vs skfuzzy compute")


@pytest.mark.slow
def test_batched_compute_equals_scalar_compute_and_fast_path_on_150_points(system):
    spec, cs, _ = system
    te, dte = _random_inputs(spec, 150, seed=3)
    te, dte = te[:150], dte[:150]
    ref_kp, ref_kd = _skfuzzy_batch(cs, te, dte)
    infer = rules.make_fast_inference(spec)
    sim = ctrl.ControlSystemSimulation(cs)
    for a, b, rkp, rkd in zip(te, dte, ref_kp, ref_kd):
        sim.input["T_e"] = float(a)
        sim.input["dT_e"] = float(b)
        sim.compute()
        kp, kd = sim.output["delta_Kp"], sim.output["delta_Kd"]
        assert abs(kp - rkp) <= TOL and abs(kd - rkd) <= TOL, (a, b)
        fkp, fkd, _ = infer(float(a), float(b))
        assert abs(fkp - kp) <= TOL, f"{spec.joint} dKp at ({a}, {b}): {fkp} vs {kp}"
        assert abs(fkd - kd) <= TOL, f"{spec.joint} dKd at ({a}, {b}): {fkd} vs {kd}"


def test_skfuzzy_building_blocks_reproduce_compute(system):
    """The centroid the fast path reproduces is skfuzzy's: interp_membership, fmin/fmax, defuzz
    on the universe plus the cut crossings (skfuzzy's own upsampling)."""
    spec, cs, v = system
    te, dte = _random_inputs(spec, 60, seed=5)
    ref_kp, _ = _skfuzzy_batch(cs, te[:60], dte[:60])
    for a, b, r in zip(te[:60], dte[:60], ref_kp):
        a = min(max(a, spec.T_e[0]), spec.T_e[1])
        b = min(max(b, spec.dT_e[0]), spec.dT_e[1])
        mu_e = [interp_membership(v["T_e"].universe, t.mf, a) for t in v["T_e"].terms.values()]
        mu_d = [interp_membership(v["dT_e"].universe, t.mf, b) for t in v["dT_e"].terms.values()]
        cuts = np.zeros(5)
        for j in range(5):
            for i in range(5):
                k = rules.DELTA_KP_RULES[j][i]
                cuts[k] = np.fmax(cuts[k], np.fmin(mu_e[i], mu_d[j]))
        out = v["delta_Kp"]
        x = out.universe
        extra = []
        for c, term in zip(cuts, out.terms.values()):
            mf = term.mf
            idx = np.where(np.diff(mf > c if c == 0 else mf >= c))[0]
            extra.extend(x[idx] + (c - mf[idx]) * (x[idx + 1] - x[idx]) / (mf[idx + 1] - mf[idx]))
        xx = np.union1d(x, extra)
        agg = np.zeros_like(xx)
        for c, term in zip(cuts, out.terms.values()):
            agg = np.fmax(agg, np.fmin(c, interp_membership(x, term.mf, xx)))
        assert abs(defuzz(xx, agg, "centroid") - r) <= TOL


def test_discretisation_term_is_needed_and_small():
    """skfuzzy's grid moves the centroid by up to ~1e-5 from the continuous Mamdani centroid:
    far above the 1e-9 match, so the fast path reproduces the grid (Eq. F9), not the ideal."""
    spec = rules.SHOULDER_FUZZY
    infer = rules.make_fast_inference(spec)
    rng = np.random.default_rng(1)
    worst = 0.0
    for a, b in zip(rng.uniform(-5, 5, 2000), rng.uniform(-3, 3, 2000)):
        kp, _, _ = infer(float(a), float(b))
        # cuts of the same rules, continuous centroid
        p, q = (a + 5) / 2.5, (b + 3) / 1.5
        i, j = min(int(p), 3), min(int(q), 3)
        u, w = p - i, q - j
        cuts = [0.0] * 5
        for (di, dj, strength) in ((0, 0, min(1 - u, 1 - w)), (1, 0, min(u, 1 - w)),
                                   (0, 1, min(1 - u, w)), (1, 1, min(u, w))):
            k = rules.DELTA_KP_RULES[j + dj][i + di]
            cuts[k] = max(cuts[k], strength)
        worst = max(worst, abs(kp - rules.continuous_centroid(spec.dKp, cuts)))
    assert 1e-7 < worst < 1e-3, worst


def test_saturation_flag_marks_clipped_inputs_only():
    infer = rules.make_fast_inference(rules.ELBOW_FUZZY)
    assert infer(0.3, -0.2)[2] is False
    assert infer(2.0, 1.0)[2] is False            # on the end: inside
    assert infer(2.0 + 1e-12, 0.0)[2] is True
    assert infer(0.0, -1.5)[2] is True
    # saturated input gives the answer at the universe's end (open end sets)
    assert infer(7.0, -4.0)[:2] == infer(2.0, -1.0)[:2]


def test_outputs_stay_inside_their_universes():
    for spec in SPECS:
        infer = rules.make_fast_inference(spec)
        for a in np.linspace(1.2 * spec.T_e[0], 1.2 * spec.T_e[1], 41):
            for b in np.linspace(1.2 * spec.dT_e[0], 1.2 * spec.dT_e[1], 41):
                kp, kd, _ = infer(float(a), float(b))
                assert spec.dKp[0] <= kp <= spec.dKp[1]
                assert spec.dKd[0] <= kd <= spec.dKd[1]


def test_resolution_must_put_peaks_and_midpoints_on_the_grid():
    with pytest.raises(ValueError, match="multiple of 8"):
        rules.make_fast_inference(rules.SHOULDER_FUZZY, points=101)


def test_fast_path_matches_skfuzzy_at_another_resolution():
    spec = rules.ELBOW_FUZZY
    cs, _ = rules.build_control_system(spec, points=41)
    te, dte = _random_inputs(spec, 400, seed=9)
    ref_kp, ref_kd = _skfuzzy_batch(cs, te, dte)
    infer = rules.make_fast_inference(spec, points=41)
    fast = np.array([infer(float(a), float(b))[:2] for a, b in zip(te, dte)])
    np.testing.assert_allclose(fast[:, 0], ref_kp, rtol=0, atol=TOL, err_msg="dKp, 41 points")
    np.testing.assert_allclose(fast[:, 1], ref_kd, rtol=0, atol=TOL, err_msg="dKd, 41 points")
    assert math.isfinite(float(fast.sum()))
