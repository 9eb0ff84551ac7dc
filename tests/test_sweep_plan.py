"""A sweep's plan (cosim/studies/sweep_plan.py): the grid's product and the seeded sample
(tier 1), every value checked against the model descriptions before any run and the runs
(points x controllers) with the gains they take (the built system's descriptions)."""
import pytest

from cosim.core import ssp
from cosim.core.errors import ConfigurationError
from cosim.studies import sweep as sw
from cosim.studies import sweep_plan
from cosim.studies.errors import SweepError

from test_sweep_spec import GAINS, write


def test_cartesian_product_and_seeded_sample(tmp_path):
    spec = sw.load_spec(write(tmp_path, "[grid]\n\"plant.m_load\" = [0, 5]\n"
                                        "\"human.frequency\" = [\"1/3\", \"1/2\", \"1/6\"]\n"))
    pts = sw.points(spec)
    assert len(pts) == 6
    assert {(p["plant.m_load"], p["human.frequency"]) for p in pts} == {
        (m, f) for m in (0.0, 5.0) for f in (1 / 3, 1 / 2, 1 / 6)}
    sample = sw.load_spec(write(tmp_path, "[sample]\nn = 5\nseed = 3\n\"plant.m_load\" = [0, 10]\n"
                                          "\"human.frequency\" = [\"1/6\", \"1/2\"]\n", "s.toml"))
    a, b = sw.points(sample), sw.points(sample)
    assert a == b, "a seeded sample must be the same on every run"
    assert all(0 <= p["plant.m_load"] <= 10 and 1 / 6 <= p["human.frequency"] <= 0.5 for p in a)
    other = sw.spec_from_dict({"sample": {"n": 5, "seed": 4, "plant.m_load": [0, 10],
                                          "human.frequency": ["1/6", "1/2"]}})
    assert sw.points(other) != a


def test_the_sweep_module_offers_the_plan_under_its_old_names():
    assert sw.points is sweep_plan.points and sw.plan is sweep_plan.plan
    assert sw.system_path is sweep_plan.system_path


@pytest.fixture(scope="module")
def system(ssp_path):
    return ssp.read(ssp_path)


@pytest.mark.fmu
def test_the_plan_is_points_times_controllers_with_each_ones_gains(system):
    spec = sw.spec_from_dict({"grid": {"plant.m_load": [0, 10]},
                              "fixed": {"human.frequency": "1/3"}})
    runs = sweep_plan.plan(spec, system, GAINS)
    assert [(r.controller, r.params["plant.m_load"]) for r in runs] == [
        ("pd", 0.0), ("fuzzy", 0.0), ("pd", 10.0), ("fuzzy", 10.0)]
    pd10 = runs[2]
    assert pd10.settings["controller.shoulder.Kp_star"] == 20.0       # the 10 kg tuned case
    assert pd10.settings["controller.fuzzy"] is False
    assert runs[1].settings["controller.shoulder.Kp_star"] == 30.0    # the file's fuzzy gains


@pytest.mark.fmu
@pytest.mark.parametrize("data, match", [
    ({"grid": {"controller.fuzzy": [0, 1]}}, r"controller.fuzzy is chosen by --controllers"),
    ({"grid": {"plant.m_load": [-1.0]}}, r"grid value of plant.m_load: .*out of range"),
    ({"sample": {"n": 2, "seed": 1, "plant.m_load": [-5, 5]}},
     r"sample range of plant.m_load: .*out of range"),
    ({"grid": {"plant.m_load": [5, 5.0]}}, r"the same run twice"),
])
def test_what_the_plan_refuses_before_any_run(system, data, match):
    with pytest.raises(SweepError, match=match) as err:
        sweep_plan.plan(sw.spec_from_dict(data), system, GAINS)
    assert err.value.exit_status == 2


@pytest.mark.fmu
def test_an_unknown_variable_is_refused_naming_it(system):
    with pytest.raises(ConfigurationError, match=r"plant\.m_laod") as err:
        sweep_plan.check_names(system, ["plant.m_laod"])
    assert err.value.exit_status == 2
