"""A full disk (issue 24, case 1): the results file keeps its whole rows and says how many,
metrics.json is written where it fits (or one line says it is not), a Parquet file stays
readable up to its last complete row group, plots that do not fit are one line; and
metrics.json is strict JSON (case 13).

Tier 1: the writer with a full disk injected at its one write call (``output._write``),
everywhere; then the command line on a real 200 KB tmpfs where one can be mounted (root;
skipped with the reason elsewhere)."""
import errno
import math
import os
import re
import subprocess

import numpy as np
import pytest

from cli_helpers import ROOT, RUN, call, one_line, strict_json as strict
from cosim.core import output
from cosim.core.output import ResultWriter, read_results, write_metrics, write_results

COLUMNS = ["time", "a", "b"]


class FullDisk:
    """``output._write`` on a disk with ``room`` bytes left: what fits is written, then
    ENOSPC; afterwards ``then`` bytes are free (what the writer's truncation and its
    reserve give back)."""

    def __init__(self, room, then=0):
        self.room, self.then, self.full = room, then, 0

    def __call__(self, fd, view):
        if self.room <= 0:
            self.full += 1
            self.room = self.then
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(len(view), self.room)
        n = os.write(fd, view[:n])
        self.room -= n
        return n


def rows(n, k0=0):
    k = np.arange(k0, k0 + n, dtype=float)
    return np.column_stack([k * 1e-3, np.sin(k), np.cos(k) / 3])


# ------------------------------------------------------------------ CSV, injected
def _full_csv(tmp_path, monkeypatch, room):
    path = tmp_path / "results.csv"
    w = ResultWriter(path, COLUMNS)
    disk = FullDisk(room=room)
    monkeypatch.setattr(output, "_write", disk)
    with pytest.raises(OSError, match="No space left on device"):
        w(rows(500), 0)
    w(rows(500, 500), 500)              # the master hands the rest over: ignored
    w.close()
    return path, w, disk


def test_the_csv_keeps_its_whole_rows_and_counts_them(tmp_path, monkeypatch):
    ref = tmp_path / "ref.csv"
    write_results(type("R", (), dict(data=rows(500), columns=COLUMNS))(), ref)
    lines = ref.read_bytes().splitlines(keepends=True)
    room = sum(len(x) for x in lines[1:201]) + len(lines[201]) // 2   # 200 rows and a half
    path, w, disk = _full_csv(tmp_path, monkeypatch, room)
    assert path.read_bytes() == b"".join(lines[:201])       # header + 200 whole rows
    assert w.rows_written == 200 and w.written_until == rows(500)[199, 0]
    assert w.failure.errno == errno.ENOSPC and disk.full == 1   # nothing tried after it
    assert w.stats.count == 500          # the rows computed (metrics' "rows")
    assert read_results(path)[1].shape == (200, 3)


def test_a_csv_full_on_a_line_boundary_has_no_partial_row(tmp_path, monkeypatch):
    ref = tmp_path / "ref.csv"
    write_results(type("R", (), dict(data=rows(500), columns=COLUMNS))(), ref)
    lines = ref.read_bytes().splitlines(keepends=True)
    path, w, _ = _full_csv(tmp_path, monkeypatch, sum(len(x) for x in lines[1:4]))
    assert w.rows_written == 3 and path.read_bytes() == b"".join(lines[:4])


def test_a_disk_full_before_the_header_refuses_the_file(tmp_path, monkeypatch):
    monkeypatch.setattr(output, "_write", FullDisk(room=3))
    with pytest.raises(OSError, match="No space left"):
        ResultWriter(tmp_path / "results.csv", COLUMNS)
    assert not (tmp_path / "results.csv").exists()


# ------------------------------------------------------------------ Parquet, injected
def _parquet(tmp_path, monkeypatch, disk_after, n=1000, then=math.inf):
    pytest.importorskip("pyarrow")
    monkeypatch.setattr(ResultWriter, "GROUP_ROWS", 100)
    path = tmp_path / "results.parquet"
    w = ResultWriter(path, COLUMNS, "parquet")
    data = rows(n)
    for k0 in range(0, n, 50):
        if k0 == disk_after:
            monkeypatch.setattr(output, "_write", FullDisk(room=200, then=then))
        try:
            w(data[k0:k0 + 50], k0)
        except OSError:
            pass
    w.close()
    return path, w, data


def test_a_parquet_file_stays_readable_to_its_last_complete_row_group(tmp_path, monkeypatch):
    path, w, data = _parquet(tmp_path, monkeypatch, disk_after=350)   # fills in group 4
    assert w.failure is not None and w.footer_error is None
    names, got = read_results(path)
    assert names == COLUMNS and w.rows_written == 300 and got.shape == (300, 3)
    np.testing.assert_array_equal(got, data[:300])
    assert w.written_until == data[299, 0]
    assert not (tmp_path / ".results.parquet.reserve").exists()


def test_a_parquet_footer_that_does_not_fit_is_said(tmp_path, monkeypatch):
    path, w, _ = _parquet(tmp_path, monkeypatch, disk_after=350, then=0)
    assert w.footer_error is not None and w.rows_written == 0


def test_a_parquet_run_fills_the_disk_at_its_end(tmp_path, monkeypatch):
    """The last group and the footer are written by close(): the whole groups stay."""
    pytest.importorskip("pyarrow")
    path = tmp_path / "results.parquet"
    w = ResultWriter(path, COLUMNS, "parquet")
    w(rows(500), 0)
    monkeypatch.setattr(output, "_write", FullDisk(room=100, then=math.inf))
    w.close()                            # never raises: the failure is kept
    assert w.failure is not None and w.rows_written == 0
    assert read_results(path)[1].shape == (0, 3)


def test_parquet_writes_row_groups_as_they_fill(tmp_path, monkeypatch):
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq
    monkeypatch.setattr(ResultWriter, "GROUP_ROWS", 100)
    w = ResultWriter(tmp_path / "results.parquet", COLUMNS, "parquet")
    w(rows(250), 0)
    w.close()
    f = pq.ParquetFile(str(tmp_path / "results.parquet"))
    assert [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)] == [250]
    w = ResultWriter(tmp_path / "results.parquet", COLUMNS, "parquet")
    for k0 in range(0, 250, 50):
        w(rows(50, k0), k0)
    w.close()
    f = pq.ParquetFile(str(tmp_path / "results.parquet"))
    assert [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)] == [100, 100, 50]


# ------------------------------------------------------------------ metrics.json
def test_metrics_json_is_strict_and_says_what_was_not_finite(tmp_path):
    m = dict(rms_position_error=dict(shoulder=math.nan, elbow=0.5), lateness=[1.0, math.inf],
             n=np.float64(-math.inf), ended="failed")
    got = strict(write_metrics(m, tmp_path / "metrics.json").read_text())
    assert got["rms_position_error"] == dict(shoulder=None, elbow=0.5)
    assert got["lateness"] == [1.0, None] and got["n"] is None
    assert got["not_finite"] == {"rms_position_error.shoulder": "nan", "lateness[1]": "inf",
                                 "n": "-inf"}


def test_metrics_json_goes_over_the_running_marker_when_the_disk_is_full(tmp_path,
                                                                         monkeypatch):
    from cosim.core import outdir
    outdir.mark_running(tmp_path, tmp_path / "results.csv")
    assert strict((tmp_path / "metrics.json").read_text())["ended"] == "running"
    real_open = open

    def full_open(path, *a, **k):        # the temporary file of the atomic write: no space
        if str(path).endswith(".tmp"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_open(path, *a, **k)

    monkeypatch.setattr("builtins.open", full_open)
    write_metrics(dict(ended="done", rows=3), tmp_path / "metrics.json")
    monkeypatch.undo()
    assert strict((tmp_path / "metrics.json").read_text()) == dict(ended="done", rows=3)


# ------------------------------------------------------------------ the command line
@pytest.fixture
def tiny_disk(tmp_path):
    """A 200 KB tmpfs (root only; skipped with the reason where it cannot be mounted)."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a 200 KB tmpfs needs root")
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if p.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.fixture(scope="module")
def system():
    if not (ROOT / "fmus" / "ExoSystem.ssp").exists():
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")


@pytest.mark.fmu
def test_a_run_on_a_full_disk_says_the_true_count_of_whole_rows(system, tiny_disk):
    out = tiny_disk / "o"
    line = one_line(call(RUN, "default", "--no-plots", "--out", out), 1,
                    r"^run.py: error: writing .*results.csv failed \(No space left on device\); "
                    r"it holds (\d+) rows \(t = 0 to [\d.]+ s\), the last one whole; "
                    r"metrics.json says so; free space or give another --out$")
    n = int(re.search(r"it holds (\d+) rows", line).group(1))
    text = (out / "results.csv").read_bytes()
    assert text.endswith(b"\n") and text.count(b"\n") == n + 1
    assert read_results(out / "results.csv")[1].shape[0] == n > 0
    m = strict((out / "metrics.json").read_text())
    assert m["ended"] == "failed" and m["rows_written"] == n and m["rows"] > n
    assert m["failure"]["text"] in line


@pytest.mark.fmu
def test_a_parquet_run_on_a_full_disk_leaves_a_readable_file(system, tiny_disk):
    out = tiny_disk / "o"
    one_line(call(RUN, "default", "--no-plots", "--format", "parquet", "--out", out), 1,
             r"writing .*results.parquet failed \(No space left on device\); it holds 0 rows, "
             r"in whole row groups of 65536 rows; metrics.json says so")
    names, data = read_results(out / "results.parquet")
    assert len(names) > 30 and data.shape == (0, len(names))
    assert strict((out / "metrics.json").read_text())["rows_written"] == 0
    assert sorted(os.listdir(out)) == [".cosim.lock", "metrics.json", "results.parquet",
                                       "results.units.json"]


@pytest.mark.fmu
def test_plots_that_do_not_fit_are_one_line(system, tiny_disk):
    out = tiny_disk / "o"
    p = call(RUN, "default", "--format", "parquet", "--output-interval", "0.01", "--out", out)
    one_line(p, 1, r"^run.py: error: writing .*plots.png failed \(No space left on device\); "
                   r".*results.parquet and metrics.json are complete; free space, or give "
                   r"--no-plots$")
    assert not (out / "plots.png").exists()
    assert strict((out / "metrics.json").read_text())["ended"] == "done"
    assert read_results(out / "results.parquet")[1].shape[0] == 301
