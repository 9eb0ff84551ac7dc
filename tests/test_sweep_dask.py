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
                     dashboard_address=":0", silence_logs=40)   # any free port: never a clash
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
        killed = None
        while thread.is_alive():         # until 2 runs are done, or the sweep ended first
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
#: (``make`` installs them editable into the venv: their import finder is taken out)
WITHOUT_THIS_PACKAGE = (
    "import sys\n"
    "sys.meta_path[:] = [f for f in sys.meta_path\n"
    "                    if not getattr(f, '__module__', '').startswith('__editable__')]\n"
    "for name in [m for m in sys.modules if m.startswith('__editable__')]:\n"
    "    del sys.modules[name]\n"
    "import importlib.util\n"
    "assert importlib.util.find_spec('cosim') is None, 'cosim is still importable'\n"
    "{block}"
    "from dask.__main__ import main\n"
    "sys.argv[0] = 'dask'\n"
    "sys.exit(main())\n")

#: makes ``import NAME`` fail, as in a Python without that package
BLOCK = (
    "class _Block:\n"
    "    def find_spec(self, name, path=None, target=None):\n"
    "        if name.split('.')[0] == {name!r}:\n"
    "            raise ModuleNotFoundError(f'No module named {{name!r}}')\n"
    "sys.meta_path.insert(0, _Block())\n")


def _free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(args, folder, block=None):
    """``dask ARGS`` from ``folder``, PYTHONPATH unset, this project not importable (and
    ``block`` not either)."""
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = WITHOUT_THIS_PACKAGE.format(block=BLOCK.format(name=block) if block else "")
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=folder, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _sweep_cli(address, out, *extra):
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, str(root / "cosim" / "sweep.py"), "smoke", "--scheduler", address,
           "--timeout", "30", "--stop-time", "0.3", "--no-plots", "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=root,
                          env=dict(os.environ, CI="true"))


@pytest.fixture
def bare_cluster(tmp_path):
    """A scheduler and a worker (no nanny: one process each) started in a folder of their
    own, with the pinned packages but nothing of this repository importable."""
    port = _free_port()
    folder = tmp_path / "cluster"
    folder.mkdir()
    procs = [_dask(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                   folder)]
    procs.append(_dask(["worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--no-nanny",
                        "--no-dashboard"], folder))
    try:
        yield f"tcp://127.0.0.1:{port}", procs
    finally:
        _stop(procs[::-1])


def _stop(procs):
    """The worker first, then the scheduler; killed when one does not end within 20 s."""
    import subprocess
    for p in procs:
        p.terminate()
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)


def test_a_cluster_without_the_repository_runs_the_sweep_with_the_local_pools_numbers(
        tmp_path, ssp_path, bare_cluster):
    address, _ = bare_cluster
    p = _sweep_cli(address, tmp_path / "dask")
    assert p.returncode == 0, (p.stdout, p.stderr)
    assert "run now on Dask cluster at tcp://127.0.0.1:" in p.stdout, p.stdout
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    q = subprocess.run([sys.executable, str(root / "cosim" / "sweep.py"), "smoke", "--workers",
                        "2", "--stop-time", "0.3", "--no-plots", "--out",
                        str(tmp_path / "local")], capture_output=True, text=True, timeout=180,
                       cwd=root, env=dict(os.environ, CI="true"))
    assert q.returncode == 0, q.stderr
    a, b = rows_of(tmp_path / "dask"), rows_of(tmp_path / "local")
    assert len(a) == 8 and a.keys() == b.keys()
    for key in a:
        assert a[key]["status"] == "ok", a[key]["message"]
        for m in METRICS:
            assert a[key][m] == b[key][m], f"{m} of run {key}: Dask {a[key][m]}, local {b[key][m]}"
    # the runs were made by the bare worker, which imported the project from what was shipped
    from distributed import Client
    with Client(address, set_as_default=False, timeout=30) as client:
        where = client.run(lambda: __import__("cosim").__file__)
        pids = client.run(os.getpid)
    assert all(".zip" in f and "exo_cosim_code_" in f for f in where.values()), where
    assert {r["worker"].rsplit(":", 1)[1] for r in a.values()} <= {str(v) for v in pids.values()}


def test_a_worker_without_the_pinned_requirements_is_refused_in_one_line(tmp_path, ssp_path):
    port = _free_port()
    sched = _dask(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                  tmp_path)
    worker = _dask(["worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--no-nanny",
                    "--no-dashboard"], tmp_path, block="fmpy")
    try:
        p = _sweep_cli(f"tcp://127.0.0.1:{port}", tmp_path / "out")
    finally:
        _stop([worker, sched])
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    assert "Dask worker" in p.stderr and "cannot import fmpy" in p.stderr, p.stderr
    assert not (tmp_path / "out" / "runs.csv").exists()
