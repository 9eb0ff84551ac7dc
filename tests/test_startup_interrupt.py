"""A Ctrl-C while a command starts (issue 24, case 8): one line and exit status 130 from
every command line, no traceback (cosim/startup.py).

The child restores SIGINT's default disposition (a background job of a non-interactive
shell would ignore it) and waits at its start on a FIFO (``EXO_COSIM_STARTUP_FIFO``): the
test knows it is there when the FIFO has a reader (a non-blocking open for writing
succeeds), and sends SIGINT then."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli_helpers import ENV, ROOT
from cosim import startup

PY = sys.executable
COMMANDS = [
    ([PY, "cosim/run.py", "default"], "run.py"),
    ([PY, "cosim/sweep.py", "smoke"], "sweep.py"),
    ([PY, "cosim/tune.py", "pd"], "tune.py"),
    ([str(Path(PY).parent / "exo-cosim"), "run", "default"], "exo-cosim run"),
    ([PY, "hil/peer.py"], "peer.py"),
    ([PY, "-m", "hil.peer"], "peer.py"),
] + [([PY, f"tools/{name}"], name) for name in sorted(os.listdir(ROOT / "tools"))
     if name.endswith(".py")]


@pytest.mark.parametrize("cmd, prog", COMMANDS, ids=[p for _, p in COMMANDS])
def test_ctrl_c_while_starting_is_one_line_and_130(tmp_path, cmd, prog):
    if not Path(cmd[0]).exists():
        pytest.skip(f"{cmd[0]} is not installed: run 'make'")
    fifo = tmp_path / "start"
    os.mkfifo(fifo)
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**ENV, startup.FIFO_ENV: str(fifo)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        fd = None
        while fd is None:                # opens once the child waits in startup.guard
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:              # ENXIO: no reader yet
                assert proc.poll() is None, ("it never waited at its start", proc.communicate())
                time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        os.close(fd)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (proc.returncode, err, out) == (130, f"{prog}: interrupted while starting; "
                                                "nothing done\n", "")


def test_a_ctrl_c_that_escapes_a_command_is_one_line(capsys):
    def main():
        raise KeyboardInterrupt

    assert startup.run(main) == 130
    assert capsys.readouterr().err.endswith(": interrupted\n")


def test_an_imported_script_installs_nothing():
    before = signal.getsignal(signal.SIGINT)
    startup.guard("cosim.run", "run.py")
    assert signal.getsignal(signal.SIGINT) is before
