"""The studies' output pipeline (cosim/studies/report.py) on its own: the number formatters'
exact text, the file helpers, JSON conversion, Markdown, TOML written and read back, and the
figures rendered on an executor."""
import hashlib
import json
import math
import tomllib

import numpy as np
import pytest

from cosim.studies import report
from cosim.studies.executors import InlineExecutor


# ----------------------------------------------------------------------------- numbers
def test_fmt_gives_significant_digits_a_dash_for_missing_and_spells_inf():
    assert report.fmt(0.0123456) == "0.01235"
    assert report.fmt(123456.0, 3) == "1.23e+05"
    assert report.fmt(2) == "2"
    assert report.fmt(None) == report.fmt(math.nan) == "—"
    assert report.fmt(math.inf) == "inf" and report.fmt(-math.inf, 2) == "-inf"


def test_fmt_finite_gives_a_dash_for_anything_not_a_finite_number():
    assert report.fmt_finite(0.0123456) == "0.01235" and report.fmt_finite(7, 2) == "7"
    for x in (None, math.nan, math.inf, -math.inf, "0.5", [1.0]):
        assert report.fmt_finite(x) == "—", x


def test_to_float_reads_a_cell_and_gives_nan_where_it_is_no_number():
    assert report.to_float("0.25") == 0.25 and report.to_float(" -3 ") == -3.0
    assert report.to_float(4) == 4.0
    for cell in ("", "x", None, "1,5"):
        assert math.isnan(report.to_float(cell)), cell


# ----------------------------------------------------------------------------- files
def test_sha12_and_the_comment_readers(tmp_path):
    f = tmp_path / "gains.toml"
    f.write_text("# Tuned gains\n#\n#no space\n# last\nx = 1\n# not leading\n")
    assert report.sha12(f) == hashlib.sha256(f.read_bytes()).hexdigest()[:12]
    assert report.first_comment(f) == "Tuned gains"
    assert report.leading_comments(f) == ["Tuned gains", "", "no space", "last"]
    missing = tmp_path / "none.toml"
    assert report.sha12(missing) == "?"
    assert report.first_comment(missing) == "" and report.leading_comments(missing) == []
    plain = tmp_path / "plain.toml"
    plain.write_text("x = 1\n  # indented, not a comment line\n")
    assert report.first_comment(plain) == "" and report.leading_comments(plain) == []


def test_jsonable_converts_numpy_scalars_and_tuple_keys():
    x = {("zn", "pi3"): [np.float64(0.5), np.int64(3), (np.float32(0.25), "a")],
         7: {"n": np.bool_(True)}}
    out = report.jsonable(x)
    assert out == {"zn/pi3": [0.5, 3, [0.25, "a"]], "7": {"n": np.bool_(True)}}
    assert type(out["zn/pi3"][0]) is float and type(out["zn/pi3"][1]) is int
    assert report.jsonable({("a", "b"): 1}, key=":".join) == {"a:b": 1}
    json.dumps(report.jsonable({("a", "b"): [np.float64(1.0)]}))       # no TypeError


def test_markdown_is_built_line_by_line_and_written_with_one_newline_at_the_end(tmp_path):
    doc = report.Markdown()
    doc("# Title\n")
    doc.table(["a", "b"], [(1, "x"), (2.5, None)])
    doc.extend(["", "end"])
    doc()
    text = "# Title\n\n| a | b |\n|---|---|\n| 1 | x |\n| 2.5 | None |\n\nend\n\n"
    assert doc.text() == text
    assert doc.write(tmp_path / "r.md") == tmp_path / "r.md"
    assert (tmp_path / "r.md").read_text() == text


def test_markdown_table_and_replace_block(tmp_path):
    text = "intro\n| k | v |\n|---|---|\n| a | 1 |\nafter\n| k | w |\n"
    assert report.markdown_table(text, "| k") == "| k | v |\n|---|---|\n| a | 1 |\n"
    assert report.markdown_table(text, "| z") == ""
    doc = tmp_path / "README.md"
    doc.write_text("x\nEND\ny\nBEGIN\nold\nEND\n")            # an end before the begin
    assert not report.replace_block(doc, "BEGIN", "END", "new")
    assert doc.read_text() == "x\nEND\ny\nBEGIN\nold\nEND\n"


# ----------------------------------------------------------------------------- TOML
def _case(load, kp):
    """A row long enough that tomli-w writes it as an array of tables (``[[pd]]``)."""
    return dict(case=f"{load:g} kg", m_load=load, frequency=1 / 3, Kp_shoulder=kp,
                Kd_shoulder=kp / 10, Kp_elbow=kp, Kd_elbow=kp / 10, note="tuned on the loop")


SECTIONS = [(["the fuzzy PD"], {"fuzzy": {"shoulder": {"Kp_star": 1.5}}}),
            ([], {"fuzzy": {"elbow": {"Kp_star": 2.0}}}),
            (["first case"], {"pd": [_case(0.0, 3.0)]}),
            ([], {"pd": [_case(5.0, 4.0)]})]


def test_toml_text_has_the_header_each_sections_comments_and_tomli_ws_tables():
    assert report.toml_text(["Gains", "", "by a test"], SECTIONS[:2]) == (
        "# Gains\n#\n# by a test\n\n# the fuzzy PD\n[fuzzy.shoulder]\nKp_star = 1.5\n\n"
        "[fuzzy.elbow]\nKp_star = 2.0\n")


def test_write_toml_reads_back_as_the_merged_sections(tmp_path):
    path = report.write_toml(tmp_path / "gains.toml", ["Gains"], SECTIONS)
    assert path == tmp_path / "gains.toml" and not (tmp_path / "gains.toml.tmp").exists()
    assert tomllib.loads(path.read_text()) == {
        "fuzzy": {"shoulder": {"Kp_star": 1.5}, "elbow": {"Kp_star": 2.0}},
        "pd": [_case(0.0, 3.0), _case(5.0, 4.0)]}
    assert path.read_text().startswith("# Gains\n\n# the fuzzy PD\n[fuzzy.shoulder]\n")
    assert "\n# first case\n[[pd]]\ncase = \"0 kg\"\n" in path.read_text()


def test_write_toml_refuses_what_would_not_read_back_and_leaves_the_file(tmp_path):
    path = tmp_path / "gains.toml"
    path.write_text("old = 1\n")
    # a short array is written inline: after the [fuzzy.shoulder] table it would land in it
    sections = [([], {"fuzzy": {"shoulder": {"Kp_star": 1.5}}}), ([], {"pd": [{"Kp": 3.0}]})]
    with pytest.raises(RuntimeError, match=r"gains.toml: the TOML written would not read back "
                                           r"as its data$"):
        report.write_toml(path, [], sections)
    assert path.read_text() == "old = 1\n" and not (tmp_path / "gains.toml.tmp").exists()


# ----------------------------------------------------------------------------- figures
class ReversedExecutor:
    """An executor whose results come back last first (as a pool's may)."""

    def map(self, fn, items, shared=None):
        return reversed([(k, fn(item, shared)) for k, item in enumerate(items)])


def test_render_maps_each_specs_key_to_its_file_whatever_the_order():
    specs = [{"key": "heat", "n": 1}, {"key": ("b", 2), "n": 2}, {"key": 3, "n": 3}]

    def draw(spec, shared):
        assert shared is None
        return f"fig{spec['n']}.png"

    want = {"heat": "fig1.png", ("b", 2): "fig2.png", 3: "fig3.png"}
    assert report.render(draw, specs, ReversedExecutor(), progress=False) == want
    assert report.render(draw, specs, None, progress=False) == want       # in this process
    assert report.render(draw, [], InlineExecutor(), progress=False) == {}
