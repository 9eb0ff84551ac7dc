"""The one slave base (fmu_common/slave_base.py) and what the models share (model_common.py).

Each FMU ships its own copy of them under a name unique to it; two FMUs in one interpreter
each run their own copy (an FMU built from another version of the base keeps it). The base's
contract in-process: a refusal or a failure is logged at fmi2Error and never raised, the
instance then stays failed, a fixed parameter set after initialization fails it.
"""
import math
import subprocess
import sys
import zipfile

import pytest
from pythonfmu.enums import Fmi2Status

from conftest import FMU_DIR, ROOT

sys.path.insert(0, str(ROOT / "tools"))
import build_fmus  # noqa: E402

import exoplant_slave_base as base  # noqa: E402  (plant_fmu/, a link to fmu_common/)

SHARED = ROOT / "fmu_common"


def test_every_fmu_folder_links_the_one_source_under_its_own_name():
    prefixes = set()
    for name, spec in build_fmus.fmu_specs().items():
        files = build_fmus.shared_files(name, spec)
        assert [f.name for f in files] == [f"{spec['prefix']}_{m}.py" for m in spec["shared"]]
        assert "slave_base" in spec["shared"], f"{name} does not ship the slave base"
        for f in files:
            assert f.is_symlink() and f.resolve().parent == SHARED, f
        assert spec["prefix"] not in prefixes, f"{name}: prefix {spec['prefix']} taken twice"
        prefixes.add(spec["prefix"])
    standin = ROOT / "cosim" / "standin" / "cosim_standin_slave_base.py"
    assert standin.resolve() == SHARED / "slave_base.py"


@pytest.mark.fmu
@pytest.mark.parametrize("name", ["HumanMotion", "ExoPlant", "FuzzyPDController", "UdpBridge",
                                  "VoltageReplay"])
def test_each_built_fmu_ships_a_copy_of_the_shared_source_under_its_prefix(name):
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"fmus/{name}.fmu is not built: run 'make fmus'")
    spec = build_fmus.fmu_specs()[name]
    with zipfile.ZipFile(path) as z:
        for module in spec["shared"]:
            shipped = z.read(f"resources/{spec['prefix']}_{module}.py")
            assert shipped == (SHARED / f"{module}.py").read_bytes(), (
                f"fmus/{name}.fmu: its {module} is not fmu_common/{module}.py: run 'make fmus'")
        slave = z.read(f"resources/{path.stem}.py").decode()
        assert f"import {spec['prefix']}_slave_base as base" in slave


TWO_FMUS = r"""
import gc, sys
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

dirs, slaves = {}, []
for path in sys.argv[1:]:
    md = read_model_description(path)
    d = extract(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=md.modelName)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 1e-3)
    dirs[md.modelName] = Path(d).resolve()
    slaves.append(s)

import_names = {"ExoPlant": "exoplant", "FuzzyPDController": "fuzzypd"}
bases = {}
for obj in gc.get_objects():
    cls = type(obj)
    if cls.__name__ in import_names and cls.__module__ == cls.__name__:
        prefix = import_names[cls.__name__]
        base = cls.__mro__[1]
        module = sys.modules[base.__module__]
        assert base.__name__ == "SlaveBase" and base.__module__ == f"{prefix}_slave_base", base
        here = dirs[cls.__name__] / "resources"
        assert Path(module.__file__).resolve().parent == here, (module.__file__, here)
        model = sys.modules[f"{prefix}_model"]
        common = sys.modules[model.check_bounds.__module__]
        assert common.__name__ == f"{prefix}_model_common", common
        assert Path(common.__file__).resolve().parent == here, (common.__file__, here)
        bases[cls.__name__] = (base, getattr(module, "BASE_MARK", None))
assert set(bases) == {"ExoPlant", "FuzzyPDController"}, bases
assert bases["ExoPlant"][0] is not bases["FuzzyPDController"][0]
print("plant:", bases["ExoPlant"][1], "controller:", bases["FuzzyPDController"][1])
for s in slaves:
    s.terminate()
    s.freeInstance()
"""


@pytest.mark.fmu
def test_two_fmus_in_one_interpreter_each_run_their_own_copy_of_the_base(tmp_path):
    """The plant's copy of the base is changed (as an FMU built from another version of the
    base would be); in one interpreter, without the source tree on its path, the plant runs
    its changed copy and the controller its own, and each model its own model_common."""
    plant, controller = FMU_DIR / "ExoPlant.fmu", FMU_DIR / "FuzzyPDController.fmu"
    if not (plant.exists() and controller.exists()):
        pytest.skip("fmus/ExoPlant.fmu and fmus/FuzzyPDController.fmu are not built: run "
                    "'make fmus'")
    other = tmp_path / "ExoPlant.fmu"
    with zipfile.ZipFile(plant) as zin, zipfile.ZipFile(other, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "resources/exoplant_slave_base.py":
                data += b'\nBASE_MARK = "another version"\n'
            zout.writestr(item, data)
    run = subprocess.run([sys.executable, "-c", TWO_FMUS, str(other), str(controller)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    assert "plant: another version controller: None" in run.stdout, run.stdout


# ------------------------------------------------------------------ the base's contract
class Toy(base.SlaveBase):
    """A slave on the base: one fixed and one tunable parameter, an input, an output."""

    refusals = (KeyError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._add_parameters({"k": dict(default=2.0, unit="1", description="gain", min=0.0),
                              "c": dict(default=1.0, unit="1", description="offset")},
                             tunable={"c"})
        self._add_inputs([("u", "V", "input")])
        self._add_outputs([("y", "V", "output", ("u",))])
        self.raise_in = None
        self.retuned = 0

    def _start(self):
        if self.raise_in == "start":
            raise RuntimeError("a bug")
        if self._v[self._param_vr["k"]] > 10.0:
            raise base.Refused("k is too large")

    def _retune(self):
        if self._v[self._param_vr["c"]] < 0.0:
            raise KeyError("c < 0")
        self.retuned += 1

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < math.inf) and not self._may_step(current_time, step_size):
            return False
        v = self._v
        u = v[self._in_slice.start]
        if not (u == u or self._inputs_finite([("u", "V")], [u], current_time)):
            return False
        v[self._out_slice.start] = v[self._param_vr["k"]] * u + v[self._param_vr["c"]]
        return True


def toy(**params):
    s = Toy(instance_name="toy")
    vr = {v.name: r for r, v in s.vars.items()}
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for name, value in params.items():
        s.set_real([vr[name]], [value])
    s.exit_initialization_mode()
    return s, vr


def errors(s):
    return [m.msg for m in s.log_queue if m.status == Fmi2Status.error]


def test_registration_fills_meta_and_value_references_in_order():
    s, vr = toy()
    assert list(vr) == ["k", "c", "u", "y"] and list(vr.values()) == [0, 1, 2, 3]
    assert s.meta["k"] == dict(unit="1", min=0.0, max=None, depends=None)
    assert s.meta["y"] == dict(unit="V", min=None, max=None, depends=("u",))
    assert s.vars[3].description == "output [V]"
    assert s.get_real([3]) == [0.0] and s.get_real(s._all_outputs) == [0.0]


def test_a_step_a_tunable_parameter_and_a_fixed_one_after_initialization():
    s, vr = toy()
    s.set_real([vr["u"]], [3.0])
    assert s.do_step(0.0, 1e-3) and s.get_real([vr["y"]]) == [7.0]
    s.set_real([vr["c"]], [0.5])
    assert s.do_step(1e-3, 1e-3) and s.retuned == 1 and s.get_real([vr["y"]]) == [6.5]
    s.set_real([vr["k"]], [1.0])               # fixed: not applied, the instance fails
    assert s.get_real([vr["k"]]) == [2.0]
    assert "parameter k has variability 'fixed'" in errors(s)[-1]
    assert s.do_step(2e-3, 1e-3) is False and "stays failed" in errors(s)[-1]


@pytest.mark.parametrize("params, raise_in, message", [
    ({"k": 11.0}, None, "toy: refused when initialization ended: k is too large"),
    ({}, "start", "toy: refused when initialization ended: RuntimeError: a bug"),
])
def test_a_refusal_is_logged_and_fails_every_step_never_raised(params, raise_in, message):
    s = Toy(instance_name="toy")
    s.raise_in = raise_in
    s.setup_experiment(0.0)
    for name, value in params.items():
        s.set_real([0], [value])
    s.exit_initialization_mode()                 # does not raise
    assert errors(s) == [message]
    for k in range(2):
        assert s.do_step(k * 1e-3, 1e-3) is False
    assert "stays failed (refused when initialization ended" in errors(s)[-1]


@pytest.mark.parametrize("setup, step, message", [
    (lambda s, vr: s.set_real([vr["u"]], [float("nan")]), 1e-3,
     "toy: input u = nan V is not finite at t = 0 s; the step was rejected"),
    (lambda s, vr: s.set_real([vr["c"]], [-1.0]), 1e-3,
     "toy: tunable parameter refused at t = 0 s: 'c < 0'"),
    (lambda s, vr: None, 0.0, "toy: communicationStepSize = 0.0 s must be > 0 and finite"),
    (lambda s, vr: None, float("inf"), "toy: communicationStepSize = inf s must be > 0 and finite"),
])
def test_a_failed_step_is_logged_returns_false_and_the_instance_stays_failed(setup, step,
                                                                             message):
    s, vr = toy()
    setup(s, vr)
    assert s.do_step(0.0, step) is False
    assert errors(s) == [message]
    assert s.do_step(0.0, 1e-3) is False and "stays failed" in errors(s)[-1]


def test_state_round_trip():
    s, vr = toy()
    s.set_real([vr["u"]], [1.0])
    s.do_step(0.0, 1e-3)
    state = s._fmu_state_from_bytes(s._fmu_state_to_bytes(s._get_fmu_state()))
    s.set_real([vr["u"]], [5.0])
    s.do_step(1e-3, 1e-3)
    s._set_fmu_state(state)
    assert s.get_real([vr["u"], vr["y"]]) == [1.0, 3.0] and s._failed is None


@pytest.mark.parametrize("folder, name", [("plant_fmu", "ExoPlant"),
                                          ("controller_fmu", "FuzzyPDController"),
                                          ("human_fmu", "HumanMotion"),
                                          ("supervisor_fmu", "SafetySupervisor")])
def test_the_slaves_of_the_hot_loop_keep_fast_attribute_reads_and_one_value_a_variable(
        folder, name):
    """CPython 3.11 keeps the attributes of an instance in a table shared by its class's
    instances while it has at most 29 (then in a dict of its own): every read in doStep
    costs ~35 ns more beyond that, 10 % of the wearer's step. pythonfmu sets 13 and the
    base 12; what a slave of the hot loop adds has to fit in the rest."""
    import importlib
    slave = getattr(importlib.import_module(name), name)(instance_name="x",
                                                         resources=str(ROOT / folder))
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    if slave._in_slice is not None:
        slave.set_real([slave._in_slice.start], [0.0])
    assert slave.do_step(0.0, 1e-3)
    slave.get_real(slave._all_outputs)
    assert len(vars(slave)) <= 29, sorted(vars(slave))
    # the values stay one a variable (a slice assignment of the wrong length would resize them)
    assert len(slave._v) == len(slave.vars)
