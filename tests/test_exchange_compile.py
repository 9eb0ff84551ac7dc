"""The exchange compiled into records (cosim/core/exchange_compile.py), from made-up tables:
no FMU is loaded and nothing is called."""
import ctypes
from types import SimpleNamespace as NS

from cosim.core.exchange import IntOp, RealOp, StepOp
from cosim.core.exchange_compile import compile_exchange
from cosim.core.manipulators import Plan


class _Slave:
    def __init__(self, name, base):
        self.name, self.base = name, base

    def fast_functions(self):          # (component, fmi2GetReal, fmi2SetReal, fmi2DoStep)
        return self.base, self.base + 1, self.base + 2, self.base + 3

    def fast_getter(self, kind):
        return self.base + 4, f"fmi2Get{kind}"


def _master(algorithm):
    """a.y1, a.y2 -> b.u2, b.u1 (crossed: the set's value references follow the columns); b
    has an Integer output in column 4."""
    variables = {"a": {"y1": NS(valueReference=10), "y2": NS(valueReference=11)},
                 "b": {"u1": NS(valueReference=20), "u2": NS(valueReference=21),
                       "z": NS(valueReference=22)}}
    order = ([("get", "a"), ("get", "b"), ("set", "b", "a")] if algorithm == "jacobi" else
             [("get", "a"), ("set", "b", "a"), ("get", "b")])
    return NS(plan=Plan(), _manip=NS(columns={}), skip_unchanged=False,
              _groups=lambda: {("b", "a"): [("u2", "y1"), ("u1", "y2")]},
              order=order, experiment=NS(algorithm=algorithm), instances=["a", "b"],
              system=NS(components={k: NS(variables=v) for k, v in variables.items()}),
              _out_vrs={"a": [10, 11], "b": [22]}, _first_col={"a": 1, "b": 3},
              _col={("a", "y1"): 1, ("a", "y2"): 2, ("b", "z"): 3},
              _other_outputs={"a": [], "b": [("Integer", [30], [4])]})


def test_gauss_seidel_gets_sets_then_gets_and_steps_every_instance():
    slaves = {"a": _Slave("a", 100), "b": _Slave("b", 200)}
    ops, steps, others, keep = compile_exchange(_master("gauss-seidel"), slaves, "gauss-seidel")
    assert [(o.function, o.slave.name, o.n, o.column, o.columns) for o in ops] == [
        ("fmi2GetReal", "a", 2, 1, ()),
        ("fmi2SetReal", "b", 2, 1, ()),         # columns 1, 2 in a run: to u2, u1
        ("fmi2GetReal", "b", 1, 3, ())]
    assert all(isinstance(o, RealOp) for o in ops)
    vrs = (ctypes.c_uint * 2).from_address(ops[1].vr)
    assert list(vrs) == [21, 20]
    assert [(s.fn, s.component, s.slave.name) for s in steps] == [(103, 100, "a"),
                                                                  (203, 200, "b")]
    assert all(isinstance(s, StepOp) for s in steps)
    assert len(others) == 1 and isinstance(others[0], IntOp)
    assert (others[0].fn, others[0].columns, others[0].function) == (204, (4,), "fmi2GetInteger")
    assert len(keep) == len(ops) + 2          # one vr array per op, the Integer vr and buffer


def test_another_algorithm_than_the_runs_takes_its_own_order():
    master = _master("gauss-seidel")
    master._exchange_order = lambda algorithm: _master(algorithm).order
    ops, _, _, _ = compile_exchange(master, {"a": _Slave("a", 100), "b": _Slave("b", 200)},
                                    "jacobi")
    assert [(o.function, o.slave.name) for o in ops] == [
        ("fmi2GetReal", "a"), ("fmi2GetReal", "b"), ("fmi2SetReal", "b")]
