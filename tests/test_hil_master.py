"""Swapping the controller in the master: foreign FMUs, the contract check, the UDP bridge
against the peer, the voltage replay, and real-time pacing."""
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, built_fmu

sys.path.insert(0, str(ROOT))
from cosim import scenarios  # noqa: E402

pytestmark = pytest.mark.fmu
FOREIGN = Path(__file__).parent / "foreign_fmu"
RUN = [sys.executable, str(ROOT / "cosim" / "run.py")]


def make_foreign_fmu(dest: Path, edit_xml=None) -> Path:
    """Compile tests/foreign_fmu/ForeignPD.c (plain C, FMI 2.0 CS) into an FMU."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to build the foreign controller FMU")
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = dest / "ForeignPD.so"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-ffp-contract=off", f"-I{headers}",
                    "-o", str(lib), str(FOREIGN / "ForeignPD.c"), "-lm"], check=True)
    xml = (FOREIGN / "modelDescription.xml").read_text()
    if edit_xml:
        xml = edit_xml(xml)
    path = dest / "ForeignPD.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", xml)
        z.write(lib, "binaries/linux64/ForeignPD.so")
    return path


def plant_columns(result):
    cols = [c for c in result.columns if c.startswith("plant.")]
    return np.column_stack([result[c] for c in cols])


PD_GAINS = {"controller.shoulder.Kp_star": 36.59, "controller.shoulder.Kd_star": 0.0609,
            "controller.elbow.Kp_star": 13.33, "controller.elbow.Kd_star": 0.0371}


def test_a_foreign_controller_fmu_runs_and_matches_our_conventional_pd(tmp_path):
    import fuzzypd_model as law
    p = law.ControllerParameters()
    gains = dict(PD_GAINS)
    for j in ("shoulder", "elbow"):
        gains[f"controller.{j}.Kp2"] = getattr(p, j).Kp2
        gains[f"controller.{j}.Ki2"] = getattr(p, j).Ki2
    foreign = make_foreign_fmu(tmp_path)
    theirs = scenarios.run("default", controller=foreign, settings=gains, stop_time=1.0)
    # a C FMU in the system: the compiled loop runs it with the GIL released
    assert theirs.exchange == "compiled, GIL released"
    ours = scenarios.run("default", settings={**gains, "controller.fuzzy": False},
                         stop_time=1.0)
    assert theirs.failure is None and theirs.steps == 1000
    diff = np.abs(plant_columns(theirs) - plant_columns(ours)).max()
    assert diff <= 1e-9, f"foreign C PD and our PD differ by {diff}"
    assert np.abs(theirs["plant.shoulder.qM"] - theirs["human.shoulder.qH"]).max() < 0.05


def test_a_wrong_controller_is_refused_listing_every_missing_port():
    run = subprocess.run(RUN + ["default", "--controller", str(built_fmu("HumanMotion")),
                                "--out", "/tmp/never"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    err = run.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    for port in ("input shoulder.THM (Real, N.m)", "input elbow.THM (Real, N.m)",
                 "input shoulder.TL (Real, N.m)", "input elbow.TL (Real, N.m)",
                 "output shoulder.U (Real, V)", "output elbow.U (Real, V)"):
        assert f"missing {port}" in err, err


def test_wrong_causality_type_and_unit_are_each_named(tmp_path):
    def spoil(xml):
        xml = xml.replace('causality="input" variability="continuous" description="motor '
                          'torque"><Real start="0" unit="N.m"/></ScalarVariable>\n    '
                          '<ScalarVariable name="shoulder.U"',
                          'causality="input" variability="discrete" description="motor '
                          'torque"><Integer start="0"/></ScalarVariable>\n    '
                          '<ScalarVariable name="shoulder.U"')
        xml = xml.replace('name="shoulder.THM" valueReference="0" causality="input"',
                          'name="shoulder.THM" valueReference="0" causality="output"')
        return xml.replace('<Real unit="V"/></ScalarVariable>\n    <ScalarVariable '
                           'name="elbow.U"', '<Real unit="N.m"/></ScalarVariable>\n    '
                           '<ScalarVariable name="elbow.U"', 1)
    bad = make_foreign_fmu(tmp_path, spoil)
    run = subprocess.run(RUN + ["default", "--controller", str(bad), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert "elbow.TL: type Integer, expected Real" in run.stderr
    assert "shoulder.U: unit N.m, expected V" in run.stderr
    assert "shoulder.THM: causality output, expected input" in run.stderr
    assert "elbow.U" not in run.stderr.split("A controller needs")[0].split("shoulder.U:")[1]


def test_the_bridge_against_the_peer_gives_the_in_process_trajectory(peer):
    port, _ = peer
    bridged = scenarios.run("default", controller=built_fmu("UdpBridge"), stop_time=1.0,
                            settings={"controller.port": port, "controller.deadline": 0.5})
    inproc = scenarios.run("default", stop_time=1.0)
    assert bridged.failure is None
    np.testing.assert_array_equal(plant_columns(bridged), plant_columns(inproc))
    np.testing.assert_array_equal(bridged["controller.shoulder.U"], inproc["controller.shoulder.U"])
    for counter in ("missed_deadlines", "stale_packets", "malformed_packets"):
        assert bridged[f"controller.{counter}"][-1] == 0


def test_a_peer_dying_mid_run_ends_it_with_a_clear_message_and_the_rows_kept(tmp_path):
    """The peer closes its port after answering 600 requests (``--die-after``: at a known
    step, however loaded the machine is)."""
    from fmi_helpers import free_port
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(ROOT / "hil" / "peer.py"), "--port", str(port),
                             "--die-after", "600"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert "serving" in proc.stdout.readline()
    out = tmp_path / "run"
    try:
        run = subprocess.run(RUN + ["default", "--controller", str(built_fmu("UdpBridge")),
                                    "--set", f"controller.port={port}",
                                    "--set", "controller.deadline=0.2",
                                    "--realtime", "--no-plots", "--out", str(out)],
                             capture_output=True, text=True, timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert run.returncode == 1, run.stderr
    assert "instance 'controller' failed at t =" in run.stderr
    assert "is gone" in run.stderr and "Traceback" not in run.stderr
    rows = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert 300 < len(rows) < 3001, "the rows computed before the failure must be written"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed"


def test_replayed_voltages_reproduce_the_closed_loop_exactly(tmp_path):
    closed = scenarios.run("default", stop_time=0.5)
    csv = tmp_path / "U.csv"
    t = closed["time"]
    np.savetxt(csv, np.column_stack([t, closed["controller.shoulder.U"],
                                     closed["controller.elbow.U"]]),
               delimiter=",", header="time,shoulder.U,elbow.U", comments="", fmt="%.17g")
    replay = scenarios.run("default", controller=built_fmu("VoltageReplay"), stop_time=0.5,
                           settings={"controller.file": str(csv)})
    assert replay.failure is None
    np.testing.assert_array_equal(plant_columns(replay), plant_columns(closed))


def test_real_time_mode_paces_and_reports_lateness(tmp_path):
    run = subprocess.run(RUN + ["default", "--realtime", "--stop-time", "0.4", "--no-plots",
                                "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["lateness_ms"]) == {"median", "p99", "max"}
    assert isinstance(m["overruns"], int) and m["realtime_factor_target"] == 1.0
    assert 0.38 <= m["wall_time_s"] <= 0.6, m["wall_time_s"]
    assert 0.0 <= m["lateness_ms"]["median"] <= m["lateness_ms"]["p99"] <= m["lateness_ms"]["max"]
    assert "real time x1: lateness median" in run.stderr


def test_a_real_time_factor_must_be_positive(tmp_path):
    run = subprocess.run(RUN + ["default", "--realtime", "0", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "the real-time factor must be a number > 0, got 0.0" in run.stderr
