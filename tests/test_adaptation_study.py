"""The adaptation study (paper --adaptation): its designs' parametrisation, the load pick-up
of the tuning loop, the comparison and its verdict, the tuned file it writes, its command
line's refusals (its report and README paragraph: test_adaptation_report.py)."""
import math
import shutil

import numpy as np
import pytest

from cosim.studies import adaptation as ad
from cosim.studies import adaptation_report as adr
from cosim.studies import tuning as tc
from test_cosim_cli import assert_one_line_error, run


REF = (2.0, 0.04, 2.0, 0.03)          # reference input scalings (Te, dTe) x 2
FIXED = (4.0, 0.017, 3.0, 0.016)      # a fixed PD: the adaptive bounds' corner


def test_the_adaptive_design_is_searched_by_the_upper_corner_of_its_reach_and_its_authority():
    x = np.log10([2.0, 2.5, 0.02, 1.2, 0.5, 3.0, 1.5, 0.015, 1.1, 0.8])
    g, inputs = ad.adaptive_gains(x, REF)
    box = tc.reachable_box(g)
    assert box[0] == pytest.approx((2.0 / 2.5, 2.0)), "Kp reaches Kp_hi / Kp_ratio .. Kp_hi"
    assert box[1] == pytest.approx((0.02 / 1.2, 0.02))
    assert box[2] == pytest.approx((3.0 / 1.5, 3.0))
    assert box[3] == pytest.approx((0.015 / 1.1, 0.015))
    assert ad.box_of("adaptive", x, REF) == box
    assert inputs == pytest.approx((1.0, 0.02, 1.6, 0.024)), "c x the reference, per joint"
    assert min(g) > 0.0, "Kp*, Kd* and the output scalings positive"
    p = ad.adaptive_params(x, REF)
    assert (p.shoulder.Kp_star, p.elbow.dKd_scale, p.elbow.Te_scale) == (g[0], g[7], inputs[2])
    lo, hi = zip(*ad.bounds("adaptive", FIXED))
    assert len(lo) == len(ad.names("adaptive")) == 10
    assert ad.names("adaptive")[1] == "shoulder.Kp_ratio"
    assert 10 ** hi[0] == pytest.approx(FIXED[0] * ad.CORNER_BOUNDS["Kp_hi"][1])
    assert 10 ** lo[7] == pytest.approx(FIXED[3] * ad.CORNER_BOUNDS["Kd_hi"][0])
    start = ad.start_point("adaptive", FIXED)
    assert np.all(start >= lo) and np.all(start <= hi)
    assert 10 ** start[1] >= ad.MIN_SPAN, "the start has the authority to span MIN_SPAN"


def test_the_reach_of_the_scheduler_is_the_centroids_range_and_a_dense_scan_stays_in_it():
    from controller_fmu import fuzzypd_rules as rules
    for spec in (rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY):
        (p_lo, p_hi), (d_lo, d_hi) = tc.output_reach(spec)
        w = spec.dKp[1] - spec.dKp[0]
        assert (p_lo, p_hi) == pytest.approx((spec.dKp[0] + w / 12, spec.dKp[0] + 11 * w / 12))
        w = spec.dKd[1] - spec.dKd[0]
        assert (d_lo, d_hi) == pytest.approx((spec.dKd[0] + w / 12, spec.dKd[0] + 11 * w / 12))
        infer = rules.make_fast_inference(spec)
        rng = np.random.default_rng(0)
        out = np.array([infer(a, b)[:2] for a, b in zip(
            rng.uniform(1.2 * spec.T_e[0], 1.2 * spec.T_e[1], 4000),
            rng.uniform(1.2 * spec.dT_e[0], 1.2 * spec.dT_e[1], 4000))])
        assert p_lo - 1e-12 <= out[:, 0].min() and out[:, 0].max() <= p_hi + 1e-12
        assert d_lo - 1e-12 <= out[:, 1].min() and out[:, 1].max() <= d_hi + 1e-12
    g = (1.0, 0.01, 2.0, 0.02, 0.1, 0.01, 0.2, 0.02)
    inner, outer = tc.reachable_box(g), tc.fuzzy_box(g)
    for (a, b), (c, d) in zip(inner, outer):
        assert c < a < b < d, "inside the universes' box, never at its ends"


class _Run:
    """What evaluate_task reads of a simulated cell."""

    def __init__(self, peak, span=2.5, rms=0.01):
        n = 11
        self.rms_position = np.array([rms, rms])
        self.rms_torque = np.array([1.0, 1.0])
        self.F = np.zeros((n, 2))
        self.F[3] = (0.6 * peak, 0.8 * peak)
        self.Kp = np.ones((n, 2))
        self.Kp[5] = span
        self.U = np.zeros((n, 2))
        self.THM = np.linspace(0.0, 1.0, 2 * n).reshape(n, 2)


def _fake(monkeypatch, radius, peaks, span=2.5):
    ran = []
    monkeypatch.setattr(tc, "robust_radius", lambda *a, **k: radius)

    def cell(params, c):
        ran.append(c[0])
        return _Run(peaks.get(c[0], 50.0), span)

    monkeypatch.setattr(ad, "simulate_cell", cell)
    return ran


def test_a_candidate_costs_the_tier_of_the_first_constraint_it_fails(monkeypatch):
    x = list(ad.start_point("adaptive", FIXED))
    task = dict(key="0", design="adaptive", x=x, ref=list(REF), map_corner=True)
    ran = _fake(monkeypatch, 1.02, {})
    r = ad.evaluate_task(task)
    assert r["J"] == pytest.approx(ad.UNSTABLE + 1.02) and not r["stable"] and ran == []
    ran = _fake(monkeypatch, 0.99, {"10 kg": 150.0})
    r = ad.evaluate_task(task)
    assert ran == ["10 kg"], "the 10 kg cell first; an unsafe cell ends the evaluation"
    assert r["stable"] and not r["safe"] and r["unsafe_cell"] == "10 kg"
    assert r["J"] == pytest.approx(ad.UNSAFE + 150.0 / ad.F_LIMIT)
    safety = [c[0] for c in ad.SAFETY_CELLS]
    ran = _fake(monkeypatch, 0.99, {"pick-up 0 -> 5 kg at 1.5 s": ad.F_LIMIT + 1e-9})
    r = ad.evaluate_task(task)
    assert ran == ["10 kg", *safety, "0 kg", "5 kg", "pick-up 0 -> 5 kg at 1.5 s"]
    assert not r["safe"]
    ran = _fake(monkeypatch, 0.99, {"10 kg at 1/2 Hz": ad.ISO_F_MAX + 1e-9})
    r = ad.evaluate_task(task)
    assert ran == ["10 kg", "10 kg at 1/2 Hz"], "the map's fastest motion at 10 kg next"
    assert r["unsafe_cell"] == "10 kg at 1/2 Hz" and r["J"] == pytest.approx(
        ad.UNSAFE + ad.ISO_F_MAX / ad.F_LIMIT)
    ran = _fake(monkeypatch, 0.99, {"10 kg at 1/2 Hz": 140.0})
    r = ad.evaluate_task(task)
    assert r["safe"] and r["safety_cells"]["10 kg at 1/2 Hz"] == 140.0, "the trip's own limit"
    ran = _fake(monkeypatch, 0.99, {"10 kg at 1/2 Hz": 400.0})
    r = ad.evaluate_task(dict(task, map_corner=False))
    assert r["safe"] and "10 kg at 1/2 Hz" not in ran, "not a constraint without --map-corner"
    ran = _fake(monkeypatch, 0.99, {"5 kg": ad.F_LIMIT}, span=1.5)
    r = ad.evaluate_task(task)
    assert r["safe"] and r["span"] == [1.5, 1.5] and r["shortfall"] == pytest.approx(0.5)
    assert r["J"] == pytest.approx(ad.SHORT + 0.5 + 0.1 * r["J_rms"]) and r["J_rms"] == 0.02
    assert [c["cell"] for c in r["cells"]] == [c[0] for c in ad.CELLS], "reported in order"
    _fake(monkeypatch, 0.99, {}, span=2.0)
    r = ad.evaluate_task(task)
    assert r["J"] == r["J_rms"] == pytest.approx(0.02) and r["peak_force"] == 50.0
    fixed = ad.evaluate_task(dict(key="1", design="fixed", x=list(np.log10(FIXED))))
    assert fixed["J"] == pytest.approx(0.02), "no span asked of the fixed PD"
    assert len(fixed["input_reference"]) == 4, "its 0 kg run gives the inputs' reference"


def test_the_force_limit_is_the_iso_limit_over_the_supervisors_margin():
    assert ad.F_LIMIT == pytest.approx(ad.ISO_F_MAX / ad.SUPERVISOR_MARGIN) == 120.0


@pytest.mark.slow
def test_a_robustly_stable_pd_that_presses_too_hard_at_10_kg_is_unsafe_without_more_runs():
    r = ad.evaluate_task(dict(key="0", design="fixed", x=list(np.log10([1.0, 0.016, 1.6,
                                                                         0.016]))))
    assert r["stable"] and not r["safe"] and r["unsafe_cell"] == "10 kg"
    assert r["peak_force"] > ad.F_LIMIT and "cells" not in r
    run = tc.simulate(ad.fixed_params(np.log10([1.0, 0.016, 1.6, 0.016])), 10.0)
    assert r["peak_force"] == ad.peak_force(run) == float(np.hypot(run.F[:, 0],
                                                                   run.F[:, 1]).max())


def test_the_pickup_changes_the_load_at_its_time_and_nothing_before():
    p = ad.fixed_params(ad.start_point("fixed"))
    plain = tc.simulate(p, 0.0)
    same = tc.simulate(p, 0.0, pickup=(1.5, 0.0))
    np.testing.assert_array_equal(same.qM, plain.qM)
    np.testing.assert_array_equal(same.time, plain.time)
    picked = tc.simulate(p, 0.0, pickup=(1.5, 5.0))
    k = 1500
    np.testing.assert_array_equal(picked.qM[:k + 1], plain.qM[:k + 1])
    assert not np.array_equal(picked.qM[k + 2:], plain.qM[k + 2:])
    assert picked.F.shape == (3001, 2)


def _rec(seed, J, positions):
    cells = [dict(cell=c[0], position=[p, p], torque=[10 * p, 10 * p], peak_force=50.0,
                  span=[2.1, 2.2], saturated=0.0) for c, p in zip(ad.CELLS, positions)]
    return dict(seed=seed, J=J, cells=cells, gains=[1.0, 0.02, 1.0, 0.02])


def test_the_adaptation_pays_only_beyond_the_optimisers_spread():
    adaptive = _rec(1, 0.02, [0.01, 0.01, 0.01, 0.01])
    fixed = [_rec(1, 0.0100, [0.0104, 0.0098, 0.0098, 0.0098]),
             _rec(2, 0.0102, [0.0104, 0.0098, 0.0098, 0.0098])]
    c = ad.compare(adaptive, fixed)
    assert c["best_fixed_seed"] == 1
    assert c["noise"] == pytest.approx(0.02)
    assert c["per_cell"][0]["gain"] == pytest.approx(1.04)
    assert c["pays"] == ["0 kg"], "4 % > 2 % of spread; 0.98 does not pay"
    assert "beats the best fixed PD" in adr.verdict(c) and "in 0 kg" in adr.verdict(c)
    fixed[1]["J"] = 0.0110                      # a spread of 10 %: nothing pays
    c = ad.compare(adaptive, fixed)
    assert c["pays"] == []
    assert adr.verdict(c).startswith("the adaptation does not beat the best fixed PD by more "
                                    "than the optimiser's spread (10 % of J) in any cell")


@pytest.mark.slow
def test_the_study_writes_the_adaptive_design_and_keeps_the_rest(tmp_path):
    path = tmp_path / "tuned_gains.toml"
    shutil.copy(tc.ctl.TUNED_GAINS_FILE, path)
    old = tc.ctl.load_tuned_gains(path)
    # a robustly stable adaptive design near the shipped one
    x = list(np.log10([2.0, 1.6, 0.0152, 1.02, 0.5, 2.9, 2.0, 0.0134, 1.15, 0.5]))
    cells = [dict(cell=c[0], peak_force=100.0) for c in ad.CELLS]
    rec = dict(adaptive=dict(x=x, ref=list(REF), J=1.2, J_rms=0.04, radius=0.999,
                             span=[1.6, 2.0], cells=cells),
               fixed=[dict(seed=1, J=0.02, J_rms=0.02, gains=[2.0, 0.02, 1.5, 0.015])],
               best_fixed_seed=1, noise=0.01)
    ad.write_tuned_gains(rec, path)
    new = tc.ctl.load_tuned_gains(path)
    g, inputs = ad.adaptive_gains(x, REF)
    assert new["fuzzy_pd"]["shoulder"]["Kp_star"] == g[0]
    assert new["fuzzy_pd"]["elbow"]["dKp_scale"] == g[6]
    assert new["fuzzy_pd"]["shoulder"]["Te_scale"] == inputs[0]
    assert new["fuzzy_pd"]["elbow"]["dTe_scale"] == inputs[3]
    for key in ("common_pd", "inner_loop", "method"):
        assert new[key] == old[key], f"{key} kept (the supervisor's fallback reads common_pd)"
    for a, b in zip(new["conventional_pd"], old["conventional_pd"]):   # gains kept, RMS anew
        assert {k: v for k, v in a.items() if k != "rms"} == \
            {k: v for k, v in b.items() if k != "rms"}
    fz = tc.simulate(tc.fuzzy_params(tc.base_from(new), g, inputs), 0.0)
    assert new["conventional_pd"][0]["rms"]["position_fuzzy"] == fz.rms_position.tolist()
    a = new["adaptation"]
    assert a["fixed_pd"]["elbow"] == {"Kp": 1.5, "Kd": 0.015}
    assert a["F_limit_N"] == ad.F_LIMIT and a["peak_force_N"] == [100.0] * 4
    assert a["kp_reach"]["shoulder"] == pytest.approx([2.0 / 1.6, 2.0])
    margins = new["delay_margin_ms"]["fuzzy"]
    assert len(margins) == 3 and min(margins) > 1.0, "robust with one step more: > 1 ms"
    Kp2, Ki2 = tc.pi_gains(tc.base_from(new))
    assert margins[0] == pytest.approx(1e3 * tc.delay_margin(0.0, tc.reachable_box(g), Kp2,
                                                                Ki2))
    text = path.read_text()
    assert text.startswith("# [fuzzy_pd] (all six per joint), [delay_margin_ms] fuzzy")
    assert f"Delay margins of that design: 0 kg {margins[0]:.3f} ms" in text
    assert text.count("# Tuned gains of the FuzzyPDController") == 1, "the old header kept"
    ad.write_tuned_gains(rec, path)         # again: one header of this study, not two
    assert path.read_text().count("cosim/run.py paper --adaptation --write-tuned") == 1


@pytest.mark.parametrize("args, match", [
    (["paper", "--write-tuned"], r"--write-tuned and --map-corner with --adaptation"),
    (["paper", "--map-corner"], r"--write-tuned and --map-corner with --adaptation"),
    (["paper", "--adaptation", "--sensitivity"], r"--adaptation goes with 'paper' \(not with "
                                                 r"--sensitivity\)"),
    (["paper", "--adaptation", "--jobs", "0"], r"--jobs 0: give"),
])
def test_the_adaptation_command_refuses_what_it_cannot_do(tmp_path, args, match):
    p = run(*args, "--out", tmp_path / "o")
    assert_one_line_error(p, 2, match)
    assert not (tmp_path / "o" / "adaptation.json").exists()


def test_the_adaptation_options_belong_to_paper(tmp_path):
    p = run("default", "--adaptation", "--out", tmp_path / "o")
    assert_one_line_error(p, 2, r"--adaptation: not an option of 'default'|--adaptation goes "
                                r"with 'paper'")
    assert not math.isnan(ad.F_LIMIT)


def test_the_readme_command_says_what_is_missing(tmp_path):
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "cosim.studies.adaptation", "--readme",
                        str(tmp_path / "none.json")], capture_output=True, text=True,
                       cwd=tc.ctl.TUNED_GAINS_FILE.parents[1])
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().startswith("python -m cosim.studies.adaptation: error: ")
    assert p.stderr.strip().endswith("run 'python cosim/run.py paper --adaptation' first")
