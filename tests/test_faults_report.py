"""The fault campaign's report (cosim/studies/faults_report.py): the headline, faults.csv and
the table it writes between its markers in docs/RESULTS.md (make readme)."""
from cosim.studies import faults, faults_report


def test_the_headline_counts_the_whole_run_beside_the_onset_on():
    def row(sup, run, after, reason=""):
        return dict(supervisor=sup, peak_force_run_N=run, peak_force_N=after, reason=reason)
    rows = [row(True, 151.0, 80.0), row(True, 150.0, 150.0), row(True, 200.0, 200.0,
                                                                   "uncontainable: x"),
            row(True, "", "", "refused: y"), row(False, 120.0, 20.0), row(False, 400.0, 400.0)]
    assert faults_report.headline(rows) == (
        "**with the supervisor 1 of 3 rows within 150 N over the whole run (2 after the onset "
        "alone), 1 `uncontainable:`; without it 1 of 2 rows within 150 N over the whole run "
        "(1 after the onset alone).**")


def test_the_readme_table_is_written_between_its_markers(tmp_path):
    table = tmp_path / "faults.csv"
    faults_report.write_csv([dict(fault="THM_stuck", joint="elbow", m_load=10.0, supervisor=True,
                           detected=True, detect_ms=1.0, safe_ms=1.0, peak_force_run_N=151.25,
                           peak_force_N=12.345678, peak_THM_Nm=1.0, peak_error_rad=0.5,
                           reason="torque")], table)
    assert table.read_text().splitlines() == [
        ",".join(faults.COLUMNS), "THM_stuck,elbow,10,true,true,1,1,151.2,12.35,1,0.5,torque"]
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{faults_report.README_BEGIN}\nold\n{faults_report.README_END}\nb\n")
    assert faults_report.update_readme(readme, table)
    text = readme.read_text()
    assert "old" not in text and "| THM_stuck | elbow | 10 | true |" in text
    assert text.startswith("a\n") and text.endswith(f"{faults_report.README_END}\nb\n")
    other = tmp_path / "other.md"
    other.write_text("no markers\n")
    assert not faults_report.update_readme(other, table) and other.read_text() == "no markers\n"
