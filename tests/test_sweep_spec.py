"""Sweep specs (cosim/studies/sweep_spec.py), run keys, PD gain lookup, runs.csv reading,
executors without FMUs (tier 1); the plan's points are tests/test_sweep_plan.py's."""
import os
import signal

import pytest

from cosim.studies import sweep as sw
from cosim.studies import tune
from cosim.studies.executors import DaskExecutor, ExecutorError, InlineExecutor, LocalExecutor
from cosim.core.master import Experiment

GAINS = {
    "inner_loop": {j: {"Kp2": 0.2, "Ki2": 20.0} for j in ("shoulder", "elbow")},
    "fuzzy_pd": {j: {"Kp_star": 30.0, "Kd_star": 0.4, "Te_scale": 1.0, "dTe_scale": 1.0,
                     "dKp_scale": 1.0, "dKd_scale": 1.0} for j in ("shoulder", "elbow")},
    "conventional_pd": [
        {"m_load": 0.0, "frequency": 1 / 3, "shoulder": {"Kp": 10.0, "Kd": 0.1},
         "elbow": {"Kp": 5.0, "Kd": 0.05}},
        {"m_load": 10.0, "frequency": 1 / 3, "shoulder": {"Kp": 20.0, "Kd": 0.2},
         "elbow": {"Kp": 6.0, "Kd": 0.06}},
    ],
}


def write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_every_shipped_spec_loads():
    names = sw.spec_names()
    assert {"robustness", "smoke", "bench", "tune", "sample"} <= set(names)
    for name in names:
        spec = sw.load_spec(name)
        assert spec.controllers and spec.parameters, name
    bench = sw.load_spec("bench")
    assert len(sw.points(bench)) * len(bench.controllers) == 24


@pytest.mark.parametrize("text, match", [
    ("controllers = [\"pd\", \"fuzy\"]", r"controllers must be some of pd, fuzzy"),
    ("[grid]\n\"plant.m_load\" = 5", r"\[grid\] plant.m_load must be a non-empty list"),
    ("[experiment]\nstop_tme = 1.0", r"unknown key 'stop_tme'; did you mean stop_time"),
    ("[experiment]\nstop_time = \"3\"", r"experiment.stop_time must be a number"),
    ("[experiment]\nalgorithm = \"euler\"", r"choose one of gauss-seidel, jacobi"),
    ("[grid]\n\"plant.m_load\" = [0]\n[sample]\nn = 3\nseed = 1\n\"plant.m_load\" = [0, 1]",
     r"\[grid\] or \[sample\], not both"),
    ("[sample]\nn = 3\n\"plant.m_load\" = [0, 1]", r"sample.seed must be a whole number"),
    ("[sample]\nn = 3\nseed = 1\n\"plant.m_load\" = [5, 1]", r"not a range \[low, high\]"),
    ("gird = 1", r"unknown key 'gird'; did you mean grid"),
    ("[grid\n", r"malformed TOML"),
])
def test_malformed_specs_are_refused_with_the_fix(tmp_path, text, match):
    with pytest.raises(sw.SweepError, match=match):
        sw.load_spec(write(tmp_path, text))


def test_unknown_spec_name_suggests_close_ones():
    with pytest.raises(sw.SweepError, match=r"did you mean robustness"):
        sw.load_spec("robustnes")


@pytest.mark.parametrize("item, match", [
    ("plant.m_load", r"expected INSTANCE.VARIABLE=V1,V2"),
    ("plant.m_load=0,,5", r"expected INSTANCE.VARIABLE=V1,V2"),
    ("m_load=0,5", r"expected INSTANCE.VARIABLE=V1,V2"),
])
def test_bad_grid_options(item, match):
    with pytest.raises(sw.SweepError, match=match):
        sw.parse_grid_option(item)


def test_grid_option_parses_expressions():
    name, values = sw.parse_grid_option("human.frequency=1/6, 1/3,0.5")
    assert name == "human.frequency"
    assert values == [1 / 6, 1 / 3, 0.5]


def test_run_key_is_stable_and_discriminating():
    exp = Experiment(stop_time=3.0)
    s = {"plant.m_load": 5.0, "controller.fuzzy": True, "human.frequency": 1 / 3}
    k = sw.run_key("fuzzy", s, exp)
    # the same run, settings in another order and as int: the same key (a hard-coded value:
    # keys must not change between versions, or a resumed sweep would redo everything)
    assert sw.run_key("fuzzy", dict(reversed(list(s.items()))), exp) == k
    assert sw.run_key("fuzzy", {**s, "plant.m_load": 5}, exp) == k
    assert k == "702e10adec186cd8"
    assert sw.run_key("pd", s, exp) != k
    assert sw.run_key("fuzzy", {**s, "plant.m_load": 5.0000001}, exp) != k
    assert sw.run_key("fuzzy", s, Experiment(stop_time=2.0)) != k


def test_pd_gains_tuned_case_nearest_case_and_no_tuned_case():
    g, note = sw.pd_gains(GAINS, 10.0, 1 / 3)
    assert note == "tuned"
    assert g == {"shoulder.Kp_star": 20.0, "shoulder.Kd_star": 0.2, "elbow.Kp_star": 6.0,
                 "elbow.Kd_star": 0.06}
    g, note = sw.pd_gains(GAINS, 7.0, 1 / 2)
    assert note == "nearest tuned case (10 kg, 0.3333 Hz)"
    assert g["shoulder.Kp_star"] == 20.0
    g, note = sw.pd_gains(GAINS, 2.0, 1 / 6)
    assert note == "nearest tuned case (0 kg, 0.3333 Hz)"
    g, note = sw.pd_gains({**GAINS, "conventional_pd": []}, 2.0, 1 / 6)
    assert note.startswith("initial gains")
    assert g["shoulder.Kp_star"] == 30.0


def test_controller_settings_set_every_gain_from_the_file():
    s, note = sw.controller_settings(GAINS, "fuzzy", 0.0, 1 / 3)
    assert s["controller.fuzzy"] is True and note == "fixed fuzzy gains"
    assert s["controller.elbow.Kd_star"] == 0.4 and s["controller.shoulder.Ki2"] == 20.0
    s, note = sw.controller_settings(GAINS, "pd", 0.0, 1 / 3)
    assert s["controller.fuzzy"] is False and note == "tuned"
    assert s["controller.shoulder.Kp_star"] == 10.0 and s["controller.elbow.Kp2"] == 0.2


def test_read_runs_cuts_a_torn_last_line(tmp_path):
    p = tmp_path / "runs.csv"
    p.write_text("key,controller,status\nabc,pd,ok\ndef,fuzzy,fa")
    cols, rows = sw.read_runs(p)
    assert cols == ["key", "controller", "status"]
    assert [r["key"] for r in rows] == ["abc"]
    assert p.read_text() == "key,controller,status\nabc,pd,ok\n"


def test_gains_file_round_trip(tmp_path):
    import tomllib
    data = dict(GAINS, common_pd={"shoulder": {"Kp": 1.0, "Kd": 0.1},
                                   "elbow": {"Kp": 2.0, "Kd": 0.2}})
    data["conventional_pd"] = [dict(e, case="x", rms={"position_pd": [0.1, 0.2]})
                               for e in GAINS["conventional_pd"]]
    path = tune.write_gains(tmp_path / "g.toml", data, ["header line", "", "second"])
    text = path.read_text()
    assert text.startswith("# header line\n#\n# second\n")
    assert tomllib.loads(text) == data


def test_executor_argument_errors():
    with pytest.raises(ExecutorError, match=r"expected tcp://HOST:PORT"):
        DaskExecutor("127.0.0.1:8786")
    with pytest.raises(ExecutorError, match=r"give 1 or more worker processes"):
        LocalExecutor(-1)


def _square(x, shared=None):
    if x == 3:
        raise ValueError("three is refused")
    return {"key": x, "value": x * x}


def _die_on_first_attempt(item, shared=None):
    """Kills its own worker the first time it sees ``item["marker"]`` missing."""
    marker = item["marker"]
    if item["kill"] and not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return {"key": item["key"]}


def _always_die(item, shared=None):
    if item["kill"]:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"key": item["key"]}


def _err(item, message):
    return {"key": item if not isinstance(item, dict) else item["key"], "error": message}


def test_inline_executor_records_a_task_error_and_goes_on():
    res = dict(InlineExecutor().map(_square, [1, 2, 3, 4], on_error=_err))
    assert res[1] == {"key": 2, "value": 4}
    assert res[2]["error"] == "ValueError: three is refused"
    assert res[3]["value"] == 16


def test_local_pool_resubmits_the_runs_of_a_killed_worker(tmp_path):
    items = [dict(key=k, kill=(k == 2), marker=str(tmp_path / "killed")) for k in range(6)]
    with LocalExecutor(2) as ex:
        res = dict(ex.map(_die_on_first_attempt, items, on_error=_err))
    assert sorted(r["key"] for r in res.values()) == list(range(6))
    assert not any("error" in r for r in res.values())
    assert ex.restarts == 1 and ex.lost_runs >= 1
    assert res[2]["attempts"] == 2


def test_a_run_that_always_kills_its_worker_is_failed_alone(tmp_path):
    items = [dict(key=k, kill=(k == 1)) for k in range(4)]
    with LocalExecutor(2) as ex:
        res = dict(ex.map(_always_die, items, on_error=_err))
    assert "died 3 times" in res[1]["error"] and "ran alone" in res[1]["error"]
    assert all("error" not in res[k] for k in (0, 2, 3)), res
    assert ex.restarts == 3
