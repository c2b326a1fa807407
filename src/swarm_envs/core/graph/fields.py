"""Fields on graph nodes: arrays, callables on node positions, box fields."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.fields import ScalarField, as_field, real_values
from swarm_envs.core.graph.structure import Graph


# ======================================================================= fields
def node_values(graph: Graph, field: Any, **kwargs: Any) -> NDArray[np.float64]:
    """The field f on the nodes of ``graph``, checked to be finite and > 0.

    Args:
        graph: The graph.
        field: An array of node values (n,) (or of the grid's shape for a cell-grid
            graph); a callable on node positions (n, d) -> (n,); a
            :class:`ScalarField` evaluated at the node positions; or a box-field
            preset name (:func:`~swarm_envs.core.as_field`) evaluated on the graph's
            box at the node positions.
        **kwargs: Options of the preset.

    Returns:
        f, shape (n,), float64.

    Raises:
        ValueError: On a size mismatch, NaN/inf, a non-positive value (the message
            names the minimum and its node), or a spec that needs node positions /
            a box the graph lacks; ``ArgumentTypeError`` (also a ``TypeError``) on
            complex or non-numeric values.
    """
    n = graph.n_nodes
    if isinstance(field, str):
        if graph.box is None:
            raise ValueError(
                f"field preset {field!r} needs a graph embedded in a box (a grid, "
                "lattice or geometric graph); pass node values instead"
            )
        sf = as_field(field, domain=graph.box, **kwargs)
        # A graph with a box always has positions (Graph checks it).
        vals = sf.value(_need_positions(graph, f"field preset {field!r}"))
    elif isinstance(field, ScalarField):
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to a ScalarField")
        pos = _need_positions(graph, "a ScalarField")
        if field.dim != pos.shape[1] or not field.domain.contains(pos).all():
            raise ValueError(
                f"the node positions ({pos.shape[1]}-D) do not lie in the field's "
                f"domain {field.domain}"
            )
        vals = field.value(pos)
    elif callable(field):
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to a callable")
        pos = _need_positions(graph, "a callable field")
        vals = real_values(field(pos), "the field callable")
        if vals.shape != (n,):
            raise ValueError(
                f"the field callable returned shape {vals.shape} for positions of "
                f"shape {pos.shape}; expected ({n},)"
            )
    else:
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to an array")
        arr = np.asarray(field)
        vals = real_values(arr, "field values")
        if graph.grid is not None and vals.shape == graph.grid.shape:
            vals = vals.ravel()
        if vals.shape != (n,):
            raise ValueError(
                f"field has shape {arr.shape} but the graph has {n} nodes; expected "
                f"({n},)"
            )
    if not np.isfinite(vals).all():
        i = int(np.argmax(~np.isfinite(vals)))
        raise ValueError(f"field is NaN or inf at node {i}")
    i = int(np.argmin(vals))
    if vals[i] <= 0:
        where = (
            "" if graph.positions is None else f" (at {graph.positions[i].tolist()})"
        )
        raise ValueError(
            f"field must be strictly positive on every node, but its minimum is "
            f"{vals[i]:.4g} at node {i}{where}"
        )
    return vals


def _need_positions(graph: Graph, what: str) -> NDArray:
    if graph.positions is None:
        raise ValueError(f"{what} needs node positions, and this graph has none")
    return graph.positions
