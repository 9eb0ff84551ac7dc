"""Recorded inputs: a CSV with a UTF-8 byte-order mark is read (spreadsheet programs write
one), a file that is not UTF-8 is refused with one message, and the replay FMU's model keeps
a long recording compactly (array('d'), read row by row)."""
import subprocess
import sys
from array import array

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "hil" / "replay_fmu"))
import voltagereplay_model as replay  # noqa: E402
import humanmotion_model as human  # noqa: E402


def test_a_voltage_recording_with_a_bom_is_read(tmp_path):
    p = tmp_path / "u.csv"
    p.write_bytes("\ufefftime,shoulder.U,elbow.U\n0,1,2\n0.5,3,4\n".encode("utf-8"))
    rec = replay.load(str(p), 48.0)
    assert isinstance(rec.time, array) and list(rec.time) == [0.0, 0.5]
    assert rec.sample(0.7) == (3.0, 4.0) and rec.sample(0.1) == (1.0, 2.0)


def test_a_motion_recording_with_a_bom_is_read(tmp_path):
    p = tmp_path / "q.csv"
    p.write_bytes("\ufefftime,shoulder.qH,elbow.qH\n0,0,0\n1,1,2\n".encode("utf-8"))
    rec = human.load_recording(str(p))
    assert rec.sample(0.5)[:2] == (0.5, 1.0)


@pytest.mark.parametrize("load, error", [(lambda p: replay.load(p, 48.0), replay.ReplayError),
                                         (human.load_recording, human.MotionError)])
def test_a_recording_that_is_not_utf8_is_refused(tmp_path, load, error):
    p = tmp_path / "x.csv"
    p.write_bytes(b"time,a\xff\n")
    with pytest.raises(error, match=r"x.csv: not UTF-8 text \(byte 0xff at offset 6\); save "
                                    r"the recording as UTF-8 CSV"):
        load(str(p))


def test_a_missing_column_is_named_with_its_invisible_characters_shown(tmp_path):
    p = tmp_path / "u.csv"
    p.write_text("time,shoulder.U,\u200belbow.U\n0,1,2\n")
    with pytest.raises(replay.ReplayError, match=r"missing column\(s\) elbow.U \(found 'time', "
                                                 r"'shoulder.U', '\\u200belbow.U'\)"):
        replay.load(str(p), 48.0)


@pytest.mark.slow
def test_a_recording_of_a_million_rows_stays_under_100_mb(tmp_path):
    p = tmp_path / "long.csv"
    code = f"""
import sys
sys.path.insert(0, {str(ROOT / 'hil' / 'replay_fmu')!r})
with open({str(p)!r}, "w") as fh:
    fh.write("time,shoulder.U,elbow.U\\n")
    for k in range(1_000_000):
        fh.write(f"{{k * 1e-3!r}},{{(k % 97) * 0.25 - 12.0!r}},{{(k % 89) * -0.125!r}}\\n")
import voltagereplay_model as m
rec = m.load({str(p)!r}, 48.0)
assert len(rec.time) == 1_000_000 and rec.sample(500.0005) == ((500000 % 97) * 0.25 - 12.0,
                                                              (500000 % 89) * -0.125)
# VmHWM: this process's peak since exec (ru_maxrss would include pytest's size at the fork)
print([int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
      / 1024)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    peak_mb = float(out.stdout.strip())
    print(f"VoltageReplay model, 1e6 rows: peak RSS {peak_mb:.1f} MB")
    assert peak_mb <= 100.0, f"peak RSS {peak_mb:.1f} MB for 1e6 rows"
