"""cosim/tune.py (tier 3 for fuzzy, monolithic for pd): seeded and reproducible, a smoke
budget that runs in seconds, the tuning method (cosim/studies/tuning/) reused as it is, and the controller's
tuned file left alone unless asked."""
import hashlib
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest


from cosim.studies import tune, tuning
ROOT = Path(__file__).resolve().parents[1]
TUNE = [sys.executable, str(ROOT / "cosim" / "tune.py")]
TUNED = ROOT / "controller_fmu" / "tuned_gains.toml"


def cli(*args, timeout=300):
    env = dict(os.environ, CI="true")
    return subprocess.run(TUNE + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def smoke_spec(tmp_path, ssp_path, cells='"plant.m_load" = [0.0, 10.0]\n"human.frequency" = '
                                         '["1/3"]\n'):
    p = tmp_path / "map.toml"
    p.write_text(f'system = "{ssp_path}"\n[experiment]\nstop_time = 0.3\n'
                 f'[fixed]\n"human.amplitude" = "pi/3"\n[grid]\n{cells}'
                 '[tune]\nmaxiter = 1\npopsize = 2\nseed = 3\n')
    return p


@pytest.mark.fmu
def test_fuzzy_tuning_is_seeded_reproducible_and_leaves_the_tuned_file(tmp_path, ssp_path):
    spec = smoke_spec(tmp_path, ssp_path)
    before = sha(TUNED)
    recs = []
    for k in range(2):
        p = cli("fuzzy", spec, "--no-robust", "--out", tmp_path / f"o{k}")
        assert p.returncode == 0, p.stderr
        recs.append(json.loads((tmp_path / f"o{k}" / "tune_fuzzy.json").read_text()))
    assert sha(TUNED) == before, "tune.py must not touch controller_fmu/tuned_gains.toml"
    a, b = recs
    assert a["x"] == b["x"] and a["J"] == b["J"] and a["history"] == b["history"]
    assert a["first_population"] == b["first_population"]
    assert a["runs"] == b["runs"] > 0 and a["population"] == 8
    assert a["J"] <= a["J0"], "the start gains are in the population: never worse"
    g = tomllib.loads((tmp_path / "o0" / "tuned_gains.toml").read_text())
    base = tomllib.loads(TUNED.read_text())
    for (name, value) in zip(a["names"], a["x"]):
        joint, key = name.split(".")
        assert g["fuzzy_pd"][joint][key] == value
    assert g["inner_loop"] == base["inner_loop"]
    assert g.get("conventional_pd") == base.get("conventional_pd")
    assert "J: start" in (tmp_path / "o0" / "summary.md").read_text()
    other = cli("fuzzy", spec, "--no-robust", "--seed", "4", "--out", tmp_path / "o2")
    assert other.returncode == 0, other.stderr
    c = json.loads((tmp_path / "o2" / "tune_fuzzy.json").read_text())
    assert c["first_population"] != a["first_population"], "the seed must matter"
    start = [p for p in a["first_population"] if p["J"] == a["J0"]]
    assert start, "the start gains are a member of the first population"


@pytest.mark.fmu
def test_fuzzy_tuning_with_robust_check_and_scales(tmp_path, ssp_path):
    spec = smoke_spec(tmp_path, ssp_path, cells='"plant.m_load" = [0.0]\n"human.frequency" = '
                                                '["1/3"]\n')
    p = cli("fuzzy", spec, "--scales", "--popsize", "1", "--maxiter", "0", "--workers", "0",
            "--out", tmp_path / "o")
    assert p.returncode == 0, p.stderr
    rec = json.loads((tmp_path / "o" / "tune_fuzzy.json").read_text())
    assert len(rec["names"]) == 12 and rec["population"] == 12
    assert rec["robust_checks"] >= 12 and rec["robust"] is True
    assert rec["radius"] is not None


@pytest.mark.slow
def test_pd_tuning_calls_the_tuning_method(tmp_path):
    # the PD is tuned on the monolithic loop by cosim.studies.tuning: no FMU needed
    spec = smoke_spec(tmp_path, "fmus/ExoSystem.ssp",
                      cells='"plant.m_load" = [5.0]\n"human.frequency" = ["1/2"]\n')
    p = cli("pd", spec, "--iterations", "6", "--out", tmp_path / "o")
    assert p.returncode == 0, p.stderr
    g = tomllib.loads((tmp_path / "o" / "tuned_gains.toml").read_text())
    entry = [e for e in g["conventional_pd"] if e["m_load"] == 5.0 and e["frequency"] == 0.5]
    assert len(entry) == 1 and entry[0]["method"] == "rms"
    base = tuning.base_from(tomllib.loads(TUNED.read_text()))
    want = tuning.tune_pd(dict(name="x", m_load=5.0, frequency=0.5), base, iterations=6,
                      log=lambda *_: None)
    got = (entry[0]["shoulder"]["Kp"], entry[0]["shoulder"]["Kd"], entry[0]["elbow"]["Kp"],
           entry[0]["elbow"]["Kd"])
    assert got == tuple(want), "the per-case PD must be the tuning method's tune_pd"


def test_the_tuning_leaves_no_plain_model_names_and_sys_path_as_it_was():
    # pythonfmu imports the FMUs' own fuzzypd_model, exoplant_model ... by these names: the
    # tuning (in the master process) must use the package-qualified ones only
    plain = ("exoplant_model", "fuzzypd_model", "fuzzypd_rules", "humanmotion_model")
    code = ("import sys; n = len(sys.path); from cosim.studies import tune, tuning; "
            "tuning.simulate(tuning.ctl.fuzzy_parameters(), stop=0.01); "
            f"print([m for m in {plain!r} if m in sys.modules], len(sys.path) - n, "
            "tuning.plant.__name__, tuning.ctl.__name__, tuning.rules.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.strip()
    assert out == ("[] 0 plant_fmu.exoplant_model controller_fmu.fuzzypd_model "
                   "controller_fmu.fuzzypd_rules")


def test_ziegler_nichols_on_the_linearised_loop():
    tc = tuning
    base = tc.base_from(tomllib.loads(TUNED.read_text()))
    Kp2, Ki2 = tc.pi_gains(base)
    g, note = tune._ziegler_nichols(tc, base, 0.0)
    assert note.startswith("zn (Ku = ")
    Ku = float(note.split("Ku = ")[1].split(",")[0])
    assert g[0] == g[2] == pytest.approx(0.8 * Ku, rel=1e-3)
    # Ku is where the loop (P only, both joints) turns unstable
    assert tc.spectral_radius(0.0, (0.99 * Ku,) * 2, (0.0, 0.0), Kp2, Ki2) < 1.0
    assert tc.spectral_radius(0.0, (1.01 * Ku,) * 2, (0.0, 0.0), Kp2, Ki2) > 1.0


@pytest.mark.parametrize("args, match", [
    (["fuzzy", "--maxiter", "-1"], r"--maxiter -1: give a whole number >= 0"),
    (["fuzzy", "sample"], r"tuning needs a \[grid\]"),
    (["pd", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], r"not both"),
    (["fuzzy", "robustnes"], r"did you mean robustness"),
])
def test_tune_errors_are_one_line_with_exit_status_2(tmp_path, args, match):
    import re
    p = cli(*args, "--out", tmp_path / "o")
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    assert re.search(match, p.stderr), p.stderr
