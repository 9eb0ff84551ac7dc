"""The controller closed on the default plant, with the tuned gains of tuned_gains.toml.

In-process: the plant's pure stepper and the controller's pure law in the monolithic loop of
``cosim.studies.tuning`` (the method of ``tools/tune_controller.py``: the loop the gains were tuned in). Through FMPy: ExoPlant.fmu and
FuzzyPDController.fmu driven as the master drives them, which must give the monolithic loop.
"""
import math

import numpy as np
import pytest

import fuzzypd_model as ctl
import fuzzypd_rules as rules
import humanmotion_model as human
from conftest import built_fmu
from cosim.studies import tuning as tune
from fmi_helpers import FmiLog, Fmu

CASES = {c["name"]: c for c in tune.CASES}
TUNED = ctl.load_tuned_gains()
RMS_BOUND = 0.03        # rad: position RMS (Eq. 16) below 1.7 deg in every case (paper: < 0.07)
#: the shipped fuzzy design (the adaptation study's: the scheduler with authority, which tracks
#: worse than a fixed PD at 5-10 kg): the paper's bound
RMS_BOUND_FUZZY = 0.07
#: the least scheduled-Kp span (max / min) over the default run the shipped design must keep
#: (the adaptation study's target is 2 : 1; tuned_gains.toml [adaptation] says what it reached:
#: on the wearer with the smooth reversal, Eq. H5, and the robustness map's 1/2 Hz cells under
#: the force limit, 1.43 : 1 shoulder and 1.61 : 1 elbow; the 2 : 1 candidates press >= 177 N.
#: A scheduler tuned into a constant, the 2-6 % the adaptation was filed for, fails this)
MIN_SPAN_SHIPPED = 1.4
SETTLED = 2.0           # |q_H - q_M| from 0.5 s after a direction change to the start of the
                        # next (the elbow's turn, Eq. H5, begins reversal / 2 before it), at
                        # most this many times the joint's RMS: no transient left, no limit cycle


def pd_for(case):
    return ctl.conventional_pd_parameters(case["m_load"], case["frequency"])


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, case in CASES.items():
        out[name, "fuzzy"] = tune.simulate(ctl.fuzzy_parameters(), case["m_load"],
                                           case["frequency"])
        out[name, "pd"] = tune.simulate(pd_for(case), case["m_load"], case["frequency"])
    return out


def _check_stable_and_tracking(run, case, label, bound=RMS_BOUND):
    """Position RMS bounded; from 0.5 s after each direction change of the wearer (the elbow's
    ``|sin|`` reverses every half period, at t = k / 2f) to the start of the next turn (Eq. H5:
    ``human.REVERSAL / 2`` before it) the error is small and U is off its limit: the transient
    has died out, no limit cycle."""
    err = run.qH - run.qM
    rms = run.rms_position
    assert np.all(rms < bound), f"{label}: position RMS {rms} rad"
    half = 0.5 / case["frequency"]
    phase = np.mod(run.time, half)
    settled = (phase >= 0.5) & (phase <= half - human.REVERSAL / 2)
    assert settled.sum() > 500
    worst = np.abs(err[settled]).max(axis=0)
    assert np.all(worst < SETTLED * rms), \
        f"{label}: |q_H - q_M| = {worst} rad in the settled phases, RMS {rms} rad"
    U_max = ctl.ControllerParameters().U_max
    assert np.abs(run.U[settled]).max() < U_max, f"{label}: U at its limit, settled phases"
    assert np.all(np.isfinite(run.U))


@pytest.mark.parametrize("name", list(CASES))
def test_fixed_fuzzy_gains_are_stable_and_track(runs, name):
    run = runs[name, "fuzzy"]
    _check_stable_and_tracking(run, CASES[name], f"fuzzy, {name}", RMS_BOUND_FUZZY)
    p = ctl.fuzzy_parameters()
    box = tune.reachable_box(_fuzzy_gains(p))
    for k, joint in enumerate(ctl.JOINTS):
        g = getattr(p, joint)
        lo, hi = box[2 * k]
        assert lo - 1e-12 <= run.Kp[:, k].min() and run.Kp[:, k].max() <= hi + 1e-12
        # it acts in every case (at 1/6 Hz, the slowest, the torque error stays small: over
        # less than a tenth of its reach); over the default run its whole reach: the test below
        assert np.ptp(run.Kp[:, k]) > 0.05 * (hi - lo), f"{joint}: the scheduler did not act"
        assert g.Kd_star - 1e-15 <= run.Kd[:, k].min()
    n = len(run.time) - 1
    if name == "0 kg, 1/3 Hz":          # the input scalings map the design's unloaded motion;
        assert max(run.state.saturation_count) < 0.5 * n    # under load, and at 1/6 Hz (not a
        # design cell: the shoulder's input clipped in 78 % of the steps) it is clipped more often
    if name == "0 kg, 1/3 Hz":          # the default run reaches the universes' ends
        assert 0 < min(run.state.saturation_count)


def ptp_share(kp, lo, hi) -> str:
    return f"{(kp.max() - kp.min()) / (hi - lo):.2%} of its reach [{lo:g}, {hi:g}]"


def test_the_scheduler_uses_its_authority_over_the_default_run(runs):
    """The shipped design's scheduled Kp spans what tuned_gains.toml's [adaptation] says (the
    adaptation study's kp_span_default) over the default run, from the bottom of its reach; a
    scheduler tuned into a constant (the issue's 2 %) fails this."""
    run = runs["0 kg, 1/3 Hz", "fuzzy"]
    adaptation = TUNED["adaptation"]
    for k, joint in enumerate(ctl.JOINTS):
        lo, hi = adaptation["kp_reach"][joint]
        kp = run.Kp[:, k]
        assert kp.max() / kp.min() == pytest.approx(adaptation["kp_span_default"][k],
                                                    rel=1e-12)
        assert kp.max() / kp.min() >= MIN_SPAN_SHIPPED, f"{joint}: span {kp.max() / kp.min()}"
        # from the bottom of its reach (on the smooth reversal, Eq. H5, the top is reached under
        # load: the default run covers 99.8 % of the shoulder's reach, 80 % of the elbow's)
        assert kp.min() == pytest.approx(lo, rel=1e-6), f"{joint}: {ptp_share(kp, lo, hi)}"
        assert kp.max() <= hi * (1 + 1e-12)


@pytest.mark.parametrize("name", list(CASES))
def test_conventional_pd_retuned_for_the_case_is_stable_tracks_and_keeps_its_gains(runs, name):
    run = runs[name, "pd"]
    _check_stable_and_tracking(run, CASES[name], f"PD, {name}")
    p = pd_for(CASES[name])
    assert np.all(run.Kp == [p.shoulder.Kp_star, p.elbow.Kp_star])
    assert np.all(run.Kd == [p.shoulder.Kd_star, p.elbow.Kd_star])
    assert run.state.saturation_count == (0, 0)


@pytest.mark.parametrize("name", list(CASES))
def test_rms_figures_in_the_tuned_file_are_reproduced(runs, name):
    entry = next(c for c in TUNED["conventional_pd"] if c["case"] == name)
    rms = entry["rms"]
    for kind, key in (("fuzzy", "fuzzy"), ("pd", "pd")):
        run = runs[name, kind]
        np.testing.assert_allclose(run.rms_position, rms[f"position_{key}"], rtol=1e-7,
                                   err_msg=f"{name}, {kind}: position RMS vs tuned_gains.toml")
        np.testing.assert_allclose(run.rms_torque, rms[f"torque_{key}"], rtol=1e-7,
                                   err_msg=f"{name}, {kind}: torque RMS vs tuned_gains.toml")


def _pi(p):
    return (p.shoulder.Kp2, p.elbow.Kp2), (p.shoulder.Ki2, p.elbow.Ki2)


def _fuzzy_gains(p):
    return (p.shoulder.Kp_star, p.shoulder.Kd_star, p.elbow.Kp_star, p.elbow.Kd_star,
            p.shoulder.dKp_scale, p.shoulder.dKd_scale, p.elbow.dKp_scale, p.elbow.dKd_scale)


def test_every_gain_the_scheduler_can_produce_is_robustly_stable_at_every_load():
    """Over the reachable gains (the centroid's range of each output universe: the design of
    cosim/studies/adaptation.py, tuning.reachable_box)."""
    p = ctl.fuzzy_parameters()
    g = _fuzzy_gains(p)
    Kp2, Ki2 = _pi(p)
    for m_load in (0.0, 5.0, 10.0):
        r = tune.robust_radius(m_load, tune.reachable_box(g), Kp2, Ki2)
        assert r < 1.0, f"{m_load} kg: worst spectral radius {r:.6f}"


def test_each_retuned_pd_is_robustly_stable_at_its_load():
    for case in CASES.values():
        p = pd_for(case)
        g = (p.shoulder.Kp_star, p.shoulder.Kd_star, p.elbow.Kp_star, p.elbow.Kd_star)
        r = tune.robust_radius(case["m_load"], [(v, v) for v in g], *_pi(p))
        assert r < 1.0, f"{case['name']}: worst spectral radius {r:.6f}"


def test_inner_loop_has_the_margins_it_was_designed_for_with_its_delay():
    """Step 1: 6 dB and 60 deg on z^-1 C(z) P(z); stable with one step of delay more."""
    pp = tune.plant.PlantParameters()
    p = ctl.fuzzy_parameters()
    Kp2, Ki2 = p.shoulder.Kp2, p.shoulder.Ki2
    assert (Kp2, Ki2) == (p.elbow.Kp2, p.elbow.Ki2)
    # the design's root finding ends within an ulp or two of the stored gains, by machine
    # (the BLAS under the matrix exponential): the stored gains are its output, not a neighbour
    assert tune.inner_loop_design(pp) == pytest.approx((Kp2, Ki2), rel=1e-13)
    gm, pm = tune.inner_loop_margins(pp, Kp2, Ki2)
    assert gm == pytest.approx(6.0, abs=1e-6) and pm == pytest.approx(60.0, abs=1e-6)
    assert tune.inner_loop_radius(pp, Kp2, Ki2, 2) < 1.0
    # the undelayed design this replaces (double pole at 0.2) has no margin left with it
    assert tune.inner_loop_margins(pp, 0.2551937884984870, 168.744182066061)[0] < 0.1


def test_inner_loop_radius_is_that_of_the_full_linearised_loop_without_the_outer_loop():
    """The armature-only model of step 1 against the whole linearised plant (back-EMF, arm):
    the electrical poles are the same to within the coupling, the arm adds slow ones."""
    pp = tune.plant.PlantParameters()
    Kp2, Ki2 = tune.inner_loop_design(pp)
    for delay_steps in (1, 2):
        A = tune.linear_loops(0.0)[0].matrix((0.0, 0.0), (0.0, 0.0), (Kp2, Kp2), (Ki2, Ki2),
                                              delay=delay_steps * tune.H)
        ev = np.abs(np.linalg.eigvals(A))
        assert np.max(ev) < 1.0 + 1e-9
        r = tune.inner_loop_radius(pp, Kp2, Ki2, delay_steps)
        assert np.min(np.abs(ev - r)) < 0.05, (delay_steps, r, np.sort(ev))


def test_a_fractional_delay_is_the_step_split_at_the_delay():
    """LinearLoop.matrix at 1.5 h: the plant sees c_(k-2) for h/2, then c_(k-1) for h/2;
    composed from two half steps of the same zero-order hold, independently."""
    loop = tune.linear_loops(5.0)[3]
    h = tune.H
    Kp, Kd, Kp2, Ki2 = (4.0, 3.0), (0.02, 0.015), (0.14, 0.14), (70.0, 70.0)
    A = loop.matrix(Kp, Kd, Kp2, Ki2, delay=1.5 * h)
    B = loop.matrix(Kp, Kd, Kp2, Ki2, delay=h)          # state [x, z, T, D, c_(k-1)]
    rng = np.random.default_rng(0)
    X = rng.normal(size=A.shape[0])
    Phi2, G2 = loop.zoh(h / 2)
    x = X[:6]
    c1, c2 = X[12:14], X[14:16]                          # c_(k-1), c_(k-2)
    x_end = Phi2 @ (Phi2 @ x + G2 @ c2) + G2 @ c1
    np.testing.assert_allclose((A @ X)[:6], x_end, rtol=1e-10, atol=1e-12)
    # the controller part does not depend on the delay
    Xb = np.concatenate([X[:12], c1])
    np.testing.assert_allclose((A @ X)[6:14], (B @ Xb)[6:14], rtol=1e-13, atol=1e-13)


def test_delay_margins_in_the_tuned_file_are_reproduced_and_at_least_one_step():
    dm = TUNED["delay_margin_ms"]
    p = ctl.fuzzy_parameters()
    Kp2, Ki2 = _pi(p)
    g = _fuzzy_gains(p)
    got = 1e3 * tune.delay_margin(0.0, tune.reachable_box(g), Kp2, Ki2)
    assert got == pytest.approx(dm["fuzzy"][0], abs=2e-3)
    # just beyond the margin some gain vector of the box is unstable, just inside none is
    corners = tune.linear._corners(tune.reachable_box(g))
    worst = [max(tune.spectral_radius(0.0, (a, c), (b, d), Kp2, Ki2, delay=tune.H + e * 1e-3)
                 for a, b, c, d in corners) for e in (got - 0.01, got + 0.01)]
    assert worst[0] < 1.0 < worst[1]
    step_ms = 1e3 * tune.H
    assert min(dm["fuzzy"]) >= step_ms and min(dm["common_pd"]) >= step_ms
    for case in TUNED["conventional_pd"]:
        assert case["delay_margin_ms"] >= step_ms, case["case"]


def test_papers_dkp_universe_as_printed_destabilises_the_delayed_loop():
    """Why dKp_scale < 1: the printed dKp universe spans 10, and a PD gain 10 above the fuzzy
    design's Kp* is unstable at 0 kg with the controller's own step of delay."""
    p = ctl.fuzzy_parameters()
    Kp2, Ki2 = _pi(p)
    span = rules.SHOULDER_FUZZY.dKp[1] - rules.SHOULDER_FUZZY.dKp[0]
    r = tune.spectral_radius(0.0, (p.shoulder.Kp_star + span, p.elbow.Kp_star + span),
                             (p.shoulder.Kd_star, p.elbow.Kd_star), Kp2, Ki2)
    assert r > 1.0, r


def test_papers_dkd_universe_as_printed_destabilises_the_default_plant():
    """Why dKd_scale < 1: the centre of the elbow's dKd universe (0.25 s, the answer at
    T_e = dT_e = 0) added to any Kd* >= 0 makes the loop unstable at 0 kg."""
    p = ctl.fuzzy_parameters()
    Kp2, Ki2 = _pi(p)
    kd_e = 0.0 + 0.5 * (rules.ELBOW_FUZZY.dKd[0] + rules.ELBOW_FUZZY.dKd[1])
    kd_s = 0.0 + 0.5 * (rules.SHOULDER_FUZZY.dKd[0] + rules.SHOULDER_FUZZY.dKd[1])
    r = tune.spectral_radius(0.0, (p.shoulder.Kp_star + 5, p.elbow.Kp_star + 5), (kd_s, kd_e),
                             Kp2, Ki2)
    assert r > 1.1, r


@pytest.mark.parametrize("b", [0.0, 1.0])
def test_ziegler_nichols_experiment_matches_the_linearised_loop(b):
    """The classic experiment in simulation (wearer held at the critical pose, P only) against
    the linearised loop on two plants: the loop's radius crosses 1 at Ku, the simulated
    oscillation decays just below Ku, grows just above it, and has the period Tu (2 %)."""
    p = ctl.fuzzy_parameters()
    Kp2, Ki2 = _pi(p)
    pp = tune.plant.PlantParameters(b=b)
    Ku, Tu, i = tune.ultimate_gain(pp, Kp2, Ki2)
    assert tune.spectral_radius(pp, (0.999 * Ku,) * 2, (0.0, 0.0), Kp2, Ki2) < 1.0
    assert tune.spectral_radius(pp, (1.001 * Ku,) * 2, (0.0, 0.0), Kp2, Ki2) > 1.0
    pose = tune.poses()[i]
    period, _ = tune.oscillation_experiment(pp, Ku, pose, Kp2, Ki2)
    assert period == pytest.approx(Tu, rel=0.02)
    below = tune.oscillation_experiment(pp, 0.97 * Ku, pose, Kp2, Ki2)[1]
    above = tune.oscillation_experiment(pp, 1.03 * Ku, pose, Kp2, Ki2)[1]
    assert below < 1.0 < above, (below, above)


def test_ziegler_nichols_pd_rule_is_applied_exactly():
    assert tune.zn_pd(2.0, 0.04) == (1.6, 1.6 * 0.04 / 8.0)
    zn = ctl.load_tuned_gains(ctl.ZN_GAINS_FILE)
    p = ctl.fuzzy_parameters()
    Kp2, Ki2 = _pi(p)
    for case in zn["conventional_pd"]:
        Kp, Kd = tune.zn_pd(case["Ku"], case["Tu"])
        for j in ("shoulder", "elbow"):
            assert case[j] == {"Kp": Kp, "Kd": Kd}, case["case"]
        assert case["Tu_simulated"] == pytest.approx(case["Tu"], rel=0.02), case["case"]
        # the file's Ku is the linearised loop's, on the file's plant (its [plant] table)
        pp = tune.plant.PlantParameters(m_load=case["m_load"], **zn.get("plant", {}))
        assert tune.ultimate_gain(pp, Kp2, Ki2)[0] == pytest.approx(case["Ku"], rel=1e-9)
    loads = {c["m_load"]: (c["Ku"], c["shoulder"]["Kp"]) for c in zn["conventional_pd"]}
    assert len(loads) == 3, "Ku depends on the load only: the 0 kg cases share their gains"


# ------------------------------------------------------------------ through FMPy
@pytest.mark.fmu
def test_cosimulation_of_both_fmus_equals_the_monolithic_loop():
    """Default case (fuzzy PD, 0 kg, 1/3 Hz, 3 s): ExoPlant.fmu + FuzzyPDController.fmu."""
    plant_fmu, ctl_fmu = Fmu(built_fmu("ExoPlant")), Fmu(built_fmu("FuzzyPDController"))
    log = FmiLog()
    h, n, A, f = tune.H, round(tune.STOP / tune.H), tune.AMPLITUDE, 1.0 / 3.0
    P = plant_fmu.slave("plant", log)
    C = ctl_fmu.slave("controller", log)
    try:
        pv, cv = plant_fmu.vr, ctl_fmu.vr
        p_u = [pv["shoulder.U"], pv["elbow.U"]]
        p_q = [pv["shoulder.qH"], pv["elbow.qH"], pv["shoulder.dqH"], pv["elbow.dqH"]]
        p_out = [pv["shoulder.THM"], pv["elbow.THM"], pv["shoulder.TL"], pv["elbow.TL"],
                 pv["shoulder.qM"], pv["elbow.qM"]]
        c_in = [cv["shoulder.THM"], cv["elbow.THM"], cv["shoulder.TL"], cv["elbow.TL"]]
        c_out = [cv["shoulder.U"], cv["elbow.U"]]
        for s in (P, C):
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
        wearer = human.paper_motion(A, f)          # with the HumanMotion FMU's onset (Eq. H4)
        P.setReal(p_q, list(wearer(0.0)))
        for s in (P, C):
            s.exitInitializationMode()
        rows = []
        for k in range(n + 1):
            t = k * h
            P.setReal(p_q, list(wearer(t)))
            THM_s, THM_e, TL_s, TL_e, qs, qe = P.getReal(p_out)
            C.setReal(c_in, [THM_s, THM_e, TL_s, TL_e])
            U = C.getReal(c_out)
            rows.append((qs, qe, THM_s, THM_e, U[0], U[1]))
            if k == n:
                break
            P.setReal(p_u, U)
            P.doStep(t, h)
            C.doStep(t, h)
    finally:
        for s in (P, C):
            s.terminate()
            s.freeInstance()
        plant_fmu.cleanup()
        ctl_fmu.cleanup()
    rows = np.array(rows)
    mono = tune.simulate(ctl.fuzzy_parameters(), 0.0, f)
    np.testing.assert_allclose(rows[:, 0:2], mono.qM, rtol=0, atol=1e-12, err_msg="q_M [rad]")
    np.testing.assert_allclose(rows[:, 2:4], mono.THM, rtol=0, atol=1e-8, err_msg="T_HM [N.m]")
    np.testing.assert_allclose(rows[:, 4:6], mono.U, rtol=0, atol=1e-8, err_msg="U [V]")
    assert not math.isnan(rows.sum())
