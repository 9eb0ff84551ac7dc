"""The recorded variables (``record=``, ``--record``, a scenario's ``record``) and the exchange
that gets only the outputs something reads (cosim/core/reads.py, cosim/README.md section 3).

The selection is checked (one line naming the bad name and how to list the names); the
recorder writes only the selection, while the summary (RMS, the supervisor's trip, the peak
force) is computed as before; the gets ask each FMU only for what a connection, the recorder,
a fault or the summary reads; and the recorded values are bit-identical with reads-skipping
on and off, in both orders and both loops, with events, faults and a supervisor trip.
"""
import json
import re
import sys

import numpy as np
import pytest

from cli_helpers import RUN, call, one_line
from fmi_helpers import log_master_calls
from conftest import ROOT
from test_cosim_skip import CASES, case_setup, every_case

sys.path.insert(0, str(ROOT))
from cosim import api  # noqa: E402
from cosim.core import reads, ssp  # noqa: E402
from cosim.core.errors import ConfigurationError, ScenarioError  # noqa: E402
from cosim.core.manipulators import Fault  # noqa: E402
from cosim.core.master import Master  # noqa: E402
from cosim.core.output import ResultWriter, read_results  # noqa: E402
from cosim.exo.tracking import Tracking  # noqa: E402
from cosim.studies import scenarios  # noqa: E402

RECORD = ["plant.*.qM", "supervisor.tripped"]
LIST = "list the names with 'exo-cosim vars --causality output'"


# ============================================================================ no FMU
@pytest.mark.parametrize("record, message", [
    ("", "record '': an empty name; give names or shell-style patterns of outputs separated "
         f"by commas, e.g. 'INSTANCE.*.OUTPUT,INSTANCE.OUTPUT' ({LIST})"),
    ("plant.*.qM,,x", "record 'plant.*.qM,,x': an empty name"),
    ([], "record []: an empty name"),
    ([3], "record [3]: give names or shell-style patterns of outputs as strings"),
])
def test_a_malformed_record_is_refused_in_one_line(record, message):
    with pytest.raises(ConfigurationError, match=re.escape(message)):
        reads.patterns(record)


def test_patterns_split_at_commas():
    assert reads.patterns(" plant.*.qM , supervisor.tripped") == ("plant.*.qM",
                                                                  "supervisor.tripped")
    assert reads.patterns(None) is None


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_the_writer_writes_the_recorded_columns_and_counts_every_one(tmp_path, fmt):
    cols = ["time", "human.shoulder.qH", "plant.shoulder.qM", "human.elbow.qH",
            "plant.elbow.qM", "x"]
    block = np.arange(18, dtype=float).reshape(3, 6)
    w = ResultWriter(tmp_path / f"r.{fmt}", cols, fmt, recorded=["time", "x"],
                     observers=[Tracking(cols)])
    w(block, 0)
    w.close()
    names, data = read_results(tmp_path / f"r.{fmt}")
    assert names == ["time", "x"] and data.tobytes() == block[:, [0, 5]].tobytes()
    # the statistics see the columns not written
    assert w.stats.metrics()["max_abs_position_error"] == {"shoulder": 1.0, "elbow": 1.0}


# ============================================================================ built system
@pytest.fixture(scope="module")
def default_system():
    sc = scenarios.load("default").with_options(stop_time=0.8)
    return sc, ssp.read(sc.system)


def _master(sc, system, **kw):
    return Master(system, sc.parameters, sc.experiment, progress=False, **kw)


@pytest.mark.fmu
@pytest.mark.parametrize("record, message", [
    (["plant.shoulder.qX"], "record 'plant.shoulder.qX': no output of the system matches it; "
                            "did you mean plant.shoulder.qM, plant.shoulder.dqM, "
                            f"plant.shoulder.iA? ({LIST}; patterns are shell-style, e.g. "
                            "'INSTANCE.*.OUTPUT')"),
    (["plant.m_load"], "record 'plant.m_load': plant.m_load is a parameter, not an output; "
                       f"only outputs are recorded ({LIST})"),
    (["plant.*.qM", "nobody.*"], "record 'nobody.*': no output of the system matches it ("),
])
def test_an_unknown_recorded_name_is_refused_naming_it(default_system, record, message):
    sc, system = default_system
    with pytest.raises(ConfigurationError, match=re.escape(message)):
        _master(sc, system, record=record)


@pytest.mark.fmu
def test_only_what_something_reads_is_a_column(default_system):
    sc, system = default_system
    every = _master(sc, system)
    some = _master(sc, system, record=RECORD)
    summary = _master(sc, system, record=RECORD, reads=scenarios.SUMMARY_READS)
    assert every.recorded == every.columns
    assert some.recorded == summary.recorded == ["time", "plant.shoulder.qM", "plant.elbow.qM",
                                                 "supervisor.tripped"]
    skipped = set(every.columns) - set(some.columns)
    # nothing connects the controller's gains and saturation counts nor the supervisor's
    # latch but tripped: not got, unless the summary reads them
    assert skipped == {f"controller.{j}.{v}" for j in ("shoulder", "elbow")
                       for v in ("Kp", "Kd", "saturation_count")} | {
        f"supervisor.{v}" for v in ("mode", "reason", "reason_joint", "trip_time")}
    assert set(every.columns) - set(summary.columns) == {
        f"controller.{j}.{v}" for j in ("shoulder", "elbow")
        for v in ("Kp", "Kd", "saturation_count")}
    # a fault reads its output; skipping off gets everything
    faulted = _master(sc, system, record=RECORD,
                      faults=[Fault("bias", "controller.elbow.Kp", 0.1, bias=1.0)])
    assert "controller.elbow.Kp" in faulted.columns
    assert _master(sc, system, record=RECORD, skip_reads=False).columns == every.columns


@every_case
def test_recorded_values_are_bit_identical_with_reads_skipping_on_and_off(
        monkeypatch, default_system, case, algorithm, loop):
    sc, system = case_setup(monkeypatch, default_system, algorithm, loop)
    kw = dict(CASES[case], record=RECORD + ["controller.*.U"])
    on = _master(sc, system, skip_reads=True, **kw).run()
    off = _master(sc, system, skip_reads=False, **kw).run()
    assert on.exchange == off.exchange == ("python" if loop == "python" else "compiled")
    assert on.failure is None and off.failure is None, (on.failure, off.failure)
    assert on.recorded == off.recorded
    assert len(on.columns) < len(off.columns)
    for c in on.columns:         # the recorded ones and every other column got
        assert on[c].tobytes() == off[c].tobytes(), c
    if case == "supervisor trip":
        assert on["supervisor.tripped"][-1] == 1.0


@pytest.mark.fmu
def test_the_gets_ask_only_for_the_outputs_read(default_system, monkeypatch):
    """Every fmi2GetReal of the stepping loop, logged through wrapped FMU functions: with
    reads-skipping, the controller is asked for its two voltages only (its gains and
    saturation counts are read by nothing), with skipping off for all of its outputs."""
    sc, system = default_system
    sc = sc.with_options(stop_time=0.01)
    log = []
    log_master_calls(monkeypatch, log, what=("get",))
    variables = system.components["controller"].variables
    got = {}
    for skip in (True, False):
        log.clear()
        r = _master(sc, system, record=["plant.*.qM"], reads=scenarios.SUMMARY_READS,
                    skip_reads=skip).run()
        assert r.failure is None
        calls = [vrs for inst, vrs in log if inst == "controller"]
        assert len(calls) == 1 + len(r.data)          # initialization, then every point
        assert len(set(calls)) == 1
        got[skip] = {v.name for v in variables.values() if v.valueReference in calls[0]
                     and v.causality == "output"}
    assert got[True] == {"shoulder.U", "elbow.U"}
    assert got[False] == {v.name for v in system.components["controller"].outputs
                          if v.type == "Real"}


@pytest.mark.fmu
def test_run_py_record_writes_the_selection_and_the_whole_summary(tmp_path):
    full, some = tmp_path / "full", tmp_path / "some"
    p = call(RUN, "default", "--stop-time", "0.3", "--no-plots", "--out", full)
    assert p.returncode == 0, p.stderr
    p = call(RUN, "default", "--stop-time", "0.3", "--out", some, "--record",
             "plant.*.qM,supervisor.tripped")
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip() == ("run.py: note: no plots.png: it draws human.*.qH, plant.*.qM "
                                "and plant.*.THM, which --record leaves out")
    names, data = read_results(some / "results.csv")
    assert names == ["time", "plant.shoulder.qM", "plant.elbow.qM", "supervisor.tripped"]
    all_names, all_data = read_results(full / "results.csv")
    assert data.tobytes() == all_data[:, [all_names.index(c) for c in names]].tobytes()
    assert list(json.loads((some / "results.units.json").read_text())["columns"]) == names
    m_full, m_some = (json.loads((d / "metrics.json").read_text()) for d in (full, some))
    for key in ("rms_position_error", "rms_interaction_torque", "supervisor",
                "peak_interaction_force"):
        assert m_some[key] == m_full[key], key
    assert not (some / "plots.png").exists()


@pytest.mark.fmu
def test_run_py_refuses_an_unknown_recorded_name(tmp_path):
    p = call(RUN, "default", "--stop-time", "0.01", "--out", tmp_path / "o", "--record",
             "plant.*.qM,plant.Fz")
    one_line(p, 2, re.escape("run.py: error: record 'plant.Fz': no output of the system "
                             "matches it; did you mean plant.Tz, plant.Fy, plant.Fx? (" + LIST))
    assert not (tmp_path / "o" / "results.csv").exists()


@pytest.mark.fmu
def test_a_scenario_file_and_the_api_choose_the_recorded_columns(tmp_path):
    path = tmp_path / "few.toml"
    path.write_text('record = ["plant.elbow.qM"]\n[experiment]\nstop_time = 0.05\n'
                    '[parameters]\n"plant.m_load" = 0.0\n')
    sc = scenarios.load(path)
    assert sc.record == ("plant.elbow.qM",)
    master = scenarios.prepare(sc)
    assert master.recorded == ["time", "plant.elbow.qM"]
    files = api.load(path).run().save(tmp_path / "api", plots=False)
    assert read_results(files["results"])[0] == ["time", "plant.elbow.qM"]
    r = api.load("default").run(stop_time=0.05, record="human.*")
    human = master.system.components["human"].outputs
    assert r.run.recorded == ["time"] + [f"human.{v.name}" for v in human if v.type == "Real"]
    assert "rms_position_error" in r.metrics
    bad = tmp_path / "bad.toml"
    bad.write_text('record = "plant.elbow.qM"\n[parameters]\n')
    with pytest.raises(ScenarioError, match=re.escape(
            f"{bad}: record must be a list of output names or patterns in quotes, e.g. "
            "record = [\"plant.*.qM\", \"supervisor.tripped\"], got 'plant.elbow.qM'")):
        scenarios.load(bad)


@pytest.mark.fmu
def test_faults_given_as_a_generator_are_read_once(default_system):
    sc, system = default_system
    master = _master(sc, system, record=RECORD,
                     faults=(f for f in [Fault("bias", "controller.elbow.Kp", 0.1, bias=1.0)]))
    assert len(master.faults) == 1 and "controller.elbow.Kp" in master.columns


@pytest.mark.fmu
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_fail_safe_continuation_records_the_same_with_reads_skipping_on_and_off(
        default_system, algorithm):
    """The controller refuses a NaN (its doStep fails) and the run goes on without it, its
    voltages held at 0 V: the recorded columns are the same bits with skipping on and off."""
    from cosim.studies.faults import without_supervisor
    sc, system = default_system
    system = without_supervisor(system)
    sc = sc.with_options(algorithm=algorithm, stop_time=0.3)
    kw = dict(record=["controller.*.U", "plant.*.qM"], reads=scenarios.SUMMARY_READS,
              faults=[Fault("nan", "plant.elbow.THM", 0.15)],
              fail_safe={"controller": {"shoulder.U": 0.0, "elbow.U": 0.0}})
    on, off = (_master(sc, system, skip_reads=s, **kw).run() for s in (True, False))
    assert on.failure is None and [c["step"] for c in on.continued] == [150]
    assert on.continued == off.continued and len(on.columns) < len(off.columns)
    for c in on.recorded:
        assert on[c].tobytes() == off[c].tobytes(), c
    assert (on["controller.elbow.U"][151:] == 0).all()


@pytest.mark.fmu
def test_the_live_view_gets_its_signals_whatever_is_recorded(default_system):
    import argparse

    from cosim.cli import run as cli
    from cosim.live.feed import SIGNALS
    sc, system = default_system
    reads_ = cli._live_reads(argparse.Namespace(live=True, live_bind=None))
    assert cli._live_reads(argparse.Namespace(live=False, live_bind=None)) == ()
    master = _master(sc, system, record=["plant.*.qM"], reads=reads_)
    shown = {c for _, c in SIGNALS if c} & set(_master(sc, system).columns)   # the system's
    assert len(shown) == 16 and shown <= set(master.columns)
