"""The tuning's files (cosim/studies/tuning/gains.py): the method quoted in every tuned-gains
file is the design module's docstring, as the shipped file has it; what is written reads back
as a gains file; the package offers every name of its three modules."""
import datetime

from controller_fmu import fuzzypd_model as ctl
from cosim.studies import tuning
from cosim.studies.tuning import design, gains, linear

PD = {c["name"]: (10.0, 0.02, 8.0, 0.015) for c in design.CASES}
FZ = (3.0, 0.02, 2.0, 0.01, 0.05, 0.02, 0.05, 0.02)


def _method(lines):
    start = lines.index("# The method:")
    end = next(i for i, ln in enumerate(lines) if "Run time: about" in ln)
    return lines[start:end + 1]


def test_the_method_in_the_file_is_the_design_docstring_as_shipped(tmp_path):
    out = tmp_path / "tuned.toml"
    gains.write_tuned(out, (1.5, 30.0), (6.0, 60.0), PD, (9.0, 0.01, 7.0, 0.01), FZ,
                      (0.1, 0.01, 0.2, 0.02), None, {0.0: (0.99, 1.01)})
    written = out.read_text().splitlines()
    shipped = ctl.TUNED_GAINS_FILE.read_text().splitlines()
    assert _method(written) == _method(shipped), "an edit of design.py's docstring changes " \
        "every tuned_gains.toml the tuning writes"
    today = datetime.date.today().isoformat()
    assert any(ln.startswith(f"# on {today}, default plant") for ln in written)


def test_what_is_written_reads_back_as_a_gains_file(tmp_path):
    out = tmp_path / "tuned.toml"
    gains.write_tuned(out, (1.5, 30.0), (6.0, 60.0), PD, (9.0, 0.01, 7.0, 0.01), FZ,
                      (0.1, 0.01, 0.2, 0.02), None, {0.0: (0.99, 1.01)})
    t = ctl.load_tuned_gains(out)
    assert t["inner_loop"]["elbow"] == {"Kp2": 1.5, "Ki2": 30.0}
    assert t["fuzzy_pd"]["elbow"]["dKd_scale"] == 0.02
    assert [c["case"] for c in t["conventional_pd"]] == [c["name"] for c in design.CASES]
    assert design.entry_gains(t["common_pd"]) == (9.0, 0.01, 7.0, 0.01)


def test_the_package_offers_every_name_of_its_modules():
    for module in (linear, design, gains):
        for name in module.__all__:
            assert getattr(tuning, name) is getattr(module, name), name
    assert tuning.ctl is ctl
