"""tools/supervisor_margins.py's table: the shipped controller's runs and the PD baselines'
apart, each with its trips (the limits must hold for the shipped controller; a baseline's
trip says the baseline exceeds a limit)."""
import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import supervisor_margins as margins  # noqa: E402

from supervisor_fmu import safetysupervisor_model as sm  # noqa: E402

P = sm.SupervisorParameters()


def result(group, label, shipped, F, tripped=False, reason=0):
    r = dict(group=group, label=label, shipped=shipped, F=F, F_at=1.0, frozen=0,
             frozen_signal="Fx", tripped=tripped, reason=reason)
    for j in margins.JOINTS:
        r.update({f"{j}.THM": 1.0, f"{j}.q_min": 0.0, f"{j}.q_max": 0.0, f"{j}.dq": 1.0,
                  f"{j}.age": 0.001, f"{j}.saturated": 0.0, f"{j}.THM_residual": 0.0,
                  f"{j}.iA_residual": 0.0, f"{j}.opposes": 0})
    return r


def test_the_shipped_controller_is_the_fuzzy_pd():
    assert margins.shipped(dict(settings={"controller.fuzzy": True}))
    assert margins.shipped(dict(settings={}))                   # the FMU's default
    assert not margins.shipped(dict(settings={"controller.fuzzy": False}))
    assert not margins.shipped(dict(settings={"controller.fuzzy": True,     # a variant
                                              "controller.shoulder.Kp_star": 0.5}))
    from controller_fmu import fuzzypd_model
    own = fuzzypd_model.ControllerParameters().flat()["shoulder.Kp_star"]
    assert margins.shipped(dict(settings={"controller.fuzzy": True,         # its own, spelt
                                          "controller.shoulder.Kp_star": own}))


def test_the_table_puts_the_baselines_and_their_trips_apart():
    results = [result("paper", "pi3/10kg/fuzzy/gauss-seidel", True, 81.5),
               result("paper", "pi3/10kg/pd_zn/gauss-seidel", False, 445.5, True, sm.FORCE),
               result("map", "pd frequency=0.5", False, 140.0)]
    text = margins.table(results, P)
    ours, base = text.split("**The PD baselines and the fuzzy PD's variants")
    assert "81.5, 1.84x — pi3/10kg/fuzzy" in ours and "445.5" not in ours
    assert "tripped in 0 of 1 runs of the shipped controller" in ours
    assert "445.5, 0.337x EXCEEDED — pi3/10kg/pd_zn" in base
    assert ("tripped in 1 of 2 runs of the baselines: paper pi3/10kg/pd_zn/gauss-seidel "
            "(reason force)") in base
