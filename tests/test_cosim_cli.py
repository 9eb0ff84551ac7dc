"""``python cosim/run.py`` as users call it (subprocess): outputs, exit status, one-line errors."""
import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cosim.core import ssp

RUN = [sys.executable, str(ssp.ROOT / "cosim" / "run.py")]
ENV = {**os.environ, "CI": "true"}


def run(*args, cwd=None):
    return subprocess.run(RUN + [str(a) for a in args], capture_output=True, text=True,
                          env=ENV, cwd=cwd or ssp.ROOT, timeout=120)


def assert_one_line_error(p, status, match):
    assert p.returncode == status, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{p.stderr}"
    assert "Traceback" not in p.stderr
    assert lines[0].startswith("run.py: error: "), lines[0]
    import re
    assert re.search(match, lines[0]), f"{match!r} not in {lines[0]!r}"


@pytest.fixture()
def scenario(tmp_path):
    """A scenario the stand-in can run (it has no 'fuzzy' parameter)."""
    path = tmp_path / "standin.toml"
    path.write_text('description = "stand-in"\n[experiment]\nstop_time = 3.0\nstep = 0.001\n'
                    '[parameters]\n"human.amplitude" = "pi/3"\n"human.frequency" = "1/3"\n'
                    '"plant.m_load" = 5.0\n')
    return path


# ------------------------------------------------------------------ refused before any FMU
def test_unknown_scenario():
    assert_one_line_error(run("defualt"), 2, r"unknown scenario 'defualt'; did you mean default\?")


def test_malformed_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment\n")
    assert_one_line_error(run(bad), 2, r"bad.toml: malformed TOML")


@pytest.mark.parametrize("args, match", [
    (["--step", "0"], r"the communication step must be > 0 s, got 0.0 s"),
    (["--step", "-0.001"], r"the communication step must be > 0 s, got -0.001 s"),
    (["--stop-time", "-1"], r"the stop time -1.0 s is not after the start time 0.0 s"),
    (["--step", "abc"], r"argument --step: invalid float value: 'abc'"),
    (["--set", "plant.m_load"], r"--set 'plant.m_load': expected INSTANCE.VARIABLE=VALUE"),
])
def test_bad_experiment_settings(args, match):
    assert_one_line_error(run("default", *args), 2, match)


# ------------------------------------------------------------------ with FMUs


@pytest.mark.fmu
def test_a_run_writes_results_metrics_and_plots(standin_ssp, scenario, tmp_path):
    out = tmp_path / "out"
    p = run(scenario, "--system", standin_ssp, "--out", out)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    assert "3000 steps (gauss-seidel)" in p.stdout
    with open(out / "results.csv") as fh:
        header = next(csv.reader(fh))
    assert header[0] == "time" and "plant.shoulder.qM" in header and "controller.shoulder.U" in header
    data = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert data.shape == (3001, len(header))
    assert data[0, 0] == 0.0 and data[-1, 0] == 3.0
    m = json.loads((out / "metrics.json").read_text())
    for key in ("rms_position_error", "rms_interaction_torque"):
        assert set(m[key]) == {"shoulder", "elbow"}
    e = data[:, header.index("human.elbow.qH")] - data[:, header.index("plant.elbow.qM")]
    np.testing.assert_allclose(m["rms_position_error"]["elbow"], np.sqrt(np.mean(e ** 2)),
                               rtol=1e-12, err_msg="metrics.json RMS = Eq. 16 over the CSV")
    assert m["steps"] == 3000 and m["status"] == "ok"
    assert m["real_time_factor"] == pytest.approx(3.0 / m["wall_time_s"], rel=1e-9)
    assert (out / "plots.png").stat().st_size > 10_000


@pytest.mark.fmu
def test_results_are_bit_identical_run_to_run(standin_ssp, scenario, tmp_path):
    for name in ("a", "b"):
        p = run(scenario, "--system", standin_ssp, "--out", tmp_path / name, "--no-plots",
                "--stop-time", "1")
        assert p.returncode == 0, p.stderr
    assert (tmp_path / "a" / "results.csv").read_bytes() == \
        (tmp_path / "b" / "results.csv").read_bytes()


@pytest.mark.fmu
@pytest.mark.parametrize("args, match", [
    (["--set", "plant.m_lod=3"], r"unknown variable 'plant.m_lod': .*did you mean plant.m_load\?"),
    (["--set", "plant.m_load=-5"], r"plant.m_load = -5 kg is out of range: the model "
                                   r"description allows \[0.0, inf\] kg"),
    (["--set", "plant.lc1=0.5"], r"instance 'plant' failed at t = 0 s during initialization: "
                                 r"fmi2ExitInitializationMode returned fmi2Error: plant: refused "
                                 r"when initialization ended: parameter lc1 = 0.5 m is not "
                                 r"physical"),
    (["--set", "controller.U_max=-1"], r"instance 'controller' failed at t = 0 s during "
                                       r"initialization: fmi2ExitInitializationMode returned "
                                       r"fmi2Error: fmi2ExitInitializationMode: the slave raised "
                                       r"ValueError\('parameter U_max = -1.0 V must be > 0'\)"),
    (["--controller", "nope/Missing.fmu"], r"FMU nope/Missing.fmu not found"),
    (["--set", "plant.m_load=" + "+".join(["1"] * 3000)],       # issue 24, case 9
     r"plant.m_load is Real \[kg\]; '1\+1\+.*'\.\.\. \(5999 characters\) is longer than "
     r"the 200 characters a number or expression may have; give the number itself$"),
    (["--set", "plant.m_load=" + "-" * 3000 + "1"],
     r"plant.m_load is Real \[kg\]; '-+'\.\.\. \(3001 characters\) is longer than the 200"),
    (["--algorithm", "newton"], r"argument --algorithm: invalid choice: 'newton'"),
])
def test_bad_input_is_refused_with_one_line(standin_ssp, scenario, tmp_path, args, match):
    assert_one_line_error(run(scenario, "--system", standin_ssp, "--out", tmp_path, *args), 2,
                          match)


@pytest.mark.fmu
def test_a_missing_system_says_how_to_build_it(scenario, tmp_path):
    assert_one_line_error(run(scenario, "--system", tmp_path / "none.ssp"), 2,
                          r"none.ssp not found; build it with 'python -m cosim.exo.system build'")


@pytest.mark.fmu
def test_an_fmu_failing_mid_run_keeps_the_rows_and_says_who_when_why(standin_ssp, scenario,
                                                                    tmp_path):
    out = tmp_path / "out"
    p = run(scenario, "--system", standin_ssp, "--out", out, "--no-plots",
            "--set", "controller.nan_after=1.5")
    assert_one_line_error(p, 1, r"instance 'plant' failed at t = 1.5 s \(doStep from 1.5 s to "
                                r"1.501 s\): fmi2DoStep returned fmi2Error: plant: input "
                                r"shoulder.U = nan V is not finite at t = 1.5 s; .* the 1501 "
                                r"rows computed before it are in .*results.csv")
    data = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert data.shape[0] == 1501 and data[-1, 0] == 1.5
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["failure"]["instance"] == "plant"
    assert m["failure"]["time"] == pytest.approx(1.5)


@pytest.mark.fmu
def test_a_divergence_is_reported_with_the_plants_message(standin_ssp, scenario, tmp_path):
    p = run(scenario, "--system", standin_ssp, "--out", tmp_path, "--no-plots",
            "--set", "plant.LA=1e-6", "--set", "plant.R_brake=0")   # the drive on: STO unused
    # the wearer starts at rest (Eq. H4): the first step is still calm, the second diverges
    assert_one_line_error(p, 1, r"instance 'plant' failed at t = 0.001 s .*fmi2DoStep returned "
                                r"fmi2Error: .*the plant state diverged.*the 2 rows computed "
                                r"before it are in")


@pytest.mark.parametrize("command, options, flags", [
    ("faults", ["--set", "plant.R_brake=0"], "--set"),
    ("faults", ["--no-plots", "--algorithm", "jacobi"], "--algorithm, --no-plots"),
    ("paper", ["--stop-time", "1", "--controller", "x.fmu"], "--controller, --stop-time"),
])
def test_the_protocols_refuse_options_they_would_ignore(tmp_path, command, options, flags):
    """paper and faults run their own cases: an option of a single run is refused before any
    work (exit 2, one line naming it and what the command takes), never silently dropped."""
    p = run(command, "--out", tmp_path / "o", *options)
    assert_one_line_error(p, 2, rf"{flags}: not an option of '{command}' .*it takes .*--out")
    assert not (tmp_path / "o").exists()
