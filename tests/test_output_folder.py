"""The output folder (issue 24, cases 2, 3, 7, 15, 17): one command per folder (an OS lock,
the refusal naming the other run), a run marks its folder before the first step (a SIGKILL
never leaves an earlier run's summary beside its rows), and the refusals before it: an FMU
without a usable binary, an output interval longer than the run, an empty --out."""
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import zipfile

import pytest

from cli_helpers import ENV, ROOT, RUN, SWEEP, TUNE, call, one_line, strict_json
from cosim.core import outdir
from cosim.core.output import read_results


def strict(path):
    return strict_json(path.read_text())


@pytest.fixture(scope="module")
def system():
    if not (ROOT / "fmus" / "ExoSystem.ssp").exists():
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")


# ------------------------------------------------------------------ the lock, tier 1
HOLDER = textwrap.dedent("""
    import sys
    from cosim.core import outdir
    try:
        outdir.lock(sys.argv[1])
    except outdir.FolderBusy as err:
        print("refused:", err, flush=True)
        sys.exit(2)
    print("locked", flush=True)
    sys.stdin.read()                  # holds it until the test closes stdin (or kills it)
""")


def holder(folder):
    """A process that takes the folder's lock and says so (no sleep: its line is the sync)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=ENV)
    return proc, proc.stdout.readline().strip()


def test_a_locked_folder_is_refused_naming_the_holder(tmp_path):
    proc, said = holder(tmp_path)
    try:
        assert said == "locked"
        with pytest.raises(outdir.FolderBusy,
                           match=rf"--out {tmp_path}: another run \(pid {proc.pid}: .*-c .*"
                                 rf"\) is writing into this folder; wait for it to end or give "
                                 r"another --out"):
            outdir.lock(tmp_path)
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
    outdir.lock(tmp_path)                # released when it ended
    outdir.release(tmp_path)


def test_a_lock_dies_with_its_process(tmp_path):
    proc, said = holder(tmp_path)
    assert said == "locked"
    proc.kill()                          # SIGKILL: no code of it runs
    proc.wait(timeout=60)
    outdir.lock(tmp_path)
    outdir.release(tmp_path)


def test_the_lock_is_reentrant_and_released_by_the_session(tmp_path):
    with outdir.session():
        outdir.lock(tmp_path)
        outdir.lock(tmp_path)
        assert os.path.realpath(tmp_path) in outdir.held()
        proc, said = holder(tmp_path)
        assert said.startswith(f"refused: --out {tmp_path}: another run (pid {os.getpid()}")
        proc.wait(timeout=60)
    assert os.path.realpath(tmp_path) not in outdir.held()
    proc, said = holder(tmp_path)
    proc.stdin.close()
    proc.wait(timeout=60)
    assert said == "locked"


# ------------------------------------------------------------------ the lock, commands
@pytest.mark.fmu
def test_a_second_run_on_a_folder_in_use_is_refused_and_changes_nothing(system, tmp_path):
    assert call(RUN, "default", "--no-plots", "--out", tmp_path).returncode == 0
    before = {n: (tmp_path / n).read_bytes() for n in ("results.csv", "metrics.json")}
    outdir.lock(tmp_path)                # this process is "the other run"
    try:
        for cmd, args, prog in [
                (RUN, ["default"], "run.py"), (RUN, ["faults", "--short"], "run.py"),
                (RUN, ["paper"], "run.py"), (RUN, ["paper", "--sensitivity"], "run.py"),
                (SWEEP, ["smoke"], "sweep.py"), (TUNE, ["pd"], "tune.py")]:
            one_line(call(cmd, *args, "--out", tmp_path), 2,
                     rf"^{prog}: error: --out {tmp_path}: another run \(pid {os.getpid()}: "
                     r".*pytest.*\) is writing into this folder; wait for it to end or give "
                     r"another --out$")
    finally:
        outdir.release(tmp_path)
    assert {n: (tmp_path / n).read_bytes() for n in before} == before


# ------------------------------------------------------------------ the running marker
@pytest.mark.fmu
def test_a_killed_run_leaves_no_earlier_summary_beside_its_rows(system, tmp_path):
    assert call(RUN, "default", "--out", tmp_path).returncode == 0     # with plots.png
    assert strict(tmp_path / "metrics.json")["ended"] == "done"
    assert (tmp_path / "plots.png").exists()
    proc = subprocess.Popen(RUN + ["default", "--stop-time", "600", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=ROOT)
    results = tmp_path / "results.csv"
    try:
        while True:         # the new run's rows on disk (the earlier run had 3001 rows)
            assert proc.poll() is None, proc.communicate()
            m = strict(tmp_path / "metrics.json") if (tmp_path / "metrics.json").exists() else {}
            if m.get("ended") == "running" and results.stat().st_size > 2_000_000:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    m = strict(tmp_path / "metrics.json")
    assert m["ended"] == "running" and m["pid"] == proc.pid and "rms_position_error" not in m
    assert not (tmp_path / "plots.png").exists()
    names, data = read_results(results)
    assert len(data) > 3001 and data[0, 0] == 0.0


# ------------------------------------------------------------------ refused before a step
def _fmu_without(tmp_path, name, change):
    src = ROOT / "fmus" / "FuzzyPDController.fmu"
    if not src.exists():
        pytest.skip("fmus/FuzzyPDController.fmu is not built: run 'make fmus'")
    dst = tmp_path / name
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = change(item.filename, zin.read(item))
            if data is not None:
                zout.writestr(item, data)
    return dst


@pytest.mark.fmu
@pytest.mark.parametrize("name, change, match", [
    ("nobin.fmu", lambda f, d: None if f.startswith("binaries/") else d,
     r"nobin.fmu: the FMU has no binaries/linux64/FuzzyPDController.so, the binary of this "
     r"platform, for instance 'controller'; give an FMU built for linux64 \(the project's: "
     r"rebuild them with 'make fmus'\)$"),
    ("corrupt.fmu", lambda f, d: b"not a library" if f.endswith(".so") else d,
     r"corrupt.fmu: its binaries/linux64/FuzzyPDController.so cannot be loaded for instance "
     r"'controller' \(file too short\); give an FMU built for linux64"),
])
def test_a_controller_without_a_usable_binary_is_one_line(system, tmp_path, name, change,
                                                          match):
    if sys.platform != "linux":
        pytest.skip("the message names linux64")
    fmu = _fmu_without(tmp_path, name, change)
    one_line(call(RUN, "default", "--controller", fmu, "--no-plots", "--out", tmp_path / "o"),
             2, r"^run.py: error: " + re.escape(str(tmp_path)) + "/" + match)
    m = strict(tmp_path / "o" / "metrics.json")
    assert m["ended"] == "failed" and m["rows"] == 0 and name in m["failure"]["text"]


def test_an_output_interval_longer_than_the_run_is_refused(tmp_path):
    one_line(call(RUN, "default", "--output-interval", "10", "--out", tmp_path / "o"), 2,
             r"^run.py: error: --output-interval 10.0 s is longer than the run \(3 s, 0 to 3 "
             r"s\): only its first row would be written; give at most 3 s$")
    assert not (tmp_path / "o").exists()


@pytest.mark.fmu
def test_an_output_interval_of_the_whole_run_writes_its_two_ends(system, tmp_path):
    assert call(RUN, "default", "--output-interval", "3", "--out", tmp_path).returncode == 0
    assert read_results(tmp_path / "results.csv")[1][:, 0].tolist() == [0.0, 3.0]
    assert (tmp_path / "plots.png").exists()


@pytest.mark.parametrize("cmd, args, prog, default", [
    (RUN, ["default"], "run.py", "out/SCENARIO"),
    (SWEEP, ["smoke"], "sweep.py", "out/sweeps/smoke"),
    (TUNE, ["pd"], "tune.py", "out/tune/pd"),
])
def test_an_empty_out_is_refused(cmd, args, prog, default):
    one_line(call(cmd, *args, "--out", ""), 2,
             rf"^{prog}: error: --out '': an empty folder name \(an unset shell variable\?\); "
             rf"give a folder, or leave --out out to write into .*{default}$")


@pytest.mark.parametrize("make, match", [
    (lambda p: p.write_text("x"), r"is an existing file, not a folder"),
    (lambda p: None, None),
])
def test_check_out_creates_and_locks_the_folder_or_refuses_a_file(tmp_path, make, match):
    # outdir.check_out: the one opening of an output folder (run, paper, faults, sweep, tune)
    target = tmp_path / "o"
    make(target)
    with outdir.session():
        if match:
            with pytest.raises(outdir.ConfigurationError, match=match):
                outdir.check_out(target)
            return
        assert outdir.check_out(target / "deep", ("results.csv",)) == target / "deep"
        assert (target / "deep" / outdir.LOCK_NAME).exists()
        (target / "x").mkdir()
        (target / "x" / "results.csv").mkdir()
        with pytest.raises(outdir.ConfigurationError, match=r"results.csv is a folder, where "
                                                             r"the run writes its results.csv"):
            outdir.check_out(target / "x", ("results.csv",))
