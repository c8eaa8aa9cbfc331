"""AADT flow-decomposition imputation (DESIGN §1, ``ecorust impute``).

Traffic counts (AADT, veh/day) exist for only some streets. :func:`impute_flows` fills in the
rest by solving, on the directed road graph, the least-squares problem

.. math::

    \\min_{x \\ge 0} \\sum_{e \\in U} (x_e - f_e)^2 + \\lambda \\sum_{e \\notin U} (x_e - p_e)^2
    \\quad \\text{s.t.} \\quad \\sum_{e \\in \\mathrm{in}(n)} x_e = \\sum_{e \\in \\mathrm{out}(n)} x_e
    \\ \\text{for every internal node } n,

where U is the set of counted edges, f their counts, p a prior flow (zero, or a road-class
prior) and λ a small ridge weight that makes the answer unique where unobserved cycles or
parallel unobserved paths leave it undetermined. Internal nodes are those with incoming and
outgoing edges that are not declared boundary nodes; sources (no incoming edge), sinks (no
outgoing edge) and boundary nodes are exempt from conservation. The kernel is the Rust crate
``ecorust-flow``; this module validates the tables, maps ids to indices, reads network files
(edge tables, SUMO ``.net.xml``, OpenStreetMap ``.osm`` through SUMO's ``netconvert``) and
builds the result tables with Polars.

Documented choices:

* Self-loops (an edge from a node to itself) are rejected (:class:`~ecorust.exceptions.DataError`)
  unless ``self_loops="allow"``; an allowed self-loop takes no part in conservation and keeps its
  own count, or its prior when unobserved.
* A positive count on an edge that no conservation-respecting flow can use (for example the
  bridge between two closed cycles in a graph without sources, sinks or boundary nodes) cannot be
  honoured. By default (``on_conflict="compromise"``) the least-squares compromise is returned (0
  on such edges), the edges are flagged ``can_carry_flow = False`` and counted in
  ``summary["conflicting_observed_edges"]``; with ``on_conflict="error"`` a
  :class:`~ecorust.exceptions.SolverError` names them.
* A disconnected graph is solved per weakly connected component (in parallel).
* Observed edges get the fitted value in ``aadt`` (conservation-consistent); the raw count stays
  in ``aadt_observed`` and the difference in ``residual``.
* Counts and prior values above :data:`MAX_PLAUSIBLE_AADT` (500,000 veh/day per directed edge)
  are rejected with a :class:`~ecorust.exceptions.DataError` naming the row.
"""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ecorust.conventions import OFF_PEAK_SHARE, PEAK_SHARE
from ecorust.exceptions import ConfigError, DataError
from ecorust.tables import read_table, require_columns

__all__ = [
    "DEFAULT_OFFPEAK_SHARE",
    "DEFAULT_PEAK_SHARE",
    "DEFAULT_REGULARIZATION",
    "MAX_PLAUSIBLE_AADT",
    "ImputationResult",
    "impute_flows",
    "read_boundary_nodes",
    "read_counts",
    "read_network",
    "check_output",
    "write_result",
]

log = logging.getLogger(__name__)

#: Peak-hour share of AADT (DESIGN §4; :data:`ecorust.conventions.PEAK_SHARE`).
DEFAULT_PEAK_SHARE = PEAK_SHARE
#: Off-peak-hour share of AADT (DESIGN §4; :data:`ecorust.conventions.OFF_PEAK_SHARE`).
DEFAULT_OFFPEAK_SHARE = OFF_PEAK_SHARE
#: Default ridge weight λ (dimensionless).
DEFAULT_REGULARIZATION = 1e-3
#: Largest plausible AADT of one directed edge (veh/day). The busiest freeway sections in the world
#: carry 300,000–450,000 veh/day in *both* directions together; a count above this is a unit or
#: data-entry error and is rejected. The bound also keeps the problem well scaled: the solver works
#: on targets divided by the largest one with a relative tolerance of 1e-12, so every accepted count
#: keeps its precision down to 5e-7 veh/day.
MAX_PLAUSIBLE_AADT = 500_000.0

_SOLVERS = ("auto", "newton", "clarabel")
_SELF_LOOPS = ("error", "allow")
_CONFLICTS = ("compromise", "error")
_FIXED_PRIORS = ("auto", "zero", "mean", "road_class", "neighbours")


@dataclass(frozen=True)
class ImputationResult:
    """The imputed flows of one road graph.

    Attributes
    ----------
    edges
        One row per input edge, in input order: ``edge_id``, ``from_node``, ``to_node``, the
        optional input columns ``lanes`` and ``road_class`` when given, ``observed`` (bool),
        ``aadt_observed`` (veh/day, null when unobserved), ``aadt`` (imputed or fitted,
        veh/day), ``residual`` (``aadt - aadt_observed``, null when unobserved), ``prior_aadt``
        (veh/day), ``can_carry_flow`` (bool), ``component`` (weakly connected component),
        ``aadt_per_lane`` (veh/day/lane, null without a positive lane count), ``peak_hour_vph`` and
        ``offpeak_hour_vph`` (veh/h), ``peak_hour_vph_per_lane`` and ``offpeak_hour_vph_per_lane``
        (veh/h/lane).
    nodes
        One row per node: ``node_id``, ``kind`` (``internal``, ``source``, ``sink``,
        ``boundary``, ``isolated``), ``component``, ``inflow`` and ``outflow`` (veh/day,
        self-loops excluded), ``conservation_residual`` (inflow − outflow on internal nodes, null
        elsewhere) and ``net_inflow`` (inflow − outflow on every node).
    summary
        ``objective`` ((veh/day)²), ``fit_objective``, ``regularization_objective``,
        ``regularization_weight`` (λ), ``prior`` (how the prior was chosen),
        ``max_abs_conservation_residual`` (veh/day), ``max_rel_conservation_residual``,
        ``edges``, ``nodes``, ``internal_nodes``, ``observed_edges``, ``imputed_edges``,
        ``conflicting_observed_edges``, ``components``, ``status`` (``optimal`` or
        ``almost_optimal``), ``solver`` (``newton``, ``clarabel`` or ``newton+clarabel``),
        ``iterations``, ``fallback_components``, ``solve_time_s`` (s, Rust core) and
        ``peak_share``, ``offpeak_share``.
    """

    edges: pl.DataFrame
    nodes: pl.DataFrame
    summary: dict[str, Any] = field(default_factory=dict)


def impute_flows(
    edges: pl.DataFrame,
    counts: pl.DataFrame | None = None,
    *,
    nodes: pl.DataFrame | Iterable[Any] | None = None,
    boundary_nodes: Iterable[Any] | None = None,
    regularization: float = DEFAULT_REGULARIZATION,
    prior: str = "auto",
    solver: str = "auto",
    self_loops: str = "error",
    on_conflict: str = "compromise",
    peak_share: float = DEFAULT_PEAK_SHARE,
    offpeak_share: float = DEFAULT_OFFPEAK_SHARE,
    tolerance: float = 1e-12,
    max_iterations: int = 200,
) -> ImputationResult:
    """Impute AADT on every edge of a directed road graph from counts on some of them.

    Parameters
    ----------
    edges
        Edge table with columns ``edge_id``, ``from_node``, ``to_node`` (ids of any type, compared
        as strings) and optionally ``lanes`` (lane count, ≥ 0), ``road_class`` (any label),
        ``aadt`` (count, veh/day; null where uncounted) and ``prior_aadt`` (veh/day).
    counts
        Count table with columns ``edge_id`` and ``aadt`` (veh/day, finite, ≥ 0; a null row is no
        count). When given it replaces an ``aadt`` column of ``edges``; when ``None`` the ``aadt``
        column of ``edges`` is used.
    nodes
        Optional node list (a frame with a ``node_id`` column, or an iterable of ids). When given,
        every edge end must be one of them and listed nodes without edges are reported as
        ``isolated``.
    boundary_nodes
        Ids of nodes where flow may enter or leave the study area (exempt from conservation).
    regularization
        Ridge weight λ > 0 of ``λ Σ_unobserved (x − prior)²`` (dimensionless). Small values keep
        the bias toward the prior small; the default 1e-3 shrinks a long unobserved chain of k
        edges by about ``k·λ/2`` relative.
    prior
        Target of the ridge: ``"zero"``; ``"mean"`` (mean of all counts); ``"road_class"`` (mean
        count of the counted edges of the same ``road_class``, the mean of all counts for classes
        without any); ``"neighbours"`` (mean count of the counted edges sharing a node with the
        edge, else the road-class or overall mean); the name of a numeric column of ``edges``;
        or ``"auto"`` (the ``prior_aadt`` column when present, else ``"neighbours"``). On the
        hold-out test network (Ingolstadt, 50–70 % of counts hidden) ``neighbours`` gave the
        smallest error, then ``road_class``; ``zero`` was worse than the plain neighbour mean.
    solver
        ``"auto"`` (structure-aware Newton solver, falling back to Clarabel on a component where
        it does not converge), ``"newton"`` or ``"clarabel"`` (the reference QP solver).
    self_loops
        ``"error"`` (default) or ``"allow"``.
    on_conflict
        ``"compromise"`` (default) or ``"error"``, for counts that no feasible flow can honour.
    peak_share, offpeak_share
        Share of AADT in the peak and the off-peak hour (DESIGN §4: 0.084 and 0.055), in (0, 1].
    tolerance
        Conservation tolerance of the Newton solver, relative to the largest target, in (0, 1).
    max_iterations
        Newton iteration limit per component (≥ 1).

    Returns
    -------
    ImputationResult
        Per-edge and per-node tables and the summary.

    Raises
    ------
    DataError
        Missing columns, an empty graph, duplicate or null edge ids, null node ids, edges naming
        nodes not in ``nodes``, unknown boundary nodes, counts for edges not in the graph,
        duplicate counts, negative, NaN, infinite or non-numeric counts, bad lane counts, and
        self-loops (unless allowed).
    ConfigError
        An option outside its allowed values.
    SolverError
        The solver failed, or ``on_conflict="error"`` and some counts cannot be honoured.

    Examples
    --------
    >>> import polars as pl
    >>> from ecorust.flow import impute_flows
    >>> edges = pl.DataFrame({
    ...     "edge_id": ["a", "b", "c"],
    ...     "from_node": ["n0", "n1", "n1"],
    ...     "to_node": ["n1", "n2", "n3"],
    ...     "lanes": [2, 1, 1],
    ... })
    >>> counts = pl.DataFrame({"edge_id": ["a", "b"], "aadt": [1000.0, 600.0]})
    >>> result = impute_flows(edges, counts)

    Conservation at ``n1`` gives ``c`` about 1000 − 600; the ridge pulls it slightly toward its
    prior, the mean of the neighbouring counts (800):

    >>> result.edges.select("edge_id", "observed", pl.col("aadt").round(0)).rows()
    [('a', True, 1000.0), ('b', True, 600.0), ('c', False, 401.0)]
    >>> result.summary["prior"], result.summary["regularization_weight"]
    ('neighbours (else mean)', 0.001)
    >>> result.summary["max_abs_conservation_residual"] < 1e-6
    True
    """
    from ecorust import _core

    options = _check_options(
        regularization, solver, self_loops, on_conflict, peak_share, offpeak_share, tolerance, max_iterations
    )
    table = _check_edges(edges)
    edge_ids = table["edge_id"]
    node_ids = _node_index(table, nodes)
    # An Enum over the node ids maps each id to its position in one vectorised cast.
    node_enum = pl.Enum(node_ids)
    from_index = table["from_node"].cast(node_enum).to_physical().cast(pl.Int64).to_numpy()
    to_index = table["to_node"].cast(node_enum).to_physical().cast(pl.Int64).to_numpy()

    observed = _observations(table, counts)
    prior_values, prior_label = _prior(table, observed, prior, from_index, to_index)
    boundary = _boundary_indices(boundary_nodes, node_ids, node_enum)

    raw = _core.impute_flows_core(
        len(node_ids),
        np.ascontiguousarray(from_index, dtype=np.int64),
        np.ascontiguousarray(to_index, dtype=np.int64),
        np.ascontiguousarray(observed, dtype=np.float64),
        None if prior_values is None else np.ascontiguousarray(prior_values, dtype=np.float64),
        boundary,
        edge_ids.to_list(),
        options["regularization"],
        options["solver"],
        options["self_loops"],
        options["on_conflict"],
        options["tolerance"],
        options["max_iterations"],
    )
    summary = dict(raw["summary"])
    summary["prior"] = prior_label
    summary["peak_share"] = peak_share
    summary["offpeak_share"] = offpeak_share
    result_edges = _edge_table(table, observed, prior_values, raw, peak_share, offpeak_share)
    result_nodes = _node_table(node_ids, raw)
    log.info(
        "imputed %d of %d edges (solver %s, %s, objective %.6g, %.3f s)",
        summary["imputed_edges"],
        summary["edges"],
        summary["solver"],
        summary["status"],
        summary["objective"],
        summary["solve_time_s"],
    )
    return ImputationResult(edges=result_edges, nodes=result_nodes, summary=summary)


# --- validation -------------------------------------------------------------------------------


def _check_options(
    regularization: float,
    solver: str,
    self_loops: str,
    on_conflict: str,
    peak_share: float,
    offpeak_share: float,
    tolerance: float,
    max_iterations: int,
) -> dict[str, Any]:
    def choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
        if value not in allowed:
            raise ConfigError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
        return value

    def number(name: str, value: Any, low: float, high: float, closed_high: bool) -> float:
        try:
            number_value = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{name} must be a number, got {value!r}") from None
        inside = low < number_value <= high if closed_high else low < number_value < high
        if not (math.isfinite(number_value) and inside):
            bracket = "]" if closed_high else ")"
            raise ConfigError(f"{name} must be in ({low:g}, {high:g}{bracket}, got {value!r}")
        return number_value

    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise ConfigError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    return {
        "regularization": number("regularization", regularization, 0.0, math.inf, False),
        "solver": choice("solver", solver, _SOLVERS),
        "self_loops": choice("self_loops", self_loops, _SELF_LOOPS),
        "on_conflict": choice("on_conflict", on_conflict, _CONFLICTS),
        "peak_share": number("peak_share", peak_share, 0.0, 1.0, True),
        "offpeak_share": number("offpeak_share", offpeak_share, 0.0, 1.0, True),
        "tolerance": number("tolerance", tolerance, 0.0, 1.0, False),
        "max_iterations": max_iterations,
    }


def _check_edges(edges: pl.DataFrame) -> pl.DataFrame:
    if not isinstance(edges, pl.DataFrame):
        raise DataError(f"edges must be a polars DataFrame, got {type(edges).__name__}")
    require_columns(
        edges, ("edge_id", "from_node", "to_node"), "the edge table",
        note=" (optional `lanes`, `road_class`, `aadt`, `prior_aadt`)",
    )
    if edges.height == 0:
        raise DataError("the road graph is empty: the edge table has no rows")
    table = edges.with_columns(pl.col("edge_id", "from_node", "to_node").cast(pl.String))
    for name in ("edge_id", "from_node", "to_node"):
        nulls = table[name].is_null()
        if nulls.any():
            row = int(nulls.arg_true()[0])
            raise DataError(f"edge table column `{name}` is null at row {row}; every edge needs an id and both node ids")
    duplicated = table.filter(pl.col("edge_id").is_duplicated())["edge_id"].unique(maintain_order=True)
    if duplicated.len():
        listed = ", ".join(f"`{value}`" for value in duplicated.head(5).to_list())
        raise DataError(
            f"edge table, column `edge_id`: duplicate edge ids {listed} ({duplicated.len()} in all); ids must be unique"
        )
    if "lanes" in table.columns:
        lanes = _numeric(table["lanes"], "edge table column `lanes`", table["edge_id"])
        bad = lanes.is_not_null() & ((lanes < 0) | lanes.is_nan() | lanes.is_infinite())
        if bad.any():
            row = int(bad.arg_true()[0])
            raise DataError(
                f"edge table column `lanes` is `{lanes[row]}` for edge `{table['edge_id'][row]}` (row {row}); "
                "lane counts must be finite and >= 0"
            )
        table = table.with_columns(lanes.alias("lanes"))
    return table


def _numeric(column: pl.Series, what: str, ids: pl.Series) -> pl.Series:
    """Cast a column to Float64, naming the first value that is not a number."""
    if column.dtype.is_numeric():
        return column.cast(pl.Float64)
    if column.dtype == pl.Null:
        return column.cast(pl.Float64)
    cast = column.cast(pl.String).str.strip_chars().cast(pl.Float64, strict=False)
    bad = cast.is_null() & column.is_not_null()
    if bad.any():
        row = int(bad.arg_true()[0])
        raise DataError(
            f"{what} has the non-numeric value `{column[row]}` for edge `{ids[row]}` (row {row}); values must be numbers"
        )
    return cast


def _node_index(table: pl.DataFrame, nodes: pl.DataFrame | Iterable[Any] | None) -> list[str]:
    used = pl.concat([table["from_node"], table["to_node"]]).unique(maintain_order=True)
    if nodes is None:
        return used.to_list()
    if isinstance(nodes, pl.DataFrame):
        if "node_id" not in nodes.columns:
            raise DataError("the node table lacks column `node_id`")
        listed = nodes["node_id"].cast(pl.String)
    else:
        listed = pl.Series("node_id", [str(node) for node in nodes], dtype=pl.String)
    if listed.is_null().any():
        raise DataError(f"the node list has a null id at row {int(listed.is_null().arg_true()[0])}")
    known = set(listed.to_list())
    for end in ("from_node", "to_node"):
        unknown = ~table[end].is_in(listed.implode())
        if unknown.any():
            row = int(unknown.arg_true()[0])
            raise DataError(
                f"edge `{table['edge_id'][row]}` (row {row}) names unknown node `{table[end][row]}` in `{end}`; "
                f"every edge end must be one of the {len(known)} listed nodes"
            )
    return listed.unique(maintain_order=True).to_list()


def _observations(table: pl.DataFrame, counts: pl.DataFrame | None) -> np.ndarray:
    """Observed AADT per edge in table order, NaN where uncounted."""
    ids = table["edge_id"]
    if counts is None:
        if "aadt" not in table.columns:
            raise DataError(
                "no counts: pass a count table (`edge_id`, `aadt`) or give the edge table an `aadt` column"
            )
        values = _numeric(table["aadt"], "edge table column `aadt`", ids)
        _check_count_values(values, ids, "edge table column `aadt`")
        return values.fill_null(float("nan")).to_numpy().astype(np.float64, copy=True)

    if not isinstance(counts, pl.DataFrame):
        raise DataError(f"counts must be a polars DataFrame, got {type(counts).__name__}")
    require_columns(counts, ("edge_id", "aadt"), "the count table")
    if "aadt" in table.columns:
        log.info("a count table was given: the edge table's `aadt` column is ignored")
    count_ids = counts["edge_id"].cast(pl.String)
    if count_ids.is_null().any():
        raise DataError(f"the count table has a null `edge_id` at row {int(count_ids.is_null().arg_true()[0])}")
    values = _numeric(counts["aadt"], "count table column `aadt`", count_ids)
    _check_count_values(values, count_ids, "count table column `aadt`")
    frame = pl.DataFrame({"edge_id": count_ids, "aadt": values}).filter(pl.col("aadt").is_not_null())
    duplicated = frame.filter(pl.col("edge_id").is_duplicated())["edge_id"].unique(maintain_order=True)
    if duplicated.len():
        listed = ", ".join(f"`{value}`" for value in duplicated.head(5).to_list())
        raise DataError(f"count table, column `edge_id`: several counts for edge(s) {listed}; give one count per edge")
    unknown = frame.filter(~pl.col("edge_id").is_in(ids.implode()))["edge_id"]
    if unknown.len():
        listed = ", ".join(f"`{value}`" for value in unknown.head(5).to_list())
        raise DataError(f"count table, column `edge_id`: counts for {unknown.len()} edge(s) not in the graph: {listed}")
    joined = pl.DataFrame({"edge_id": ids}).join(frame, on="edge_id", how="left", maintain_order="left")
    return joined["aadt"].fill_null(float("nan")).to_numpy().astype(np.float64, copy=True)


def _check_count_values(values: pl.Series, ids: pl.Series, what: str) -> None:
    present = values.is_not_null()
    bad = present & (values.is_nan() | values.is_infinite() | (values < 0) | (values > MAX_PLAUSIBLE_AADT))
    if bad.any():
        row = int(bad.arg_true()[0])
        raise DataError(
            f"{what} is `{values[row]}` for edge `{ids[row]}` (row {row}); counts must be numbers from 0 to "
            f"{MAX_PLAUSIBLE_AADT:,.0f} veh/day (MAX_PLAUSIBLE_AADT; leave a cell empty for no count)"
        )


def _prior(
    table: pl.DataFrame, observed: np.ndarray, prior: str, from_index: np.ndarray, to_index: np.ndarray
) -> tuple[np.ndarray | None, str]:
    if not isinstance(prior, str):
        raise ConfigError(f"prior must be a string, got {prior!r}")
    if prior == "auto":
        prior = "prior_aadt" if "prior_aadt" in table.columns else "neighbours"
    if prior == "zero" or (prior in ("mean", "road_class", "neighbours") and np.all(np.isnan(observed))):
        return None, "zero" if prior == "zero" else f"zero (no counts for a {prior} prior)"
    if prior == "neighbours":
        fallback, fallback_label = _prior(table, observed, "road_class" if "road_class" in table.columns else "mean",
                                          from_index, to_index)
        return _neighbour_prior(observed, from_index, to_index, fallback), f"neighbours (else {fallback_label})"
    if prior == "mean":
        counted = observed[~np.isnan(observed)]
        if counted.size == 0:
            return None, "zero (no counts for a mean prior)"
        return np.full(observed.shape, float(counted.mean())), "mean"
    if prior == "road_class":
        if "road_class" not in table.columns:
            raise ConfigError("prior='road_class' needs a `road_class` column in the edge table")
        frame = pl.DataFrame(
            {"road_class": table["road_class"].cast(pl.String), "aadt": pl.Series(observed).fill_nan(None)}
        )
        overall = frame["aadt"].mean()
        if overall is None:
            return None, "zero (no counts for a road-class prior)"
        means = frame.group_by("road_class").agg(pl.col("aadt").mean().alias("class_mean"))
        values = (
            frame.join(means, on="road_class", how="left", maintain_order="left")["class_mean"]
            .fill_null(overall)
            .to_numpy()
        )
        return values.astype(np.float64, copy=True), "road_class"
    if prior not in table.columns:
        raise ConfigError(
            f"prior must be one of {', '.join(map(repr, _FIXED_PRIORS))} or a column of the edge table; got {prior!r}"
        )
    values = _numeric(table[prior], f"edge table column `{prior}`", table["edge_id"]).fill_null(0.0)
    bad = values.is_nan() | values.is_infinite() | (values < 0) | (values > MAX_PLAUSIBLE_AADT)
    if bad.any():
        row = int(bad.arg_true()[0])
        raise DataError(
            f"edge table column `{prior}` is `{values[row]}` at row {row}; priors must be numbers from 0 to "
            f"{MAX_PLAUSIBLE_AADT:,.0f} veh/day (MAX_PLAUSIBLE_AADT)"
        )
    return values.to_numpy().astype(np.float64, copy=True), f"column `{prior}`"


def _neighbour_prior(
    observed: np.ndarray, from_index: np.ndarray, to_index: np.ndarray, fallback: np.ndarray | None
) -> np.ndarray:
    """Mean count of the counted edges that share a node with each edge (the edge itself left
    out), or ``fallback`` where no neighbour is counted."""
    counted = ~np.isnan(observed)
    value = np.where(counted, observed, 0.0)
    nodes = int(max(from_index.max(), to_index.max())) + 1
    node_sum = np.bincount(from_index, value, nodes) + np.bincount(to_index, value, nodes)
    node_count = np.bincount(from_index, counted, nodes) + np.bincount(to_index, counted, nodes)
    # An edge appears in the sums of both its ends (four times for a self-loop).
    own = np.where(from_index == to_index, 4.0, 2.0)
    total = node_sum[from_index] + node_sum[to_index] - own * value
    number = node_count[from_index] + node_count[to_index] - own * counted
    base = np.zeros(observed.shape) if fallback is None else fallback
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(number > 0, total / np.maximum(number, 1), base)


def _boundary_indices(boundary_nodes: Iterable[Any] | None, node_ids: list[str], node_enum: pl.Enum) -> np.ndarray:
    if boundary_nodes is None:
        return np.zeros(0, dtype=np.int64)
    if isinstance(boundary_nodes, (str, bytes)):
        raise ConfigError("boundary_nodes must be an iterable of node ids, not a single string")
    listed = pl.Series("boundary", [str(node) for node in boundary_nodes], dtype=pl.String)
    unknown = ~listed.is_in(pl.Series(node_ids, dtype=pl.String).implode())
    if unknown.any():
        raise DataError(f"boundary node `{listed.filter(unknown)[0]}` is not a node of the road graph")
    return listed.cast(node_enum).to_physical().cast(pl.Int64).to_numpy()


# --- result tables ----------------------------------------------------------------------------


def _edge_table(
    table: pl.DataFrame,
    observed: np.ndarray,
    prior_values: np.ndarray | None,
    raw: dict[str, Any],
    peak_share: float,
    offpeak_share: float,
) -> pl.DataFrame:
    keep = [name for name in ("edge_id", "from_node", "to_node", "lanes", "road_class") if name in table.columns]
    flow = raw["flow"]
    observed_mask = ~np.isnan(observed)
    aadt_observed = pl.Series("aadt_observed", observed).fill_nan(None)
    frame = table.select(keep).with_columns(
        pl.Series("observed", observed_mask),
        aadt_observed,
        pl.Series("aadt", flow),
        (pl.Series("aadt", flow) - aadt_observed).alias("residual"),
        pl.Series("prior_aadt", np.zeros(len(flow)) if prior_values is None else prior_values),
        pl.Series("can_carry_flow", raw["edge_can_carry"]),
        pl.Series("component", raw["edge_component"]).cast(pl.Int64),
    )
    if "lanes" in frame.columns:
        per_lane = pl.when(pl.col("lanes") > 0).then(pl.col("aadt") / pl.col("lanes")).otherwise(None)
    else:
        per_lane = pl.lit(None, dtype=pl.Float64)
    return frame.with_columns(per_lane.alias("aadt_per_lane")).with_columns(
        (pl.col("aadt") * peak_share).alias("peak_hour_vph"),
        (pl.col("aadt") * offpeak_share).alias("offpeak_hour_vph"),
        (pl.col("aadt_per_lane") * peak_share).alias("peak_hour_vph_per_lane"),
        (pl.col("aadt_per_lane") * offpeak_share).alias("offpeak_hour_vph_per_lane"),
    )


def _node_table(node_ids: list[str], raw: dict[str, Any]) -> pl.DataFrame:
    kinds = raw["node_kind_names"]
    frame = pl.DataFrame(
        {
            "node_id": pl.Series(node_ids, dtype=pl.String),
            "kind": pl.Series(raw["node_kind"]).cast(pl.Int64).replace_strict(dict(enumerate(kinds)), return_dtype=pl.String),
            "component": pl.Series(raw["node_component"]).cast(pl.Int64),
            "inflow": raw["node_inflow"],
            "outflow": raw["node_outflow"],
        }
    )
    net = pl.col("inflow") - pl.col("outflow")
    return frame.with_columns(
        pl.when(pl.col("kind") == "internal").then(net).otherwise(None).alias("conservation_residual"),
        net.alias("net_inflow"),
    )


# --- files ------------------------------------------------------------------------------------


#: Id columns read as strings from CSV (a leading zero or a `-` in a SUMO id must survive).
_ID_COLUMNS = {name: pl.String for name in ("edge_id", "from_node", "to_node", "node_id")}


def _read_table(path: Path, what: str) -> pl.DataFrame:
    return read_table(path, what, schema_overrides=_ID_COLUMNS)


def read_network(path: str | Path) -> tuple[pl.DataFrame, list[str] | None]:
    """Read a road graph into an edge table.

    Parameters
    ----------
    path
        An edge table (``.csv`` or ``.parquet`` with ``edge_id``, ``from_node``, ``to_node``,
        optional ``lanes``, ``road_class``, ``aadt``), a SUMO network (``.net.xml``, optionally
        gzipped; internal ``:`` edges are skipped, ``lanes`` is the number of ``<lane>`` children,
        ``road_class`` the edge ``type``), or an OpenStreetMap file (``.osm``, ``.osm.xml``),
        converted with SUMO's ``netconvert`` from the ``eclipse-sumo`` wheel first.

    Returns
    -------
    tuple of (polars.DataFrame, list of str or None)
        The edge table, and the node ids when the file lists nodes (SUMO junctions), else None.

    Raises
    ------
    DataError
        A missing, unreadable or malformed file, or a failed ``netconvert`` run.
    """
    path = Path(path)
    name = path.name.lower()
    if name.endswith((".net.xml", ".net.xml.gz")):
        return _read_sumo_network(path)
    if name.endswith((".osm", ".osm.xml", ".osm.gz", ".osm.xml.gz")):
        return _read_osm(path)
    return _read_table(path, "road graph"), None


def read_counts(path: str | Path) -> pl.DataFrame:
    """Read a count table (``edge_id``, ``aadt``) from CSV or Parquet.

    Raises
    ------
    DataError
        A missing or unreadable file.
    """
    return _read_table(Path(path), "count table")


def read_boundary_nodes(path: str | Path) -> list[str]:
    """Read boundary node ids: a CSV/Parquet table with a ``node_id`` column, or a text file with
    one id per line (blank lines and lines starting with ``#`` are skipped).

    Raises
    ------
    DataError
        A missing file, a folder, a text file that is not UTF-8, or a table without ``node_id``.
    """
    path = Path(path)
    if path.suffix.lower() in (".csv", ".parquet"):
        table = _read_table(path, "boundary-node file")
        require_columns(table, ["node_id"], "boundary-node file", path)
        return table["node_id"].cast(pl.String).drop_nulls().to_list()
    if path.is_dir():
        raise DataError(f"boundary-node file `{path}` is a directory; give a file")
    if not path.is_file():
        raise DataError(f"boundary-node file `{path}` does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise DataError(
            f"boundary-node file `{path}` is not UTF-8 text (byte {error.start}: {error.reason}); save it as UTF-8"
        ) from None
    except OSError as error:
        raise DataError(f"boundary-node file `{path}` cannot be read: {error.strerror or error}") from None
    lines = (line.strip() for line in text.splitlines())
    return [line for line in lines if line and not line.startswith("#")]


def _read_sumo_network(path: Path) -> tuple[pl.DataFrame, list[str]]:
    import gzip

    if not path.is_file():
        raise DataError(f"network file `{path}` does not exist")
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    rows: dict[str, list[Any]] = {"edge_id": [], "from_node": [], "to_node": [], "lanes": [], "road_class": [], "speed_mps": []}
    junctions: list[str] = []
    try:
        with opener(path, "rb") as handle:
            for _, element in ElementTree.iterparse(handle, events=("end",)):
                if element.tag == "edge":
                    edge_id = element.get("id", "")
                    if element.get("function") == "internal" or edge_id.startswith(":"):
                        element.clear()
                        continue
                    source, target = element.get("from"), element.get("to")
                    if source is None or target is None:
                        raise DataError(f"SUMO network `{path}`: edge `{edge_id}` lacks a `from` or `to` attribute")
                    lanes = element.findall("lane")
                    speed = lanes[0].get("speed") if lanes else element.get("speed")
                    rows["edge_id"].append(edge_id)
                    rows["from_node"].append(source)
                    rows["to_node"].append(target)
                    rows["lanes"].append(len(lanes))
                    rows["road_class"].append(element.get("type"))
                    rows["speed_mps"].append(float(speed) if speed is not None else None)
                    element.clear()
                elif element.tag == "junction":
                    if element.get("type") != "internal":
                        junctions.append(element.get("id", ""))
                    element.clear()
    except ElementTree.ParseError as error:
        raise DataError(f"SUMO network `{path}` is not well-formed XML: {error}") from error
    except (OSError, ValueError) as error:
        raise DataError(f"cannot read SUMO network `{path}`: {error}") from error
    schema = {"edge_id": pl.String, "from_node": pl.String, "to_node": pl.String, "lanes": pl.Int64,
              "road_class": pl.String, "speed_mps": pl.Float64}
    return pl.DataFrame(rows, schema=schema), junctions


def _netconvert() -> str:
    found = shutil.which("netconvert")
    if found:
        return found
    try:
        import sumo

        candidate = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
        if candidate.is_file():
            return str(candidate)
    except ImportError:
        pass
    raise DataError("SUMO's `netconvert` was not found (install the `eclipse-sumo` wheel) to read an .osm file")


def _read_osm(path: Path) -> tuple[pl.DataFrame, list[str]]:
    if not path.is_file():
        raise DataError(f"network file `{path}` does not exist")
    with tempfile.TemporaryDirectory(prefix="ecorust-osm-") as folder:
        output = Path(folder) / "network.net.xml"
        command = [_netconvert(), "--osm-files", str(path), "--output-file", str(output),
                   "--no-internal-links", "true", "--no-warnings", "true"]
        completed = subprocess.run(command, capture_output=True, text=True, check=False)
        if completed.returncode != 0 or not output.is_file():
            detail = (completed.stderr or completed.stdout).strip().splitlines()[-5:]
            raise DataError(f"netconvert failed on `{path}` (exit {completed.returncode}): {' | '.join(detail)}")
        return _read_sumo_network(output)


def check_output(output: str | Path) -> Path:
    """Check, before any work, that the imputation can be written to ``output``.

    Parameters
    ----------
    output
        The edge-table path (``.parquet`` or ``.csv``).

    Returns
    -------
    pathlib.Path
        ``output`` as a path.

    Raises
    ------
    ConfigError
        A suffix other than ``.parquet``/``.csv``, a folder at ``output``, a file where a folder
        must be created, or a folder that cannot be written (for example under ``/proc``).
    """
    output = Path(output)
    if output.suffix.lower() not in (".parquet", ".csv"):
        raise ConfigError(f"output `{output}` must end in .parquet or .csv")
    if output.is_dir():
        raise ConfigError(f"output `{output}` is a directory; give a file name ending in .parquet or .csv")
    anchor = output.absolute().parent
    while not anchor.exists() and anchor != anchor.parent:
        anchor = anchor.parent
    if not anchor.is_dir():
        raise ConfigError(f"output `{output}`: `{anchor}` is a file, so no folder can be created under it; "
                          "choose another output path")
    try:
        with tempfile.TemporaryFile(dir=anchor):
            pass
    except OSError as error:
        raise ConfigError(f"output `{output}`: cannot write under `{anchor}` ({error.strerror or error}); "
                          "choose a writable folder") from None
    return output


def write_result(result: ImputationResult, output: str | Path) -> list[Path]:
    """Write the edge table to ``output`` (``.parquet`` or ``.csv``), the node table beside it as
    ``<stem>.nodes.<ext>`` and the summary as ``<stem>.summary.json``.

    Every file is written to a temporary name and renamed, so a failed write leaves no partial file.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    ConfigError
        An output name that is neither ``.parquet`` nor ``.csv``, or a path that cannot be written
        (see :func:`check_output`).
    """
    import json

    output = check_output(output)
    suffix = output.suffix.lower()
    nodes_path = output.with_name(f"{output.stem}.nodes{suffix}")
    summary_path = output.with_name(f"{output.stem}.summary.json")
    summary_text = json.dumps(result.summary, indent=2, sort_keys=True) + "\n"
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        for frame, target in ((result.edges, output), (result.nodes, nodes_path), (summary_text, summary_path)):
            temporary = target.with_name(f".{target.name}.tmp")
            if isinstance(frame, str):
                temporary.write_text(frame, encoding="utf-8")
            elif suffix == ".parquet":
                frame.write_parquet(temporary)
            else:
                frame.write_csv(temporary)
            temporary.replace(target)
    except (OSError, pl.exceptions.PolarsError) as error:
        raise ConfigError(f"cannot write the imputation to `{output}`: {getattr(error, 'strerror', None) or error}; "
                          "choose a writable output path") from None
    return [output, nodes_path, summary_path]
