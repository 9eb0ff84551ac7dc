"""A small batch study in a child process, for the tests that stop one with a signal
(tests/test_study_resume.py).

    python tests/study_child.py faults --short --out DIR ...
    python tests/study_child.py paper --sensitivity --out DIR ...
    python tests/study_child.py sweep SPEC --out DIR ...

runs the command line (``cosim/cli/run.py``) on a small study: the fault campaign with the first
two faults of the catalogue, the sensitivity study with a stand-in task (the same records,
made up from the task's plant and case, no tuning), or a sweep (``cosim/sweep.py``). While
the file named by ``$EXO_STUDY_GATE`` does not exist, only the study's first runs finish (the
faults' first fault with the supervisor, the sensitivity's first plant, the sweep's fuzzy
runs) and the others wait: the study is
still running when the test signals it, however fast or slow the machine is. Without the
variable every run goes through.
"""
import os
import sys
import time

from cosim.studies import faults, reuse, sensitivity

GATE = "EXO_STUDY_GATE"
_run_case = faults.run_case
_run_task = reuse.run_task


def _wait_unless(free: bool) -> None:
    gate = os.environ.get(GATE)
    if gate and not free:
        while not os.path.exists(gate):
            time.sleep(0.02)


def gated_case(item, shared=None):
    case = item[0]
    _wait_unless(case.fault == faults.CATALOGUE[0].name and case.supervisor)
    return _run_case(item, shared)


def gated_task(task, shared=None):
    _wait_unless(task["settings"].get("controller.fuzzy") is True)
    return _run_task(task, shared)


def stand_in_task(task, shared=None):
    """A sensitivity task's record (:func:`cosim.studies.sensitivity.sensitivity_task`), its
    numbers made up from the plant and the case."""
    _wait_unless(task["b"] == sensitivity.B[0] and task["Jr"] == sensitivity.JR[0])
    x = 1.0 + task["b"] + 10.0 * task["Jr"] + task["case"]["m_load"] / 10.0
    y = 1.0 + task["case"]["frequency"]
    return dict(key=task["key"], status="ok", b=task["b"], Jr=task["Jr"],
                case=task["case"]["name"], Ku=10.0 * x, Tu=0.1 / x,
                zn=dict(position=[x, 2.0 * x], torque=[y, x], gains=[8 * x, x, 8 * x, x]),
                optimised=dict(position=[x / 2, 3.0 * x], torque=[y / 3, x / 3],
                               gains=[4 * x, x, 4 * x, x]),
                fuzzy=dict(position=[x / 1.5, x / y], torque=[y / 2, x], gains=[]))


if __name__ == "__main__":
    faults.CATALOGUE = faults.CATALOGUE[:2]
    faults.run_case = gated_case
    sensitivity.sensitivity_task = stand_in_task
    reuse.run_task = gated_task
    if sys.argv[1] == "sweep":
        from cosim.cli import sweep
        sys.exit(sweep.main(sys.argv[2:]))
    from cosim.cli import run as cli
    sys.exit(cli.main(sys.argv[1:]))
