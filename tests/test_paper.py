"""The paper's analysis without FMUs (cosim/studies/paper.py): its event windows and the
counting of the claims."""
import numpy as np
import pytest

from cosim.studies import paper
from cosim.core.output import rms


# ----------------------------------------------------------------------------- events and claims
def test_event_times_are_the_wearers_direction_changes():
    case = paper.Case("x", 0.0, 1 / 3)
    np.testing.assert_allclose(paper.event_times(case, "shoulder", 3.0), [0.0, 0.75, 2.25],
                               err_msg="shoulder turns where cos(2 pi f t) = 0")
    np.testing.assert_allclose(paper.event_times(case, "elbow", 3.0),
                               [0.0, 0.75, 1.5, 2.25, 3.0],
                               err_msg="elbow also reverses at sin(2 pi f t) = 0")


def _fake(error_scale, torque_scale, case):
    t = np.arange(3001) * 1e-3
    qh = np.sin(2 * np.pi * case.frequency * t)
    e = error_scale * (0.01 + 0.05 * np.exp(-t / 0.05))
    cols = ["time", "human.shoulder.qH", "human.elbow.qH", "plant.shoulder.qM",
            "plant.elbow.qM", "plant.shoulder.THM", "plant.elbow.THM"]
    data = np.column_stack([t, qh, qh, qh - e, qh - e, torque_scale * e, torque_scale * e])
    m = {"rms_position_error": {j: rms(e) for j in paper.JOINTS},
         "rms_interaction_torque": {j: rms(torque_scale * e) for j in paper.JOINTS},
         "real_time_factor": 20.0}
    return dict(columns=cols, data=data, metrics=m, failure=None, wall_time_s=0.1)


def test_analysis_counts_the_cells_where_the_fuzzy_pd_wins_per_baseline():
    results = {}
    for amp in paper.AMPLITUDES:
        for case in paper.CASES:
            # the ZN PD twice the fuzzy PD's error, the optimised PD half of it
            for ctrl, scale in (("pd_zn", 2.0), ("pd", 0.5), ("fuzzy", 1.0)):
                r = _fake(scale, 10.0, case)
                r["key"] = (amp, case.key, ctrl, "gauss-seidel")
                results[r["key"]] = r
    A = paper.analyse(results, {(b, c.key): "tuned" for b in paper.BASELINES
                                for c in paper.CASES})
    for amp in paper.AMPLITUDES:
        for table in paper.TABLES:
            c = A["claims"][("zn", amp, table)]
            assert (c["fuzzy_better"], c["cells"]) == (6, 6), (amp, table)
            assert c["ratio_median"] == pytest.approx(2.0, rel=1e-12)
            c = A["claims"][("optimised", amp, table)]
            assert (c["fuzzy_better"], c["cells"]) == (0, 6), (amp, table)
            assert c["ratio_median"] == pytest.approx(0.5, rel=1e-12)
    e = A["events"][("zn", "pi3", "0kg", "shoulder")]
    assert e["ratio_events"] == pytest.approx(2.0) and e["ratio_smooth"] == pytest.approx(2.0)
    rows = [r for r in paper.verdict_rows(A) if r[2] != "peak_force"]
    assert len(rows) == 96 and {r[0] for r in rows} == {"zn", "optimised"}
    zn = next(r for r in rows if r[:5] == ("zn", "pi3", "table4", "5kg", "elbow"))
    assert zn[5] == pytest.approx(2.0 * zn[6], rel=1e-12)
