"""The order of the exchange at one communication point: a pure graph algorithm over the
instances, the connections and each FMU's direct feedthrough (``ModelStructure``: an output
depends directly on an input when its ``dependencies`` list it). Needs no FMU instance.

Nodes are ``("get", X)`` (read the outputs of X) and ``("set", X, Y)`` (set the inputs of X
from the outputs of Y; one node per connected pair of instances).

* ``gauss-seidel``: a topological order in which ``set X <- Y`` waits for ``get Y``, and
  ``get X`` waits for every ``set X <- Y`` that drives an input some output of X depends on
  directly; among the nodes ready, outputs first as soon as they can be read, then in system
  order. Every value at ``t_k`` is then consistent. A cycle through direct feedthrough (an
  algebraic loop) has no such order: refused (:class:`SystemStructureError`), run it with
  ``jacobi``.
* ``jacobi``: every get (system order), then every set (by destination, then source, in
  system order): each direct-feedthrough edge adds a delay of one communication step.
"""
from __future__ import annotations

from typing import Dict, Iterable, List, Mapping, Sequence, Tuple

from .errors import SystemStructureError

__all__ = ["GS_ERRORS", "groups", "exchange_order", "init_algorithm", "init_order", "describe"]

GS_ERRORS = "the Gauss-Seidel order needs an acyclic direct-feedthrough graph"

#: instance -> {output: the inputs it depends on directly}
Feedthrough = Mapping[str, Mapping[str, Iterable[str]]]


def groups(connections) -> Dict[Tuple[str, str], List[Tuple[str, str]]]:
    """``{(dst, src): [(dst_input, src_output), ...]}`` from the connections, in their order."""
    out: Dict[Tuple[str, str], List[Tuple[str, str]]] = {}
    for c in connections:
        out.setdefault((c.end_element, c.start_element), []).append(
            (c.end_connector, c.start_connector))
    return out


def exchange_order(instances: Sequence[str], connections, feedthrough: Feedthrough,
                   algorithm: str) -> List[tuple]:
    """Nodes ``("get", X)`` and ``("set", X, Y)`` in the order of the exchange."""
    instances = list(instances)
    grouped = groups(connections)
    gets = [("get", x) for x in instances]
    sets = [("set", dst, src) for (dst, src) in sorted(
        grouped, key=lambda g: (instances.index(g[0]), instances.index(g[1])))]
    if algorithm == "jacobi":
        return gets + sets
    deps: Dict[tuple, set] = {n: set() for n in gets + sets}
    for (dst, src), pairs in grouped.items():
        deps[("set", dst, src)].add(("get", src))
        feed = set()
        for names in feedthrough.get(dst, {}).values():
            feed.update(names)
        if any(d in feed for d, _ in pairs):
            deps[("get", dst)].add(("set", dst, src))
    rank = {n: k for k, n in enumerate(gets + sets)}
    order, done = [], set()
    while len(order) < len(deps):
        ready = [n for n in deps if n not in done and deps[n] <= done]
        if not ready:
            loop = [n for n in deps if n not in done]
            raise SystemStructureError(
                f"algebraic loop through direct feedthrough ({', '.join(map(str, loop))}): "
                f"{GS_ERRORS}; run with --algorithm jacobi")
        # outputs first as soon as they can be read, then in system order
        n = min(ready, key=lambda x: (x[0] != "get", rank[x]))
        order.append(n)
        done.add(n)
    return order


def init_algorithm(instances, connections, feedthrough: Feedthrough) -> str:
    """Gauss-Seidel settles the inputs in initialization; with an algebraic loop (a
    Jacobi-only system) the Jacobi order is used there too."""
    try:
        exchange_order(instances, connections, feedthrough, "gauss-seidel")
        return "gauss-seidel"
    except SystemStructureError:
        return "jacobi"


def init_order(instances, connections, feedthrough: Feedthrough) -> List[str]:
    """The instances in the order they leave initialization: that of their gets in the
    initialization's exchange, then any instance without one."""
    seen: List[str] = []
    algorithm = init_algorithm(instances, connections, feedthrough)
    for node in exchange_order(instances, connections, feedthrough, algorithm):
        if node[0] == "get" and node[1] not in seen:
            seen.append(node[1])
    return seen + [i for i in instances if i not in seen]


def describe(order: Sequence[tuple], instances: Sequence[str]) -> str:
    """``get A -> set B <- A -> ... -> doStep A, B``."""
    parts = [f"get {n[1]}" if n[0] == "get" else f"set {n[1]} <- {n[2]}" for n in order]
    return " -> ".join(parts + [f"doStep {', '.join(instances)}"])
