"""Tier 1: the supervisor's compiled core (supervisor_fmu/safetysupervisor_core.c) against its
Python twin (``PythonSupervisor``, the reference): the same outputs, decisions and state,
sample for sample, on streams that trip every check, reset, change parameters, and sit on the
force limit to the last bit."""
import json
import math
import random

import pytest

from test_supervisor_model import Signals

from cosim import testing
from supervisor_fmu import safetysupervisor_model as sm

P = sm.SupervisorParameters()
NAMES = [n for n, *_ in sm.INPUTS]

needs_core = testing.needs_core(sm.load_core() is not None, sm.CORE_LIBRARY)


def same_state(a, b):
    """The two ``to_json`` equal, NaN equal to NaN (both keep NaN as ``math.nan``)."""
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())


def outputs(o):
    return (o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint)


def both(p=P):
    core, twin = sm.Supervisor(p, use_core=True), sm.Supervisor(p, use_core=False)
    assert isinstance(core, sm.CoreSupervisor) and isinstance(twin, sm.PythonSupervisor)
    return core, twin


def agree(core, twin, t, x):
    oc, ot = core.sample(t, list(x)), twin.sample(t, list(x))
    assert outputs(oc) == outputs(ot), (t, x)
    assert type(oc.reason) is int and type(oc.reason_joint) is int
    same_state(core, twin)
    return ot


class Faults:
    """Samples of a :class:`Signals` stream with, now and then, a fault on one signal: a
    single bad value (NaN, inf, out of range, a bias) or an episode of a few samples with the
    signal held (frozen sensor, hung command) or a command at or near +-U_max."""

    def __init__(self, rng, sig, p):
        self.rng, self.sig, self.p = rng, sig, p
        self.episode, self.left = {}, 0

    def sample(self):
        rng, sig, p = self.rng, self.sig, self.p
        if self.left:
            self.left -= 1
            return sig.sample(**self.episode)
        if rng.random() > 0.15:
            return sig.sample()
        name = rng.choice(NAMES)
        kind = rng.choice(["nan", "inf", "big", "zero", "bias", "hold", "hung", "sat",
                           "oppose"])
        if kind == "oppose":          # -U_max against a shoulder T_HM that keeps growing (S11)
            self.left = rng.randrange(2, 12)
            grow = {"n": 0}

            def thm(v):
                grow["n"] += 1
                return v + 0.3 * grow["n"]
            self.episode = {"U": lambda k: [-p.U_max, sig.command(k)[1]], "shoulder.THM": thm}
            return sig.sample(**self.episode)
        if kind in ("hold", "hung", "sat"):
            self.left = rng.randrange(2, 12)
            value = rng.uniform(-1.0, 1.0)
            limit = rng.choice([p.U_max, -p.U_max, p.U_max * (1 - 1e-10)])
            self.episode = {"hold": {name: value}, "hung": {"U": [value, -value]},
                            "sat": {"U": lambda k: [limit, sig.command(k)[1]]}}[kind]
            return sig.sample(**self.episode)
        if kind == "bias":
            return sig.sample(**{name: lambda v: v + rng.uniform(-3.0, 3.0)})
        value = {"nan": math.nan, "inf": -math.inf, "big": rng.uniform(-1e3, 1e3),
                 "zero": 0.0}[kind]
        return sig.sample(**{name: value})


@needs_core
@pytest.mark.parametrize("seed", range(6))
def test_core_and_twin_agree_sample_for_sample_on_faulty_streams(seed):
    rng = random.Random(seed)
    p = sm.SupervisorParameters(enforce=seed % 2 == 0, frozen_samples=3 + seed % 3,
                                opp_samples=2 + seed % 3,
                                **({"RA": 1.3, "LA": 1.1e-3, "Ke": 5.7} if seed > 2 else {}))
    core, twin = both(p)
    stream = Faults(rng, Signals(p), p)
    codes = set()
    reset = 0
    for k in range(3000):
        t, x = stream.sample()
        t += rng.choice([0.0, 0.0, 4e-10, -4e-10, 3e-9])   # about TIME_EPS: either side
        out = agree(core, twin, t, x)
        codes.add(out.reason)
        if out.tripped and rng.random() < 0.05:        # a reset request now and then
            reset += 1
            q = sm.SupervisorParameters(**{**vars(p), "reset": reset})
            core.set_parameters(q)
            twin.set_parameters(q)
    assert len(codes - {0}) >= 7, f"the stream must trip most checks: {codes}"
    assert sm.OPPOSES in codes or seed % 2, "the (S11) episodes trip it"


@needs_core
def test_core_and_twin_agree_when_the_timing_and_the_parameters_change():
    """Intervals that vary and repeat (dt = 0), a dead drive and a monitoring supervisor, so
    that the motor check keeps counting while tripped."""
    p = sm.SupervisorParameters(enforce=False, RA=1.3, LA=1.1e-3, Ke=5.7)
    core, twin = both(p)
    sig = Signals(p)
    t = 0.0
    motor = 0
    for k in range(400):
        dead = {"U": lambda k: [20.0 + 0.01 * k, -20.0], "applied": [0.0, 0.0]}
        _, x = sig.sample(**(dead if 100 <= k < 160 else {}))
        t += (1e-3, 2e-3, 0.5e-3, 0.0)[k % 4]           # the interval varies, and repeats
        agree(core, twin, t, x)
        motor += max(twin.motor)
        if k == 200:
            q = sm.SupervisorParameters(enforce=False, LA=2e-3, iA_tol=0.5, THM_tol=0.1,
                                        plausibility_samples=1)
            core.set_parameters(q)
            twin.set_parameters(q)
    assert motor > 5, "the motor check must count"


@needs_core
def test_the_force_limit_is_decided_as_math_hypot_decides_it():
    """At |F_HM| = F_max to the last bit the core leaves the comparison to math.hypot."""
    p = sm.SupervisorParameters(frozen_samples=0, age_max=1e3)
    rng = random.Random(3)
    tripped = 0
    for k in range(400):
        a = rng.uniform(0.0, 2.0 * math.pi)
        fx, fy = p.F_max * math.cos(a), p.F_max * math.sin(a)
        fx = [math.nextafter(fx, -math.inf), fx, math.nextafter(fx, math.inf)][k % 3]
        core, twin = both(p)
        x = [0.0] * len(NAMES)
        x[sm.FX], x[sm.FY] = fx, fy
        for tx in ((0.0, [0.0] * len(NAMES)), (1e-3, x)):
            out = agree(core, twin, *tx)
        tripped += out.reason == sm.FORCE
    assert 0 < tripped < 400, "the points must fall on both sides of the limit"


@needs_core
def test_the_state_moves_between_core_and_twin():
    core, twin = both()
    sig = Signals()
    for _ in range(30):
        agree(core, twin, *sig.sample())
    a = sm.CoreSupervisor.from_json(P, json.loads(json.dumps(twin.to_json())), sm.load_core())
    b = sm.PythonSupervisor.from_json(P, json.loads(json.dumps(core.to_json())))
    for k in range(60):
        t, x = sig.sample(**({"elbow.qM": 9.0} if k == 40 else {}))
        agree(a, b, t, x)
    assert a.out.reason == sm.RANGE


@needs_core
def test_a_sum_that_overflows_is_left_to_the_twin():
    """Every input finite, their sum not: the core leaves the sample to the twin, which judges
    each value (a force of 1e308 N trips on the force limit); both end in the same state."""
    core, twin = both()
    x = [0.0] * len(NAMES)
    x[sm.FX] = x[sm.FY] = 1e308
    outs = [s.sample(0.0, list(x)) for s in (core, twin)]
    assert outs[0] == outs[1] and outs[0].reason == sm.FORCE and outs[0].sto == 1.0


def test_without_the_core_the_twin_runs(tmp_path):
    assert sm.load_core(str(tmp_path)) is None
    assert isinstance(sm.Supervisor(P, folder=str(tmp_path)), sm.PythonSupervisor)
    with pytest.raises(RuntimeError, match="make fmus"):
        sm.Supervisor(P, use_core=True, folder=str(tmp_path))
