"""One batch experiment (cosim/studies/batch.py) on its own, without FMUs: run keys, the plan,
a run's task, its row of runs.csv, the runs table's refusals, execution on an executor."""
import hashlib
import json
import math

import pytest

from cosim.core.master import Experiment
from cosim.studies import batch
from cosim.studies.executors import InlineExecutor
from cosim.studies.sweep import SweepError

EXP = Experiment(0.0, 3.0, 1e-3, "gauss-seidel")
SETTINGS = {"plant.m_load": 5, "controller.fuzzy": False, "human.amplitude": "pi/3"}


# ----------------------------------------------------------------------------- keys
def test_a_run_key_hashes_the_controller_the_canonical_settings_and_the_experiment():
    doc = dict(controller="pd", experiment=["0.0", "3.0", "0.001", "gauss-seidel"],
               settings={"controller.fuzzy": False, "human.amplitude": "pi/3",
                         "plant.m_load": "5.0"})
    want = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
    assert batch.run_key("pd", SETTINGS, EXP) == want == "4a8031c775a698ca"   # runs.csv keys
    # 5 and 5.0 are one setting, the order of the settings does not matter, a bool is no 1
    assert batch.run_key("pd", dict(reversed(list({**SETTINGS, "plant.m_load": 5.0}.items()))),
                         EXP) == want
    assert batch.run_key("pd", {**SETTINGS, "controller.fuzzy": 0}, EXP) != want
    assert batch.run_key("fuzzy", SETTINGS, EXP) != want
    assert batch.run_key("pd", SETTINGS, Experiment(0.0, 3.0, 1e-3, "jacobi")) != want
    assert batch.run_key("pd", SETTINGS, EXP, system="abc") == "8de823d16962fe1d"


def test_an_item_key_hashes_its_json_parts():
    assert batch.item_key("zn", 0.5, ("a", 1)) == hashlib.sha256(
        json.dumps(["zn", 0.5, ["a", 1]], sort_keys=True).encode()).hexdigest()[:16]
    assert batch.item_key("zn", 0.5) != batch.item_key(0.5, "zn")


# ----------------------------------------------------------------------------- the plan
def _settings_for(ctrl, values):
    return {"controller.fuzzy": ctrl == "fuzzy", "plant.m_load": -1.0}, f"gains of {ctrl}"


def test_the_plan_is_points_times_controllers_with_the_points_values_last():
    points = [{"plant.m_load": 0.0}, {"plant.m_load": 5.0, "human.frequency": 0.5}]
    runs = batch.plan(points, ["pd", "fuzzy"], EXP, _settings_for, fixed={"human.onset": 0.2},
                      label=lambda point, ctrl: (point["plant.m_load"], ctrl))
    assert [(r.controller, r.label) for r in runs] == [
        ("pd", (0.0, "pd")), ("fuzzy", (0.0, "fuzzy")), ("pd", (5.0, "pd")),
        ("fuzzy", (5.0, "fuzzy"))]
    r = runs[3]
    assert r.params == {"plant.m_load": 5.0, "human.frequency": 0.5}     # the point's only
    assert r.settings == {"controller.fuzzy": True, "plant.m_load": 5.0,
                          "human.onset": 0.2, "human.frequency": 0.5}
    assert r.gains_note == "gains of fuzzy" and r.experiment == EXP and r.kind == "cosim"
    assert r.key == batch.run_key("fuzzy", r.settings, EXP)
    assert len({run.key for run in runs}) == 4
    assert batch.plan([{}], ["pd"], EXP, _settings_for, kind="monolithic")[0].label is None


def test_a_runs_task_is_what_a_worker_needs():
    run = batch.plan([{"plant.m_load": 1.0}], ["pd"], EXP, _settings_for)[0]
    ref = dict(path="/x/ExoSystem.ssp", sha256="ab")
    assert run.task(ref) == dict(key=run.key, settings=run.settings, system=ref,
                                 experiment=(0.0, 3.0, 1e-3, "gauss-seidel"), time_limit=None)
    mono = batch.Run("k", "pd", {}, {}, "", EXP, kind="monolithic")
    assert mono.task(ref, time_limit=2.0, rows=True, csv_path="/o/k.csv") == dict(
        key="k", settings={}, system=ref, experiment=(0.0, 3.0, 1e-3, "gauss-seidel"),
        time_limit=2.0, kind="monolithic", rows=True, csv="/o/k.csv")


# ----------------------------------------------------------------------------- runs.csv
def test_a_runs_row_is_text_with_the_gains_the_parameters_and_the_overhead():
    run = batch.Run("k1", "pd", {"plant.m_load": 5.0}, {"controller.shoulder.Kp_star": 2.5,
                                                        "controller.elbow.Kd_star": 0.125},
                    "tuned", EXP)
    cols = batch.columns_for(["plant.m_load"])
    assert cols[:3] == ["key", "controller", "plant.m_load"] and cols[3] == "status"
    assert len(cols) == 3 + len(batch.RESULT_COLUMNS)
    row = batch.table_row(run, dict(status="ok", message=None, rms_pos_shoulder=0.1,
                                    rms_pos_elbow=math.nan, warm=True, steps=3000,
                                    wall_time_s=2.0, run_time_s=2.5, not_a_column=1), cols)
    assert list(row) == cols and all(isinstance(v, str) for v in row.values())
    assert {k: row[k] for k in ("key", "controller", "plant.m_load", "status", "message",
                                "rms_pos_shoulder", "rms_pos_elbow", "warm", "steps",
                                "overhead_frac", "gains", "Kp_shoulder", "Kd_shoulder",
                                "Kd_elbow", "stop_time", "step", "algorithm")} == {
        "key": "k1", "controller": "pd", "plant.m_load": "5.0", "status": "ok", "message": "",
        "rms_pos_shoulder": "0.1", "rms_pos_elbow": "", "warm": "true", "steps": "3000",
        "overhead_frac": "0.25", "gains": "tuned", "Kp_shoulder": "2.5", "Kd_shoulder": "",
        "Kd_elbow": "0.125", "stop_time": "3.0", "step": "0.001", "algorithm": "gauss-seidel"}
    # no loop time: no overhead
    assert batch.table_row(run, dict(status="failed", wall_time_s=0.0, run_time_s=1.0),
                           cols)["overhead_frac"] == ""


def test_a_runs_table_written_and_resumed(tmp_path):
    runs = batch.plan([{"plant.m_load": 0.0}, {"plant.m_load": 5.0}], ["pd"], EXP,
                      _settings_for)
    path = tmp_path / "runs.csv"
    with batch.RunsTable(path, ["plant.m_load"]) as table:
        table.append(runs[0], dict(status="ok", rms_pos_shoulder=0.5))
        table.append(runs[1], dict(status="failed", message="boom"))
    assert (table.appended, table.kept) == (2, 2)
    again = batch.RunsTable(path, ["plant.m_load"])
    done = again.resume([r.key for r in runs])
    assert list(done) == [runs[0].key] and done[runs[0].key]["rms_pos_shoulder"] == "0.5"
    assert (again.reused, again.kept) == (1, 1)                 # the failed run is run again
    with pytest.raises(SweepError, match=r"runs.csv was written by another version of a sweep "
                                         r"\(its columns differ\); move it away, or give "
                                         r"another --out"):
        batch.RunsTable(path, ["plant.m_load", "human.frequency"]).resume([runs[0].key])


def test_a_folder_or_another_file_in_the_runs_tables_place_is_refused_untouched(tmp_path):
    (tmp_path / "runs.csv").mkdir()
    with pytest.raises(SweepError, match=r"runs.csv is a folder, where the sweep keeps its "
                                         r"runs; remove or rename it, or give another --out"):
        batch.read_runs(tmp_path / "runs.csv")
    other = tmp_path / "notes.csv"
    other.write_bytes(b"time,x\n0,1")                        # no newline at its end either
    with pytest.raises(SweepError, match=r"notes.csv is not a runs.csv of a sweep \(its first "
                                         r"line is not a header beginning key,controller\); "
                                         r"it was left untouched"):
        batch.read_runs(other)
    assert other.read_bytes() == b"time,x\n0,1"
    assert batch.read_runs(tmp_path / "none.csv") == ([], [])


def test_a_torn_last_line_is_cut_and_a_blank_line_holds_no_run(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text("key,status,x\na,ok,1\n\nb,ok,2\nc,o")
    cols, rows = batch.read_runs(path, ("key", "status"))
    assert cols == ["key", "status", "x"] and [r["key"] for r in rows] == ["a", "b"]
    assert path.read_text() == "key,status,x\na,ok,1\n\nb,ok,2\n"


# ----------------------------------------------------------------------------- execution
class Bar:
    def __init__(self):
        self.n = 0

    def update(self, k):
        self.n += k


class Shipping(InlineExecutor):
    """In this process, but as a remote cluster: it is sent the system's bytes."""

    ships_data = True


class FakeSystem:
    ref = dict(path="/x/ExoSystem.ssp", sha256="ab")
    blob = b"the ssp's bytes"


def test_map_tasks_yields_index_and_result_and_counts_them():
    bar = Bar()
    got = list(batch.map_tasks(InlineExecutor(), lambda x, shared: x * shared, [1, 2, 3], 10,
                               bar=bar))
    assert got == [(0, 10), (1, 20), (2, 30)] and bar.n == 3


def test_execute_sends_each_run_as_a_task_and_the_system_only_to_a_cluster(monkeypatch):
    from cosim.studies import reuse
    seen = []

    def run_task(task, shared=None):
        seen.append((task, shared))
        if task["settings"]["plant.m_load"] > 1:
            raise RuntimeError("worker lost")
        return dict(status="ok", key=task["key"])

    monkeypatch.setattr(reuse, "run_task", run_task)
    runs = batch.plan([{"plant.m_load": 0.0}, {"plant.m_load": 5.0}], ["pd"], EXP,
                      _settings_for)
    out = list(batch.execute(runs, FakeSystem(), Shipping(), time_limit=9.0, rows=True,
                             csv_for=lambda r: f"/o/{r.key}.csv"))
    assert [r for r, _ in out] == runs
    assert out[0][1] == dict(status="ok", key=runs[0].key)
    assert out[1][1]["status"] == "failed" and "worker lost" in out[1][1]["message"]
    assert seen[0] == (runs[0].task(FakeSystem.ref, 9.0, True, f"/o/{runs[0].key}.csv"),
                       b"the ssp's bytes")
    seen.clear()
    list(batch.execute(runs[:1], FakeSystem(), InlineExecutor()))
    assert seen == [(runs[0].task(FakeSystem.ref), None)]       # a local worker reads the file


def test_run_records_refuses_two_runs_with_one_key_and_common_failure():
    with pytest.raises(ValueError, match=r"two runs of the study have the same key"):
        batch.run_records(InlineExecutor(), None, [1, 2], ["k", "k"], None, None)
    assert batch.common_failure([]) is None
    assert batch.common_failure([("failed", "x")]) == "x"
