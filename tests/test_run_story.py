"""Runs that say what happened (cosim/exo/story.py): the supervisor's trip by name, the bridge's
missed deadlines, the peak force, in metrics.json, the summary line and the plots' marks."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.core.output import RunningStats
from cosim.exo import story
from supervisor_fmu import safetysupervisor_model as sm

ROOT = Path(__file__).resolve().parents[1]
COLS = ["time", "plant.Fx", "plant.Fy", "supervisor.tripped", "supervisor.reason",
        "supervisor.reason_joint", "supervisor.mode", "supervisor.trip_time",
        "controller.missed_deadlines", "controller.stale_packets"]


def rows(n=100, trip_at=None, reason=9, joint=1, mode=sm.MODE_FALLBACK):
    t = np.arange(n) * 1e-3
    data = np.zeros((n, len(COLS)))
    data[:, 0] = t
    data[:, 1], data[:, 2] = 3.0 * np.sin(40 * t), 4.0 * np.sin(40 * t)   # |F| peaks at 5 N
    data[:, 7] = -1.0
    if trip_at is not None:
        k = int(round(trip_at / 1e-3))
        data[k:, 3], data[k:, 4], data[k:, 5] = 1.0, reason, joint
        data[k:, 7] = t[k]
        data[k + 1:, 6] = mode            # the safe state from the next sample on
    data[:, 8] = np.minimum(np.arange(n) // 30, 3)                         # 3 misses in all
    return data


def test_the_story_names_the_first_trip_counters_and_the_peak_force():
    s = story.Story(COLS)
    data = rows(trip_at=0.042)
    for i in range(0, len(data), 17):          # block by block, as a writer gets them
        s.update(data[i:i + 17])
    m = s.metrics()
    assert m["supervisor"] == dict(tripped=True, time=pytest.approx(0.042),
                                   reason=sm.REASON_NAMES[9], joint="shoulder", reason_code=9,
                                   mode_at_end=sm.MODE_NAMES[sm.MODE_FALLBACK])
    assert m["hil"] == dict(instance="controller", missed_deadlines=3, stale_packets=0)
    F = np.hypot(data[:, 1], data[:, 2])
    assert m["peak_interaction_force"] == dict(N=F.max(), time=data[F.argmax(), 0])
    text = "; ".join(story.summary_parts(dict(m, overruns=2)))
    assert text.startswith(f"SUPERVISOR TRIPPED at t = 0.042 s: {sm.REASON_NAMES[9]} "
                           "(shoulder), fallback")
    assert "3 missed deadline(s) at the bridge" in text and "2 overrun frame(s)" in text


def test_no_trip_is_said_as_such_and_a_system_without_the_columns_tells_nothing():
    s = story.Story(COLS)
    s.update(rows())
    assert s.metrics()["supervisor"] == dict(tripped=False, mode_at_end="controller")
    assert not any("TRIPPED" in p for p in story.summary_parts(s.metrics()))
    other = story.Story(["time", "y"])
    other.update(np.zeros((5, 2)))
    assert other.metrics() == {} and story.summary_parts({}) == []


def test_the_observers_travel_with_the_running_stats_like_the_writer_process_sends_them():
    import pickle
    stats = RunningStats(COLS, story.observers(COLS))
    stats.update(rows(trip_at=0.01))
    back = pickle.loads(pickle.dumps(stats))        # the writer process pickles its stats
    assert back.metrics()["supervisor"]["reason"] == sm.REASON_NAMES[9]


def test_plot_marks_come_from_the_events_the_faults_and_the_trip():
    m = dict(events=[dict(event="set", variable="plant.m_load", value=5.0, time=1.5,
                          time_applied=1.5, applied=True),
                     dict(event="override", variable="plant.elbow.U", value=0.0, time=2.0,
                          end=2.5, time_applied=2.0, end_applied=2.5, applied=True)],
             faults=[dict(fault="bias", target="plant.shoulder.THM", start=1.0, stop=None,
                          start_applied=1.0, applied=True)],
             supervisor=dict(tripped=True, time=1.204, reason="sensor_frozen", joint="elbow"))
    assert story.plot_marks(m) == [
        dict(kind="event", start=1.5, stop=None, label="plant.m_load = 5"),
        dict(kind="event", start=2.0, stop=2.5, label="plant.elbow.U held at 0"),
        dict(kind="fault", start=1.0, stop=None, label="bias on plant.shoulder.THM"),
        dict(kind="trip", start=1.204, stop=None, label="supervisor trip: sensor_frozen (elbow)")]


@pytest.mark.fmu
def test_a_fault_run_names_the_trip_in_its_line_its_metrics_and_its_plot(ssp_path, tmp_path):
    scenario = tmp_path / "gain.toml"
    scenario.write_text('description = "the load cell reads 3 times the force"\n'
                        '[parameters]\n"plant.m_load" = 5.0\n'
                        '[[fault]]\nkind = "gain"\n'
                        'target = "plant.shoulder.THM -> supervisor.shoulder.THM"\n'
                        'start = 1.0\ngain = 3.0\n')
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), str(scenario), "--out",
                        str(out), "--stop-time", "1.2", "--set", "plant.m_load=5"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    sup = m["supervisor"]
    assert sup["tripped"] and sup["reason"] == "torque_implausible" and sup["joint"] == "shoulder"
    assert 1.0 <= sup["time"] <= 1.01 and sup["mode_at_end"] == "fallback"
    assert (f"SUPERVISOR TRIPPED at t = {sup['time']:.6g} s: torque_implausible (shoulder), "
            "fallback") in p.stdout
    assert "peak |F_HM|" in p.stdout and m["peak_interaction_force"]["N"] > 0
    assert (out / "plots.png").stat().st_size > 0


def test_the_plot_title_says_what_the_command_line_changed():
    from argparse import Namespace
    from cosim.cli.run import title
    from cosim.studies import scenarios
    sc = scenarios.load("default")
    plain = Namespace(controller=None, system=None, set=[])
    assert title(sc, plain) == f"default: {sc.description}"
    changed = Namespace(controller="fmus/UdpBridge.fmu", system=None, set=["plant.m_load=5"])
    assert title(sc, changed) == "default with controller UdpBridge.fmu, plant.m_load=5"
