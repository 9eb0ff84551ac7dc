"""The adaptation study (paper --adaptation): its designs' parametrisation, the load pick-up
of the tuning loop, the comparison and its verdict, the tuned file it writes, its command
line's refusals."""
import math
import shutil

import numpy as np
import pytest

from cosim.studies import adaptation as ad
from cosim.studies import tuning as tc
from test_cosim_cli import assert_one_line_error, run


def test_the_adaptive_design_is_searched_by_its_authority():
    x = np.log10([2.0, 0.02, 1.5, 0.01, 1.0, 0.015, 3.0, 0.5])
    g = ad.adaptive_gains(x)
    assert g[:4] == pytest.approx((2.0, 0.02, 1.0, 0.015))
    assert g[4] == pytest.approx(1.5 * 2.0 / 10.0), "dKp_scale = authority Kp* / 10"
    assert g[6] == pytest.approx(3.0 * 1.0 / 10.0)
    box = ad.box_of("adaptive", x)
    assert box[0][1] / box[0][0] == pytest.approx(1.0 + 1.5), "Kp reaches (1 + r) Kp*"
    assert box[2][1] / box[2][0] == pytest.approx(1.0 + 3.0)
    lo, hi = zip(*ad.bounds("adaptive"))
    assert len(lo) == len(ad.names("adaptive")) == 8
    assert ad.names("adaptive")[2] == "shoulder.authority"
    assert 10 ** lo[2] == ad.MIN_AUTHORITY
    start = ad.start_point("adaptive")
    assert np.all(start >= lo) and np.all(start <= hi)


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
    assert "beats the best fixed PD" in ad.verdict(c) and "in 0 kg" in ad.verdict(c)
    fixed[1]["J"] = 0.0110                      # a spread of 10 %: nothing pays
    c = ad.compare(adaptive, fixed)
    assert c["pays"] == []
    assert ad.verdict(c).startswith("the adaptation does not beat the best fixed PD by more "
                                    "than the optimiser's spread (10 % of J) in any cell")


@pytest.mark.slow
def test_the_study_writes_the_adaptive_design_and_keeps_the_rest(tmp_path):
    path = tmp_path / "tuned_gains.toml"
    shutil.copy(tc.ctl.TUNED_GAINS_FILE, path)
    old = tc.ctl.load_tuned_gains(path)
    x = list(ad.start_point("adaptive"))
    rec = dict(adaptive=dict(x=x, J=0.05, radius=0.998, cells=[dict(span=[1.9, 1.8])]),
               fixed=[dict(seed=1, J=0.02, gains=[2.0, 0.02, 1.5, 0.015])],
               best_fixed_seed=1, noise=0.01)
    ad.write_tuned_gains(rec, path)
    new = tc.ctl.load_tuned_gains(path)
    g = ad.adaptive_gains(x)
    assert new["fuzzy_pd"]["shoulder"]["Kp_star"] == g[0]
    assert new["fuzzy_pd"]["elbow"]["dKp_scale"] == g[6]
    assert new["fuzzy_pd"]["shoulder"]["Te_scale"] == old["fuzzy_pd"]["shoulder"]["Te_scale"]
    for key in ("common_pd", "inner_loop", "method"):
        assert new[key] == old[key], f"{key} kept (the supervisor's fallback reads common_pd)"
    for a, b in zip(new["conventional_pd"], old["conventional_pd"]):   # gains kept, RMS anew
        assert {k: v for k, v in a.items() if k != "rms"} == \
            {k: v for k, v in b.items() if k != "rms"}
    fz = tc.simulate(tc.fuzzy_params(tc.base_from(new), g), 0.0)
    assert new["conventional_pd"][0]["rms"]["position_fuzzy"] == fz.rms_position.tolist()
    assert new["adaptation"]["fixed_pd"]["elbow"] == {"Kp": 1.5, "Kd": 0.015}
    margins = new["delay_margin_ms"]["fuzzy"]
    assert len(margins) == 3 and min(margins) > 1.0, "robust with one step more: > 1 ms"
    text = path.read_text()
    assert text.startswith("# [fuzzy_pd] Kp_star, Kd_star, dKp_scale, dKd_scale")
    assert "# Tuned gains of the FuzzyPDController" in text, "the old header kept below"


@pytest.mark.parametrize("args, match", [
    (["paper", "--write-tuned"], r"--write-tuned with --adaptation"),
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
    assert not math.isnan(ad.SPAN_PENALTY)
