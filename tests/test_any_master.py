"""The closed loop is the same in every master: Gauss-Seidel, Jacobi, libcosim, FMPy's
``simulate_ssp``, and through the UDP bridge with a board one step late.

The controller is a digital controller (``controller_fmu/README.md`` "Timing"): no output
depends directly on an input, so the exchange order of a master can only change the plant's
``T_HM`` (direct feedthrough from ``q_H``, computed with the one-step-old ``q_H`` in Jacobi
order). The designs are robustly stable with one step of delay more than their own.
The runs are those of ``interop/any_master.py``, which prints the same figures as a table.
"""
import math

import numpy as np
import pytest

from conftest import ROOT
from interop import any_master as am

pytestmark = pytest.mark.fmu

LOADS = am.LOADS


@pytest.fixture(scope="module")
def system():
    path = am.DEFAULT_SSP                      # the shipped system, as users get it
    if not path.exists():
        pytest.skip("fmus/ExoSystem.ssp is not built: run 'make fmus'")
    return path


@pytest.fixture(scope="module")
def gs(system):
    return {m: am.run_ours(system, m, "gauss-seidel") for m in LOADS}


def check_bounds(get, ref, m_load, what):
    """Position RMS within 1.3x Gauss-Seidel per joint; voltage at its limit in <= 1 % of rows
    at 0 kg, else in no more than 1.5x Gauss-Seidel's share + 1 %."""
    rms, rms_gs = am.position_rms(get), am.position_rms(ref)
    assert np.all(rms <= 1.3 * rms_gs), f"{what}, {m_load:g} kg: {rms} vs Gauss-Seidel {rms_gs}"
    share, share_gs = am.limited_share(get), am.limited_share(ref)
    bound = 0.01 if m_load == 0.0 else 1.5 * share_gs + 0.01
    assert share <= bound, f"{what}, {m_load:g} kg: U limited in {share:.2%} of rows"
    if m_load == 0.0:
        assert share_gs <= 0.01


@pytest.mark.parametrize("m_load", LOADS)
def test_jacobi_tracks_as_gauss_seidel_does(system, gs, m_load):
    check_bounds(am.run_ours(system, m_load, "jacobi"), gs[m_load], m_load, "Jacobi")


def test_robustness_costs_at_most_twice_the_tracking_at_no_load(gs):
    rms = am.position_rms(gs[0.0])
    assert rms[0] <= 0.005 and rms[1] <= 0.007, rms


def test_jacobi_is_not_chaotic(system):
    """A one-ulp change of the amplitude moves a 3 s Jacobi run by no more than round-off."""
    a = am.run_ours(system, 0.0, "jacobi", math.pi / 3)
    b = am.run_ours(system, 0.0, "jacobi", math.nextafter(math.pi / 3, 2.0))
    for j in am.JOINTS:
        d = np.abs(a(f"plant.{j}.qM") - b(f"plant.{j}.qM")).max()
        assert d <= 1e-9, f"{j}: {d} rad"


def test_jacobi_t_hm_is_computed_from_the_one_step_old_q_h(system):
    """What results.csv holds in Jacobi order (README): T_HM(q_M(t_k), q_H(t_(k-1)))."""
    from cosim.exo import monolithic
    from plant_fmu import exoplant_model as plant
    r = am.run_ours(system, 0.0, "jacobi")
    p = plant.PlantParameters()
    for k in (1, 500, 2999):
        _, T = plant.interaction(p, (r("plant.shoulder.qM")[k], r("plant.elbow.qM")[k]),
                                 (r("human.shoulder.qH")[k - 1], r("human.elbow.qH")[k - 1]))
        np.testing.assert_allclose(T, (r("plant.shoulder.THM")[k], r("plant.elbow.THM")[k]),
                                   rtol=0, atol=1e-12)


def test_fmpy_simulate_ssp_runs_the_shipped_system_unchanged(system, gs, tmp_path):
    """FMPy's own SSP runner (Jacobi, time += h; component defaults: 0 kg)."""
    get = am.run_simulate_ssp(system, tmp_path)
    assert len(get("plant.shoulder.qM")) >= 3000
    check_bounds(get, gs[0.0], 0.0, "simulate_ssp")


def test_libcosim_runs_the_shipped_system_unchanged(system, gs, tmp_path):
    pytest.importorskip("libcosimpy")
    check_bounds(am.run_libcosim(system, 0.0, tmp_path), gs[0.0], 0.0, "libcosim")


@pytest.mark.parametrize("m_load", LOADS)
def test_a_board_one_step_late_keeps_the_bounds(gs, m_load):
    """hil/peer.py --latency-steps 1 behind the UDP bridge: two steps of delay in the loop;
    no deadline missed, no packet stale or malformed (run_late_board checks the counters)."""
    get = am.run_late_board(m_load)
    check_bounds(get, gs[m_load], m_load, "bridge + board one step late")
