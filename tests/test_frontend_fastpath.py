"""The front-end's fast path (fmu_common/fmu_fastpath.h): fmi2GetReal/fmi2SetReal of a slave's
Real inputs and outputs served in C from the slave's ``_v``, and the controller's fmi2DoStep
and fmi2GetInteger served by its compiled core, with the same results, to the bit, as through
pythonfmu's wrapper (``EXO_FMU_FASTPATH=0``).

Each FMU is driven through FMPy by a seeded random stream of calls (sets of inputs, gets of
any Real and Integer, steps, a tunable parameter set during the run, inputs that overflow the
law, a non-finite input, FMU states got, restored and serialized, a reset and a second run)
once with the fast path and once without; every value read, every status and every logged
message must agree bit for bit. Whether a call entered Python is seen by counting the calls
of the slave's own methods.
"""
import gc
import json
import os
import random
import struct
import sys

import pytest
from fmpy.fmi1 import FMICallException

from conftest import FMU_DIR
from fmi_helpers import Fmu, FmiLog

pytestmark = pytest.mark.fmu

DRIVEN = ("ExoPlant", "FuzzyPDController", "SafetySupervisor", "HumanMotion")
TUNABLE = {"ExoPlant": "m_load", "FuzzyPDController": "shoulder.Kp_star",
           "SafetySupervisor": None, "HumanMotion": None}


@pytest.fixture(scope="module")
def fmus():
    loaded = {}
    for name in DRIVEN:
        path = FMU_DIR / f"{name}.fmu"
        if not path.exists():
            pytest.skip(f"{path} not built (make fmus)")
        loaded[name] = Fmu(path)
    yield loaded
    for f in loaded.values():
        f.cleanup()


@pytest.fixture
def fast_path(monkeypatch):
    """Set the fast path on or off for the instances initialized after the call."""
    def switch(on: bool):
        if on:
            monkeypatch.delenv("EXO_FMU_FASTPATH", raising=False)
        else:
            monkeypatch.setenv("EXO_FMU_FASTPATH", "0")
    return switch


def the_slave(name):
    """The Python slave of the one live instance of FMU ``name`` (pythonfmu loads it as the
    module ``name`` into this interpreter)."""
    cls = getattr(sys.modules[name], name)
    gc.collect()                  # freed instances of earlier tests
    live = [o for o in gc.get_objects() if isinstance(o, cls)]
    assert len(live) == 1, live
    return live[0]


def bits(values):
    return [struct.pack("<d", v).hex() for v in values]


def call(record, what, fn, *args):
    """fn(*args), its values (bit for bit) or its failing status appended to ``record``;
    False if it failed."""
    try:
        out = fn(*args)
    except FMICallException as err:
        record.append((what, "status", int(err.status)))
        return False
    if what.startswith("get") and out is not None:
        record.append((what, bits(out)))
    return out if out is not None else True


def drive(fmu, name, seed):
    """One instance through a random call stream; the record of what it returned."""
    rng = random.Random(seed)
    reals = [v for v in fmu.md.modelVariables if v.type == "Real"]
    inputs = [v.valueReference for v in reals if v.causality == "input"]
    outputs = [v.valueReference for v in reals if v.causality == "output"]
    anyreal = [v.valueReference for v in reals]
    selectors = {fmu.vr[n] for n in ("shoulder.fallback", "elbow.fallback") if n in fmu.vr}
    ints = [v.valueReference for v in fmu.md.modelVariables
            if v.type in ("Integer", "Enumeration") and v.causality == "output"]
    tunable = TUNABLE[name] and fmu.vr[TUNABLE[name]]
    record = []
    log = FmiLog()
    s = fmu.slave("fast", log)
    h = 1e-3
    for run in range(2):
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        n, saved = 0, None          # communication point n * h
        for k in range(60):
            if inputs and rng.random() < 0.8:
                vrs = rng.sample(inputs, rng.randint(1, len(inputs)))
                values = [rng.uniform(-0.6, 0.6) if vr not in selectors or k in (10, 11)
                          else 0.0 for vr in vrs]        # the plant's selectors mostly off
                if k == 45 and run == 1:
                    values[0] = float("nan")          # the step that follows fails
                if k == 50 and run == 0:
                    values = [1e306] * len(vrs)       # the controller's law overflows
                if k == 55 and run == 0 and "shoulder.U" in fmu.vr:
                    vrs, values = [fmu.vr["shoulder.U"]], [1e9]     # the plant diverges
                call(record, "set", s.setReal, vrs, values)
            if outputs:
                call(record, "get outputs", s.getReal, outputs)
            call(record, "get some", s.getReal, rng.sample(anyreal, min(len(anyreal), 5)))
            if ints:
                call(record, "get integers", s.getInteger, ints)
            if tunable is not None and k == 20:
                call(record, "set tunable", s.setReal, [tunable, inputs[0]], [1.25, 0.1])
            if k == 30:
                saved, n_saved = call(record, "save state", s.getFMUstate), n
            if k == 40 and saved:
                call(record, "setFMUstate", s.setFMUstate, saved)
                n = n_saved
                call(record, "get restored", s.getReal, anyreal)
            if not call(record, "doStep", s.doStep, n * h, h):
                break
            n += 1
        call(record, "get end", s.getReal, anyreal)
        if saved:
            blob = s.serializeFMUstate(saved)
            record.append(("serialized", bytes(blob)))
            s.freeFMUstate(saved)
            again = s.deSerializeFMUstate(blob)
            call(record, "setFMUstate (deserialized)", s.setFMUstate, again)
            call(record, "get deserialized", s.getReal, anyreal)
            s.freeFMUstate(again)
        s.reset()
    s.freeInstance()
    return record + [("log", m) for m in log.messages]


@pytest.mark.parametrize("name", DRIVEN)
def test_results_are_bit_identical_with_the_fast_path_on_and_off(fmus, fast_path, name):
    records = {}
    for on in (True, False):
        fast_path(on)
        records[on] = [drive(fmus[name], name, seed) for seed in (1, 2)]
    for seed, (a, b) in enumerate(zip(records[True], records[False]), start=1):
        assert len(a) == len(b), f"{name} seed {seed}: {len(a)} calls vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert x == y, f"{name} seed {seed}, call {i}: fast {x} != wrapper {y}"


class Counting:
    """Counts the calls of a slave's own get_real/set_real (instance attributes shadow the
    class's methods for pythonfmu's wrapper)."""

    def __init__(self, slave):
        self.gets = self.sets = 0
        self.steps = self.integers = 0
        get, put, step = slave.get_real, slave.set_real, slave.do_step
        get_integer = slave.get_integer

        def get_real(vrs):
            self.gets += 1
            return get(vrs)

        def set_real(vrs, values):
            self.sets += 1
            return put(vrs, values)
        def do_step(current_time, step_size):
            self.steps += 1
            return step(current_time, step_size)

        def integers(vrs):
            self.integers += 1
            return get_integer(vrs)
        slave.get_real, slave.set_real, slave.do_step = get_real, set_real, do_step
        slave.get_integer = integers


@pytest.mark.parametrize("on", [True, False], ids=["fast path", "EXO_FMU_FASTPATH=0"])
def test_the_controllers_steps_and_values_do_not_enter_the_slave(fmus, fast_path, on):
    """The controller's sets, gets and steps are the front-end's but for the first get
    (outputs stale after initialization), the first step (after it the front-end asks for
    the compiled step), and the first step after an FMU state is restored (a new law)."""
    fast_path(on)
    fmu = fmus["FuzzyPDController"]
    reals = [v for v in fmu.md.modelVariables if v.type == "Real"]
    inputs = [v.valueReference for v in reals if v.causality == "input"]
    outputs = [v.valueReference for v in reals if v.causality == "output"]
    counts = [fmu.vr[f"{j}.saturation_count"] for j in ("shoulder", "elbow")]
    s = fmu.slave("counted", FmiLog())
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    count = Counting(the_slave("FuzzyPDController"))
    s.getReal(outputs)
    first = count.gets
    saved = None
    for k in range(10):
        if k == 5:
            saved = s.getFMUstate()
        if k == 8:
            s.setFMUstate(saved)
        t = (k if k < 8 else k - 3) * 1e-3
        s.setReal(inputs, [0.01 * k] * len(inputs))
        s.doStep(t, 1e-3)
        s.getReal(outputs)
        s.getReal(inputs[:1])
        s.getInteger(counts)
    s.freeFMUstate(saved)
    s.freeInstance()
    assert first == 1
    calls = (count.gets, count.sets, count.steps, count.integers)
    assert calls == ((1, 0, 2, 0) if on else (21, 10, 10, 10))


@pytest.mark.parametrize("on", [True, False], ids=["fast path", "EXO_FMU_FASTPATH=0"])
def test_the_plants_steps_and_outputs_do_not_enter_the_slave(fmus, fast_path, on):
    """The plant's steps and its outputs (feedthrough: stale after every step and every set
    of q_H) are the core's but for the first step and a step with a selector set (Eq. P12:
    the slave selects the voltage), and the outputs follow q_H at once."""
    fast_path(on)
    fmu = fmus["ExoPlant"]
    outputs = [v.valueReference for v in fmu.md.modelVariables if v.causality == "output"]
    U, qh, fb = fmu.vr["shoulder.U"], fmu.vr["shoulder.qH"], fmu.vr["shoulder.fallback"]
    thm = fmu.vr["shoulder.THM"]
    s = fmu.slave("counted", FmiLog())
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    count = Counting(the_slave("ExoPlant"))
    moved = []
    for k in range(10):
        s.setReal([U, fb], [0.5, 1.0 if k == 6 else 0.0])
        s.doStep(k * 1e-3, 1e-3)
        before = s.getReal(outputs)[thm - outputs[0]]
        s.setReal([qh], [0.01 * k + 0.2])
        moved.append(s.getReal([thm])[0] != before)
    s.freeInstance()
    assert all(moved)
    calls = (count.gets, count.sets, count.steps)
    assert calls == ((0, 0, 2) if on else (20, 20, 10))


@pytest.mark.parametrize("on", [True, False], ids=["fast path", "EXO_FMU_FASTPATH=0"])
def test_a_diverging_plant_step_is_rejected_and_leaves_the_state(fmus, fast_path, on):
    """The core gives a diverging step back to do_step, which fails it: the state saved after
    it is the one the step started from (the first six outputs before it), as before the fast
    path."""
    fast_path(on)
    fmu = fmus["ExoPlant"]
    outputs = [v.valueReference for v in fmu.md.modelVariables if v.causality == "output"]
    s = fmu.slave("diverging", FmiLog())
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(5):
        s.setReal([fmu.vr["shoulder.U"]], [0.5])
        s.doStep(k * 1e-3, 1e-3)
    s.setReal([fmu.vr["shoulder.U"]], [1e12])
    before = s.getReal(outputs)
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        s.doStep(5e-3, 1e-3)
    saved = s.getFMUstate()
    state = json.loads(bytes(s.serializeFMUstate(saved)))["slave"]["x"]
    s.freeFMUstate(saved)
    s.freeInstance()
    assert bits(state) == bits(before[:6])          # q1, q2, dq1, dq2, i1, i2: the outputs


def test_a_slave_with_its_own_get_real_is_not_attached():
    sys.path.insert(0, str(FMU_DIR.parent / "fmu_common"))
    try:
        import slave_base
    finally:
        sys.path.pop(0)

    class Own(slave_base.SlaveBase):
        def get_real(self, vrs):
            return super().get_real(vrs)

        def do_step(self, current_time, step_size):
            return True

    slave = Own(instance_name="own", resources=os.getcwd())
    assert slave_base._attach_fast_path(slave) is False
