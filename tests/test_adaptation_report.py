"""The adaptation study's report (cosim/studies/adaptation_report.py): the span sentence and
the READMEs' paragraph, every number from the study's record, written between its markers."""
from cosim.studies import adaptation as ad
from cosim.studies import adaptation_report as adr
from cosim.studies import tuning as tc


def test_the_span_sentence_says_why_the_span_is_short():
    rec = dict(adaptive=dict(span=[1.6, 2.0], cells=[{}], nfev=900, least_force=dict(
        n=12, peak_force=131.5, cell="10 kg", safe=False)))
    s = adr.span_sentence(rec)
    assert s.startswith("the shipped design's scheduled Kp spans 1.6 : 1 (shoulder) and 2 : 1 "
                        "(elbow) over the 0 kg run, short of the 2 : 1 asked: of the 900 ")
    assert "the 12 robustly stable ones with the authority to span 2 : 1 at both joints " \
           "pressed at least 131.5 N into the wearer (10 kg), over the 120 N limit" in s
    rec["adaptive"]["span"] = [2.1, 2.0]
    assert adr.span_sentence(rec).endswith("at least the 2 : 1 asked")


def _study_record():
    cells = [dict(cell=c[0], position=[0.01, 0.01], torque=[1.0, 1.0], peak_force=100.0 + k,
                  span=[1.9, 2.1], saturated=0.0) for k, c in enumerate(ad.CELLS)]
    fixed = [dict(seed=s, J=0.02 + 0.001 * s, J_rms=0.02 + 0.001 * s, cells=[
        dict(c, position=[0.005, 0.005]) for c in cells]) for s in (1, 2)]
    adaptive = dict(J=1.1, J_rms=0.04, cells=cells, span=[1.9, 2.1], nfev=50,
                    least_force=dict(n=3, peak_force=140.0, cell="10 kg", safe=False))
    rec = dict(adaptive=adaptive, fixed=fixed)
    rec.update(ad.compare(adaptive, fixed))
    return rec


def test_the_readmes_paragraph_is_written_from_the_study_between_its_markers(tmp_path):
    rec = _study_record()
    text = adr.readme_paragraph(rec)
    assert text.startswith("**A scheduler with authority does not pay here.**")
    assert "the best adaptive fuzzy PD tracks to a mean position RMS of 0.04 rad, the best " \
           "fixed PD to 0.021 rad" in text
    assert "0 kg 0.5, 5 kg 0.5" in text and "its peak force is 103 N" in text
    assert "short of the 2 : 1 asked" in text and "at least 140 N" in text
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{adr.README_BEGIN}\nold text 0.123\n{adr.README_END}\nrest\n")
    assert adr.update_readme(readme, rec)
    assert readme.read_text() == (f"intro\n{adr.README_BEGIN}\n{text}\n{adr.README_END}\n"
                                  "rest\n")
    other = tmp_path / "other.md"
    other.write_text("no markers\n")
    assert not adr.update_readme(other, rec) and other.read_text() == "no markers\n"
    for path in (tc.ctl.TUNED_GAINS_FILE.parent / "README.md",
                 tc.ctl.TUNED_GAINS_FILE.parents[1] / "README.md"):
        assert adr.README_BEGIN in path.read_text() and adr.README_END in path.read_text()
