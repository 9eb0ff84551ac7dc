"""The same sweep on a Dask distributed cluster on loopback (tier 3): equal results to the
local pool, instances reused on the workers, a worker killed mid-sweep retried by the
scheduler."""
import csv
import os
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from cosim.studies import sweep as sw
distributed = pytest.importorskip("distributed")

pytestmark = pytest.mark.fmu

METRICS = ("rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder", "rms_thm_elbow", "steps")


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster
    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                     dashboard_address=None, silence_logs=40)
    try:
        yield c
    finally:
        c.close(timeout=30)


def spec_for(ssp_path, stop_time, **kw):
    base = sw.load_spec("smoke")
    return replace(base, system=ssp_path, experiment=replace(base.experiment,
                                                             stop_time=stop_time), **kw)


def rows_of(folder):
    with open(Path(folder) / "runs.csv", newline="") as fh:
        return {r["key"]: r for r in csv.DictReader(fh)}


def test_dask_sweep_gives_the_local_pools_numbers(tmp_path, ssp_path, cluster):
    spec = spec_for(ssp_path, 0.3)
    dask = sw.run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address,
                        plots=False)
    local = sw.run_sweep(spec, tmp_path / "local", workers=2, plots=False)
    assert dask.executor.startswith("Dask cluster at tcp://127.0.0.1:")
    assert dask.ran == local.ran == 8 and dask.failed == 0
    a, b = rows_of(tmp_path / "dask"), rows_of(tmp_path / "local")
    assert a.keys() == b.keys()
    for key in a:
        for m in METRICS:
            assert a[key][m] == b[key][m], f"{m} of run {key}: Dask {a[key][m]}, local {b[key][m]}"
    assert sum(r["warm"] == "true" for r in a.values()) >= 6, "workers reuse their instances"
    assert all(r["attempts"] == "1" for r in a.values())


def test_a_dask_worker_killed_mid_sweep_is_retried_by_the_scheduler(tmp_path, ssp_path, cluster):
    from distributed import Client
    spec = spec_for(ssp_path, 3.0, grid={"plant.m_load": [0.0, 5.0, 10.0],
                                         "human.frequency": [0.25, 0.5]})
    out = tmp_path / "out"
    box = {}

    def go():
        try:
            box["report"] = sw.run_sweep(spec, out, scheduler=cluster.scheduler_address,
                                         plots=False)
        except BaseException as err:    # noqa: BLE001 - reported by the test below
            box["error"] = err

    with Client(cluster.scheduler_address, set_as_default=False) as client:
        pids = client.run(os.getpid)
        thread = threading.Thread(target=go)
        thread.start()
        deadline = time.monotonic() + 60
        killed = None
        while time.monotonic() < deadline and thread.is_alive():
            p = out / "runs.csv"
            if p.exists() and p.read_text().count("\n") >= 3:
                killed = next(iter(pids.values()))
                os.kill(killed, signal.SIGKILL)
                break
            time.sleep(0.02)
        thread.join(120)
    assert killed is not None, "the sweep ended before a worker could be killed"
    assert "error" not in box, box.get("error")
    report = box["report"]
    assert report.ran == 12 and report.failed == 0
    rows = rows_of(out)
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows.values())
    # the scheduler's count of worker deaths per task: the runs assigned to the killed
    # worker (running or queued there) count two attempts, every other one
    attempts = sorted(int(r["attempts"]) for r in rows.values())
    assert attempts[0] == 1 and 2 in attempts and attempts[-1] <= 2, attempts
    # the cluster's nanny restarts the killed worker: both workers serve the next sweep
    cluster.scale(2)
    with Client(cluster.scheduler_address, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=30)


#: run the ``dask`` command line in a Python that cannot import this project's packages
WITHOUT_THIS_PACKAGE = (
    "import sys\n"
    "sys.meta_path[:] = [f for f in sys.meta_path\n"
    "                    if not getattr(f, '__module__', '').startswith('__editable__')]\n"
    "for name in [m for m in sys.modules if m.startswith('__editable__')]:\n"
    "    del sys.modules[name]\n"
    "import importlib.util\n"
    "assert importlib.util.find_spec('cosim') is None, 'cosim is still importable'\n"
    "from dask.__main__ import main\n"
    "sys.argv[0] = 'dask'\n"
    "sys.exit(main())\n")


def test_a_scheduler_that_cannot_import_cosim_is_refused_in_one_line(tmp_path, ssp_path):
    import socket
    import subprocess
    import sys
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # a scheduler with the pinned packages but not this one: make installs the project into
    # the venv (pip install -e .), so its import finder is taken out of the scheduler's Python
    sched = subprocess.Popen([sys.executable, "-c", WITHOUT_THIS_PACKAGE, "scheduler", "--host",
                              "127.0.0.1", "--port", str(port), "--no-dashboard"],
                             cwd=tmp_path, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        root = Path(__file__).resolve().parents[1]
        cmd = [sys.executable, str(root / "cosim" / "sweep.py"), "smoke", "--scheduler",
               f"tcp://127.0.0.1:{port}", "--timeout", "20", "--out", str(tmp_path / "out")]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=root,
                           env=dict(os.environ, CI="true"))
    finally:
        sched.terminate()
        sched.wait(10)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    assert "the Dask scheduler at" in p.stderr and "cannot import cosim.studies.reuse" in p.stderr
    assert not (tmp_path / "out" / "runs.csv").exists()
