"""Tier 1: the controller's compiled core (controller_fmu/fuzzypd_core.c) against its Python
twin (``fuzzypd_model.Law``, the reference): the same outputs, evaluation and state to the
bit, step for step, on random streams of T_HM and T_L that saturate the fuzzy inputs and the
drive, sit on the universes' edges and the membership functions' kinks, carry non-finite and
overflowing inputs, and change the parameters on the way; for both joints, fuzzy on and off,
the shipped design and random gains, scalings, universes and resolutions."""
import json
import math
import random
import struct

import pytest

from controller_fmu import fuzzypd_core as core
from controller_fmu import fuzzypd_model as m
from controller_fmu import fuzzypd_rules as rules
from cosim import testing

needs_core = testing.needs_core(core.load_core() is not None, core.CORE_LIBRARY)
H = 1e-3


def bits(x):
    """A float to the bit (``-0.0`` is not ``0.0``); every NaN alike."""
    return "nan" if x != x else struct.pack("<d", x).hex()


def same(a, b, what):
    assert [bits(float(x)) for x in a] == [bits(float(x)) for x in b], what


def same_state(core_, twin, what):
    assert (json.dumps(core_.state.to_json()).replace("NaN", "nan")
            == json.dumps(twin.state.to_json()).replace("NaN", "nan")), what
    same([*core_.state.z, *core_.state.THM_prev, *core_.state.dTHM_prev, core_.state.h_prev],
         [*twin.state.z, *twin.state.THM_prev, *twin.state.dTHM_prev, twin.state.h_prev], what)
    assert type(core_.state.steps) is int and type(core_.saturation_count[0]) is int


def same_evaluation(core_, twin, what):
    a, b = core_.evaluation(), twin.evaluation()
    assert (a is None) == (b is None), what
    if a is not None:
        for field in m.Evaluation._fields:
            same(getattr(a, field), getattr(b, field), (what, field))


def both(law, state=None):
    c, t = core.stepper(law, state, use_core=True), core.stepper(law, state, use_core=False)
    assert isinstance(c, core.CoreStepper) and isinstance(t, core.TwinStepper)
    return c, t


def agree(c, t, row, h, what):
    """One step of both; the same outputs, or the same exception with the same message."""
    got = []
    for s in (c, t):
        try:
            got.append(("ok", s.step(*row, h)))
        except Exception as err:            # noqa: BLE001 (compared below, type and text)
            got.append((type(err), str(err)))
    if got[0][0] == "ok" and got[1][0] == "ok":
        same(got[0][1], got[1][1], what)
    else:
        assert got[0] == got[1], what
    assert c.overflowed() == t.overflowed(), what
    same_state(c, t, what)
    same_evaluation(c, t, what)
    return got[1][0]


def random_specs(rng):
    """Universes within their admissible range (lo < hi), either sign, any width."""
    def universe(scale):
        lo = rng.uniform(-2.0, 1.0) * scale
        return lo, lo + rng.uniform(0.05, 3.0) * scale
    return tuple(rules.FuzzySpec(j, T_e=universe(5.0), dT_e=universe(3.0), dKp=universe(10.0),
                                 dKd=universe(0.5)) for j in m.JOINTS)


def random_parameters(rng, fuzzy):
    """Gains and scalings within their admissible ranges (>= 0; U_max > 0; T_f >= 0), now and
    then exactly 0 or 1 (a scaling of 1 maps the inputs onto the universe's lattice)."""
    def value(lo, hi):
        return rng.choice([0.0, 1.0, 0.5, rng.uniform(lo, hi), rng.uniform(lo, hi)])
    values = {"fuzzy": fuzzy, "U_max": rng.choice([48.0, rng.uniform(0.5, 60.0)]),
              "T_f": rng.choice([0.0, 0.0, rng.uniform(0.0, 0.01)])}
    for j in m.JOINTS:
        values.update({f"{j}.Kp_star": value(0.0, 20.0), f"{j}.Kd_star": value(0.0, 0.5),
                       f"{j}.Kp2": value(0.0, 2.0), f"{j}.Ki2": value(0.0, 200.0),
                       f"{j}.Te_scale": value(0.0, 2.0), f"{j}.dTe_scale": value(0.0, 0.05),
                       f"{j}.dKp_scale": value(0.0, 1.0), f"{j}.dKd_scale": value(0.0, 1.0)})
    return m.ControllerParameters.from_flat(values)


def lattice(lo, hi, rng):
    """A point of the universe where the membership functions kink: an end, a peak, a
    midpoint or a quarter between them, or the float next to one, or just outside."""
    x = lo + rng.randrange(17) * (hi - lo) / 16.0
    return rng.choice([x, x, math.nextafter(x, -math.inf), math.nextafter(x, math.inf),
                       lo - rng.uniform(0.0, 1.0), hi + rng.uniform(0.0, 1.0)])


class Stream:
    """T_HM and T_L per step: smooth signals with noise, bursts far outside the universes,
    T_HM placed on the lattice of the fuzzy input T_e = -Te_scale T_HM, jumps that put
    dT_e/dt on its own lattice, non-finite and overflowing values, odd step sizes."""

    def __init__(self, rng, law):
        self.rng, self.law, self.k = rng, law, 0
        self.prev = (0.0, 0.0)

    def thm(self, j):
        rng, law = self.rng, self.law
        g, spec = law.gains[j], law.specs[j]
        kind = rng.random()
        if kind < 0.15 and g.Te_scale > 0.0:                 # T_e on its lattice
            return -lattice(*spec.T_e, rng) / g.Te_scale
        if kind < 0.3 and g.dTe_scale > 0.0:                 # dT_e/dt on its lattice
            return self.prev[j] - lattice(*spec.dT_e, rng) / g.dTe_scale * H
        if kind < 0.4:                                       # far outside: saturation
            return rng.choice([-1.0, 1.0]) * rng.uniform(10.0, 1e4)
        if kind < 0.45:
            return rng.choice([0.0, -0.0, self.prev[j]])
        return (3.0, 1.5)[j] * math.sin(0.007 * self.k + j) + rng.gauss(0.0, 0.3)

    def row(self):
        rng = self.rng
        self.k += 1
        THM = (self.thm(0), self.thm(1))
        TL = tuple(rng.choice([rng.gauss(0.0, 5.0), rng.gauss(0.0, 5.0),
                               rng.uniform(-1e3, 1e3), 0.0]) for _ in range(2))
        row = [*THM, *TL]
        if rng.random() < 0.01:                              # a non-finite input
            row[rng.randrange(4)] = rng.choice([math.nan, math.inf, -math.inf])
        elif rng.random() < 0.003:                           # finite, overflowing the law
            row[rng.randrange(2)] = rng.choice([1e306, -1e306, 1.7e308])
        h = H if rng.random() < 0.97 else rng.choice([2e-3, 5e-4, 2.0 ** -10, 0.0, -H,
                                                     math.nan, math.inf])
        self.prev = (row[0], row[1]) if all(map(math.isfinite, row)) else self.prev
        return row, h


def run_stream(law, seed, n, retune=None):
    rng = random.Random(seed)
    c, t = both(law)
    stream = Stream(rng, law)
    seen = set()
    for k in range(n):
        row, h = stream.row()
        result = agree(c, t, row, h, (seed, k, row, h))
        seen.add(result if isinstance(result, str) else result.__name__)
        if retune is not None and k % 500 == 499:            # a retune mid-run
            law = retune(rng)
            c.retune(law)
            t.retune(law)
            stream.law = law
        if not all(map(math.isfinite, t.state.dTHM_prev)) and rng.random() < 0.5:
            c.state = t.state = m.initial_state()     # after an overflow, now and then anew
    return seen, c


@needs_core
@pytest.mark.parametrize("fuzzy", [True, False])
def test_core_and_twin_agree_on_the_shipped_design(fuzzy):
    law = m.make_law(m.ControllerParameters.from_flat({"fuzzy": fuzzy}))
    seen, c = run_stream(law, 1 if fuzzy else 2, 6000)
    assert {"ok", "NonFiniteInputError", "ValueError"} <= seen, seen
    if fuzzy:
        assert min(c.saturation_count) > 0, "the stream must saturate the fuzzy inputs"


@needs_core
@pytest.mark.parametrize("seed", range(8))
def test_core_and_twin_agree_on_random_designs_universes_and_retunes(seed):
    rng = random.Random(100 + seed)
    points = (201, 41, 9, 81)[seed % 4]

    def design(rng):
        return m.Law(random_parameters(rng, fuzzy=seed % 4 != 3), random_specs(rng), points)

    seen, _ = run_stream(design(rng), seed, 3000, retune=design)
    assert "ok" in seen and "NonFiniteInputError" in seen, seen


@needs_core
def test_core_and_twin_agree_on_the_exact_lattice_of_both_fuzzy_inputs():
    """Scalings of 1 and a step of 2**-10 s: T_e and dT_e/dt land exactly on every end, peak,
    midpoint and quarter of their universes (and next to them), where the sets kink and the
    centroid's corrections (Eqs. F8-F9) switch."""
    h = 2.0 ** -10
    flat = {"fuzzy": True}
    for j in m.JOINTS:
        flat.update({f"{j}.Te_scale": 1.0, f"{j}.dTe_scale": 1.0, f"{j}.dKp_scale": 1.0,
                     f"{j}.dKd_scale": 1.0})
    law = m.make_law(m.ControllerParameters.from_flat(flat))
    c, t = both(law)
    rng = random.Random(5)
    hit = 0
    for k in range(4000):
        prev = t.state.THM_prev
        row = [0.0, 0.0, rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0)]
        for j in (0, 1):
            spec = law.specs[j]
            if k % 2:        # T_e on the lattice, dT_e/dt whatever follows
                row[j] = -lattice(*spec.T_e, rng)
            else:            # dT_e/dt on the lattice: D = (THM - THM_prev) / h exactly
                row[j] = prev[j] - lattice(*spec.dT_e, rng) * h
        agree(c, t, row, h, (k, row))
        ev = t.evaluation()
        hit += any(-ev.dTHM[j] in [spec.dT_e[0] + i * (spec.dT_e[1] - spec.dT_e[0]) / 16.0
                                   for i in range(17)] for j, spec in enumerate(law.specs))
    assert hit > 1000, "dT_e/dt must land on its lattice"


@needs_core
def test_non_finite_inputs_and_step_sizes_are_refused_the_same_way():
    law = m.make_law(m.ControllerParameters())
    for k, name in enumerate(("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")):
        for bad in (math.nan, math.inf, -math.inf):
            c, t = both(law)
            agree(c, t, [0.5, -0.2, 1.0, 2.0], H, "first")
            row = [0.5, -0.2, 1.0, 2.0]
            row[k] = bad
            with pytest.raises(m.NonFiniteInputError, match=f"input {name} = "):
                c.step(*row, H)
            assert agree(c, t, row, H, (name, bad)) is m.NonFiniteInputError
    for h in (0.0, -H, math.nan, math.inf):
        c, t = both(law)
        with pytest.raises(ValueError, match="communicationStepSize"):
            c.step(0.5, -0.2, 1.0, 2.0, h)
        assert agree(c, t, [0.5, -0.2, 1.0, 2.0], h, h) is ValueError
        assert c.state == m.initial_state()


@needs_core
def test_an_overflowing_input_is_committed_as_the_twin_commits_it():
    """D = 1e306 / h overflows: both commit it (the law's semantics; the slave refuses the
    step), and the NaN it makes next reaches the inference, which raises in both."""
    c, t = both(m.make_law(m.ControllerParameters()))
    agree(c, t, [0.0, 0.0, 0.0, 0.0], H, 0)
    assert not c.overflowed()
    assert agree(c, t, [1e306, 0.0, 0.0, 0.0], H, 1) == "ok"
    assert math.isinf(c.state.dTHM_prev[0]) and c.overflowed()
    with pytest.raises(ValueError, match="cannot convert float NaN to integer"):
        c.step(1e306, 0.0, 0.0, 0.0, H)
    assert agree(c, t, [1e306, 0.0, 0.0, 0.0], H, 2) is ValueError


@needs_core
def test_the_state_round_trips_and_a_retune_keeps_it():
    law = m.make_law(m.ControllerParameters())
    c, t = both(law)
    rng = random.Random(9)
    for k in range(300):
        agree(c, t, [rng.gauss(0, 3), rng.gauss(0, 1), rng.gauss(0, 5), rng.gauss(0, 5)], H, k)
    state = m.ControllerState.from_json(json.loads(json.dumps(c.state.to_json())))
    c2, t2 = both(law, state)
    same_state(c2, t, "restored")
    other = m.make_law(m.ControllerParameters.from_flat({"shoulder.Kp_star": 7.0}))
    for s in (c2, t2, c, t):
        s.retune(other)
    for k in range(100):
        row = [rng.gauss(0, 3), rng.gauss(0, 1), rng.gauss(0, 5), rng.gauss(0, 5)]
        agree(c2, t2, row, H, k)
        agree(c, t, row, H, k)
    same_state(c2, c, "the restored stepper went the same way")


def test_the_core_takes_every_number_from_the_law():
    """The array holds the law's gains, scalings, universes, resolution and Table 1, so that
    a changed design (tuned_gains.toml) needs no rebuild."""
    specs = random_specs(random.Random(3))
    law = m.Law(m.ControllerParameters.from_flat({"U_max": 12.5, "T_f": 0.002,
                                                  "elbow.dKd_scale": 0.25}), specs, 41)
    par = core.core_parameters(law)
    assert par[core.P_FUZZY:core.P_T_F + 1] == [1.0, 12.5, 0.002]
    assert par[core.P_KP_RULES:core.P_KD_RULES] == [float(v) for r in rules.DELTA_KP_RULES
                                                    for v in r]
    assert par[core.P_KD_RULES:core.P_JOINT] == [float(v) for r in rules.DELTA_KD_RULES
                                                 for v in r]
    elbow = par[core.P_JOINT + core.N_JOINT:core.N_PAR]
    assert elbow[7] == 0.25 and elbow[8:16] == [*specs[1].T_e, *specs[1].dT_e,
                                               *specs[1].dKp, *specs[1].dKd]
    assert elbow[16] == 41.0


def test_without_the_core_the_twin_steps(tmp_path):
    """Where the library is not built (no C compiler), the stepper is the twin; asking for
    the core there is refused with the fix."""
    law = m.make_law(m.ControllerParameters())
    assert isinstance(core.stepper(law, folder=str(tmp_path)), core.TwinStepper)
    with pytest.raises(RuntimeError, match=r"libfuzzypd_core.so not found .* run 'make fmus'"):
        core.stepper(law, use_core=True, folder=str(tmp_path))


@needs_core
@pytest.mark.parametrize("fuzzy", [True, False])
def test_the_monolithic_loop_gives_the_same_bits_with_the_core_and_with_the_twin(
        fuzzy, monkeypatch):
    """The tuning's loop (monolithic.FuzzyPDLaw) steps the core where it is built: the same
    run to the bit as with the twin, at 10 kg (the fuzzy inputs saturate there)."""
    import numpy as np
    from cosim.exo import monolithic
    from cosim.studies import tuning
    p = m.ControllerParameters.from_flat({"fuzzy": fuzzy})
    runs = []
    for use in (True, False):
        if not use:
            monkeypatch.setattr(core, "load_core", lambda folder=None: None)
        assert isinstance(monolithic.FuzzyPDLaw(p).stepper, core.CoreStepper) == use
        r = tuning.simulate(p, 10.0, 1.0 / 3.0, stop=1.0)
        runs.append((np.concatenate([r.qM, r.U, r.Kp, r.Kd, r.THM, r.TL]).tobytes(),
                     r.state.to_json()))
    assert runs[0] == runs[1]
