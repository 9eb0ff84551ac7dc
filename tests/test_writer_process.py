"""The results writer off the stepping loop (cosim/core/writer_process.py): the same bytes as
the writer called directly, every block on every exit path, the writer's errors raised on the
caller's side once, a bounded pool that waits instead of dropping, no process left behind."""
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.core.output import ResultWriter
from cosim.core.writer_process import WriterProcess

COLUMNS = ["time", "a", "b"]


def rows(n, k0=0):
    k = np.arange(k0, k0 + n, dtype=float)
    return np.column_stack([k * 1e-3, np.sin(k) / 3, np.exp(-k / 7)])


def direct(path, data, every=1, block=7):
    w = ResultWriter(path, COLUMNS, "csv", every)
    for i in range(0, len(data), block):
        w(data[i:i + block], i)
    w.close()
    return w


def test_the_file_is_byte_for_byte_what_the_writer_writes_directly(tmp_path):
    data = rows(1001)
    ref = direct(tmp_path / "direct.csv", data, every=3)
    w = WriterProcess(lambda: ResultWriter(tmp_path / "r.csv", COLUMNS, "csv", 3), 50, 3)
    for i in range(0, len(data), 120):          # blocks larger than the pool's: in pieces
        w(data[i:i + 120], i)
    w.close()
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "direct.csv").read_bytes()
    assert w.rows_written == ref.rows_written == 334
    assert w.stats.count == 1001 and w.last_time == data[-1, 0]
    assert w.waits >= 0


def test_the_block_is_copied_so_the_caller_may_reuse_its_buffer(tmp_path):
    w = WriterProcess(lambda: ResultWriter(tmp_path / "r.csv", COLUMNS), 10, 3, buffers=2)
    buf = rows(10)
    for k0 in range(0, 100, 10):
        buf[:] = rows(10, k0)
        w(buf, k0)
    w.close()
    direct(tmp_path / "direct.csv", rows(100), block=10)
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "direct.csv").read_bytes()


def test_drain_makes_the_rows_readable_and_the_attributes_current(tmp_path):
    w = WriterProcess(lambda: ResultWriter(tmp_path / "r.csv", COLUMNS), 10, 3)
    w(rows(25), 0)
    w.drain()
    assert w.rows_written == 25
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 26
    w.close()


def test_the_writers_constructor_error_is_raised_here(tmp_path):
    with pytest.raises(OSError) as err:
        WriterProcess(lambda: ResultWriter(tmp_path / "no" / "such" / "r.csv", COLUMNS), 10, 3)
    assert err.value.strerror == "No such file or directory"


class FailsAt:
    """A writer whose call for row ``k`` raises OSError(ENOSPC)."""

    def __init__(self, path, k):
        self.inner, self.k = ResultWriter(path, COLUMNS), k

    def __call__(self, block, k0):
        if k0 <= self.k < k0 + len(block):
            raise OSError(28, "No space left on device")
        self.inner(block, k0)

    def close(self):
        self.inner.close()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_writer_error_is_raised_once_by_the_next_call_or_drain(tmp_path):
    w = WriterProcess(lambda: FailsAt(tmp_path / "r.csv", 30), 10, 3)
    for k0 in range(0, 30, 10):
        w(rows(10, k0), k0)
    w(rows(10, 30), 30)                            # fails in the writer process
    with pytest.raises(OSError, match="No space left on device"):
        w.drain()
    w(rows(10, 40), 40)                            # no second report, not written
    w.drain()
    w.close()
    assert w.rows_written == 30
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 31


def test_an_error_not_yet_raised_is_raised_by_close(tmp_path):
    w = WriterProcess(lambda: FailsAt(tmp_path / "r.csv", 0), 10, 3)
    w(rows(10), 0)
    with pytest.raises(OSError, match="No space left on device"):
        w.close()
    w.close()                                      # once


class Gated:
    """A writer that writes nothing until ``gate`` is set (a disk that does not keep up)."""

    def __init__(self, path, gate):
        self.inner, self.gate = ResultWriter(path, COLUMNS), gate

    def __call__(self, block, k0):
        assert self.gate.wait(60), "the test's gate was never opened"
        self.inner(block, k0)

    def close(self):
        self.inner.close()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_full_pool_waits_for_the_writer_counts_it_and_loses_no_row(tmp_path, monkeypatch):
    gate = multiprocessing.get_context("fork").Event()
    wait_for_reply = WriterProcess._collect

    def collect(self, block):          # the caller is about to wait: let the writer go on
        if block:
            gate.set()
        return wait_for_reply(self, block)

    monkeypatch.setattr(WriterProcess, "_collect", collect)
    w = WriterProcess(lambda: Gated(tmp_path / "r.csv", gate), 10, 3, buffers=2)
    w(rows(10, 0), 0)
    w(rows(10, 10), 10)
    assert w.waits == 0 and not gate.is_set()
    w(rows(10, 20), 20)                # both buffers with the writer: waits, then goes on
    assert w.waits == 1
    for k0 in range(30, 200, 10):
        w(rows(10, k0), k0)
    w.close()
    assert w.rows_written == 200
    direct(tmp_path / "direct.csv", rows(200), block=10)
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "direct.csv").read_bytes()


def test_a_killed_caller_leaves_its_rows_closed_and_no_process(tmp_path):
    script = textwrap.dedent(f"""
        import os, signal, sys
        import numpy as np
        from cosim.core.output import ResultWriter
        from cosim.core.writer_process import WriterProcess
        w = WriterProcess(lambda: ResultWriter({str(tmp_path / 'r.parquet')!r}, ["time", "a"],
                                               "parquet"), 10, 2)
        for k0 in range(0, 50, 10):
            w(np.column_stack([np.arange(k0, k0 + 10.0), np.zeros(10)]), k0)
        print(w._pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=120, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert p.returncode == -signal.SIGKILL, p.stderr
    child = int(p.stdout.split()[0])
    import pyarrow.parquet as pq             # the writer process closed it: footer written
    for _ in range(600):                     # it ends by itself once it has closed the file
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        import time
        time.sleep(0.1)
    else:
        pytest.fail(f"writer process {child} still running a minute after its caller died")
    table = pq.read_table(tmp_path / "r.parquet")
    assert table.num_rows == 50 and table.column("time").to_pylist() == list(range(50))
