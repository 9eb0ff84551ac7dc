"""The exchange of one communication point compiled into records for the loop
(:mod:`cosim.core.exchange`): which gets, sets, manipulators and ``doStep`` calls, in which
order, with which value references and record columns. Pure bookkeeping over the master's
tables and each slave's fast function pointers: nothing is called here.
"""
from __future__ import annotations

import ctypes
from typing import List, Tuple

from .exchange import IntOp, RealOp, StepOp


def compile_exchange(master, slaves, algorithm):
    """The exchange of one communication point as records, in the order of
    ``algorithm``: :class:`~cosim.core.exchange.RealOp` gets and sets (the connections of
    one source sorted into runs of consecutive columns), and the ``doStep`` calls
    (:class:`~cosim.core.exchange.StepOp`); the Integer/Boolean outputs
    (:class:`~cosim.core.exchange.IntOp`) are returned apart.

    The run's manipulators (:mod:`cosim.core.manipulators`) are ops of their own: each
    right after the get of the output it manipulates, and the consumers' sets read their
    columns; an unconnected input the master holds is set before its instance's get
    (Gauss-Seidel) or with the other sets (Jacobi); the parameters that events change are
    read back after the exchange."""
    keep = []                  # ctypes arrays must outlive the loop
    fast = {inst: s.fast_functions() for inst, s in slaves.items()}
    plan, manip = master.plan, master._manip.columns
    skip = master.skip_unchanged

    def vr_array(vrs):
        arr = (ctypes.c_uint * len(vrs))(*vrs)
        keep.append(arr)
        return ctypes.addressof(arr)

    def manipulator(spec):
        col = manip[spec.name]
        return RealOp(col.callback, 0, 0, 0, 0, col, col.function)

    def held_inputs(inst):
        """Unconnected inputs of ``inst`` the master holds: the value, then its set."""
        comp, _, set_, _ = fast[inst]
        for spec in plan.before_get(inst):
            vr = master.system.components[inst].variables[spec.consumer[1]].valueReference
            ops.append(manipulator(spec))
            ops.append(RealOp(set_, comp, vr_array([vr]), 1, spec.column, slaves[inst],
                              "fmi2SetReal", (), skip))

    ops: List[RealOp] = []
    groups = master._groups()
    order = master.order if algorithm == master.experiment.algorithm else \
        master._exchange_order(algorithm)
    jacobi_sets = algorithm == "jacobi"
    pending: List[Tuple[str, List[Tuple[int, int]]]] = []   # the sets not yet made

    def flush():
        """One fmi2SetReal for consecutive sets of one destination (the connections from
        several sources): a run of consecutive columns as it is, any other columns
        gathered (exchange.RealOp.columns)."""
        if not pending:
            return
        dst, pairs = pending[0][0], sorted(p for _, ps in pending for p in ps)
        pending.clear()
        comp, _, set_, _ = fast[dst]
        cols = [col for col, _ in pairs]
        run = cols == list(range(cols[0], cols[0] + len(cols)))
        ops.append(RealOp(set_, comp, vr_array([vr for _, vr in pairs]), len(pairs),
                          cols[0], slaves[dst], "fmi2SetReal", () if run else tuple(cols),
                          skip))

    for node in order:
        if node[0] == "get":
            flush()
            inst = node[1]
            if not jacobi_sets:
                held_inputs(inst)
            vrs = master._out_vrs[inst]
            if not vrs:
                continue
            comp, get, _, _ = fast[inst]
            ops.append(RealOp(get, comp, vr_array(vrs), len(vrs), master._first_col[inst],
                              slaves[inst], "fmi2GetReal"))
            ops.extend(manipulator(spec) for spec in plan.after_get(inst))
        else:
            if jacobi_sets:           # every get is done: now the held inputs too
                for inst in master.instances:
                    held_inputs(inst)
                jacobi_sets = False
            _, dst, src = node
            if pending and pending[0][0] != dst:
                flush()
            dvars = master.system.components[dst].variables
            pending.append((dst, [(plan.reads.get((dst, di), master._col[(src, so)]),
                                   dvars[di].valueReference)
                                  for di, so in groups[(dst, src)]]))
    flush()
    if jacobi_sets:                   # a system without connections
        for inst in master.instances:
            held_inputs(inst)
    for inst, var, col in plan.recorded:      # the parameters events change, in force
        comp, get, _, _ = fast[inst]
        vr = master.system.components[inst].variables[var].valueReference
        ops.append(RealOp(get, comp, vr_array([vr]), 1, col, slaves[inst], "fmi2GetReal"))
    steps = [StepOp(fast[inst][3], fast[inst][0], slaves[inst]) for inst in master.instances]
    # Integer/Boolean outputs (e.g. a bridge's counters): read after the exchange
    others = []
    for inst in master.instances:
        for kind, vrs, cols in master._other_outputs[inst]:
            fn, name = slaves[inst].fast_getter(kind)
            buf = (ctypes.c_int * len(vrs))()
            keep.append(buf)
            others.append(IntOp(fn, fast[inst][0], vr_array(vrs), len(vrs), buf,
                                tuple(cols), slaves[inst], name))
    return ops, steps, others, keep
