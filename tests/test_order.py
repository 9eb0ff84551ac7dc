"""The order of the exchange (cosim/core/order.py), tier 1: a pure graph algorithm over the
instances, connections and direct feedthrough, with no FMU."""
import pytest

from cosim.core import order
from cosim.core.errors import SystemStructureError
from cosim.core.ssp import Connection


def conns(*text):
    """``"a.y -> b.u"`` -> Connection."""
    out = []
    for t in text:
        src, dst = (x.strip() for x in t.split("->"))
        out.append(Connection(*src.split(".", 1), *dst.split(".", 1)))
    return out


def gs(instances, connections, feedthrough=None):
    return order.describe(order.exchange_order(instances, connections, feedthrough or {},
                                               "gauss-seidel"), instances)


def test_groups_collects_the_connections_per_destination_and_source():
    c = conns("a.y -> b.u1", "c.y -> b.u2", "a.z -> b.u3")
    assert order.groups(c) == {("b", "a"): [("u1", "y"), ("u3", "z")], ("b", "c"): [("u2", "y")]}


def test_without_feedthrough_every_output_is_read_first():
    """No output depends directly on an input: every get, then the sets, in system order."""
    assert gs(["a", "b"], conns("a.y -> b.u")) == "get a -> get b -> set b <- a -> doStep a, b"


def test_a_feedthrough_reads_the_output_after_its_input_is_set():
    assert gs(["a", "b"], conns("a.y -> b.u"), {"b": {"y": ["u"]}}) == \
        "get a -> set b <- a -> get b -> doStep a, b"


def test_a_chain_of_feedthroughs_is_followed_in_its_order_not_the_systems():
    """c -> b -> a, every one passing its input through: the data's order, not the list's."""
    ft = {x: {"y": ["u"]} for x in "abc"}
    assert gs(["a", "b", "c"], conns("c.y -> b.u", "b.y -> a.u"), ft) == \
        "get c -> set b <- c -> get b -> set a <- b -> get a -> doStep a, b, c"


def test_only_the_inputs_an_output_depends_on_delay_its_get():
    """b's output depends on u1 (from a) only; its u2 comes from c, which passes b's output
    through. Waiting for every input of b would be a loop; waiting for u1 is an order."""
    ft = {"b": {"y": ["u1"]}, "c": {"y": ["u"]}}
    assert gs(["a", "b", "c"], conns("a.y -> b.u1", "c.y -> b.u2", "b.y -> c.u"), ft) == \
        "get a -> set b <- a -> get b -> set c <- b -> get c -> set b <- c -> doStep a, b, c"


def test_a_cycle_broken_by_a_state_runs_gauss_seidel():
    """a -> b -> a where only b passes its input through: a's output (a state) is read first."""
    ft = {"b": {"y": ["u"]}}
    assert gs(["a", "b"], conns("a.y -> b.u", "b.y -> a.u"), ft) == \
        "get a -> set b <- a -> get b -> set a <- b -> doStep a, b"


def test_an_algebraic_loop_is_refused_for_gauss_seidel_and_runs_jacobi():
    c = conns("a.y -> b.u", "b.y -> a.u")
    ft = {"a": {"y": ["u"]}, "b": {"y": ["u"]}}
    with pytest.raises(SystemStructureError,
                       match=r"algebraic loop through direct feedthrough \(.*\): the "
                             r"Gauss-Seidel order needs an acyclic direct-feedthrough graph; "
                             r"run with --algorithm jacobi"):
        order.exchange_order(["a", "b"], c, ft, "gauss-seidel")
    assert order.exchange_order(["a", "b"], c, ft, "jacobi") == [
        ("get", "a"), ("get", "b"), ("set", "a", "b"), ("set", "b", "a")]
    assert order.init_algorithm(["a", "b"], c, ft) == "jacobi"
    assert order.init_order(["a", "b"], c, ft) == ["a", "b"]


def test_a_feedthrough_on_itself_is_an_algebraic_loop():
    with pytest.raises(SystemStructureError, match=r"algebraic loop"):
        order.exchange_order(["a"], conns("a.y -> a.u"), {"a": {"y": ["u"]}}, "gauss-seidel")


def test_jacobi_reads_every_output_then_sets_by_destination_and_source_in_system_order():
    c = conns("c.y -> a.u", "b.y -> a.v", "a.y -> c.u", "a.y -> b.u")
    assert order.describe(order.exchange_order(["a", "b", "c"], c, {}, "jacobi"),
                          ["a", "b", "c"]) == (
        "get a -> get b -> get c -> set a <- b -> set a <- c -> set b <- a -> set c <- a -> "
        "doStep a, b, c")


def test_instances_without_connections_are_read_and_stepped():
    assert gs(["a", "b"], []) == "get a -> get b -> doStep a, b"
    assert order.init_order(["a", "b"], [], {}) == ["a", "b"]


def test_initialization_leaves_in_the_order_of_the_gets():
    ft = {x: {"y": ["u"]} for x in "ab"}
    c = conns("b.y -> a.u")
    assert order.init_algorithm(["a", "b"], c, ft) == "gauss-seidel"
    assert order.init_order(["a", "b"], c, ft) == ["b", "a"]


def test_the_exoskeleton_systems_order_needs_no_fmu():
    """The order tests/test_cosim_master.py reads from the built FMUs (with the controller
    stand-in, whose U passes THM through), from the connections and feedthrough alone."""
    from cosim.exo.system import COMPONENTS, CONNECTIONS
    ft = {"plant": {"shoulder.THM": ["shoulder.qH", "elbow.qH"], "shoulder.qM": []},
          "controller": {"shoulder.U": ["shoulder.THM"]}}
    assert gs(list(COMPONENTS), list(CONNECTIONS), ft) == (
        "get human -> get supervisor -> set plant <- human -> get plant -> set plant <- "
        "supervisor -> set controller <- plant -> get controller -> set plant <- controller -> "
        "set supervisor <- plant -> set supervisor <- controller -> doStep human, plant, "
        "controller, supervisor")
