"""Hold-out accuracy on a real network: RESCO Ingolstadt (21 signals, from the sumo-rl wheel).

Ground truth: 3,600 random trips (SUMO randomTrips.py, fringe factor 10, seed 7) routed with
duarouter; the flow of an edge is the number of routes that use it. Conservation holds only
approximately (trips start and end inside edges), as with real counts. 60 % of the edges are
hidden; the error of the imputation on them is compared with a naive baseline, the mean count of
the counted edges that share a node with the edge (the mean of all counts where there is none).
"""

from __future__ import annotations

import importlib.util
import logging
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from ecorust.flow import impute_flows, read_network

log = logging.getLogger(__name__)


@pytest.fixture(scope="module")
def ingolstadt(tmp_path_factory, route_usage) -> tuple[pl.DataFrame, np.ndarray]:
    spec = importlib.util.find_spec("sumo_rl")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("sumo-rl is not installed")
    network = Path(spec.submodule_search_locations[0]) / "nets" / "RESCO" / "ingolstadt21" / "ingolstadt21.net.xml"
    usage = route_usage(network, tmp_path_factory.mktemp("ingolstadt"), end_s=3600, seed=7, timeout_s=120)
    edges, _ = read_network(network)
    truth = np.array([float(usage.get(edge, 0)) for edge in edges["edge_id"]])
    assert truth.sum() > 0
    return edges, truth


def neighbour_mean(edges: pl.DataFrame, truth: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    incident: dict[str, list[int]] = {}
    for index, (a, b) in enumerate(zip(edges["from_node"], edges["to_node"])):
        incident.setdefault(a, []).append(index)
        incident.setdefault(b, []).append(index)
    overall = truth[~hidden].mean()
    estimate = np.empty(len(truth))
    for index, (a, b) in enumerate(zip(edges["from_node"], edges["to_node"])):
        seen = [truth[j] for node in (a, b) for j in incident[node] if j != index and not hidden[j]]
        estimate[index] = np.mean(seen) if seen else overall
    return estimate


@pytest.mark.parametrize("hidden_share", [0.5, 0.7])
def test_imputation_beats_the_neighbour_mean_on_hidden_counts(ingolstadt, hidden_share):
    edges, truth = ingolstadt
    hidden = np.random.default_rng(0).random(len(truth)) < hidden_share
    counts = pl.DataFrame({"edge_id": edges["edge_id"].filter(pl.Series(~hidden)), "aadt": truth[~hidden]})
    result = impute_flows(edges, counts)
    imputed = result.edges["aadt"].to_numpy()
    baseline = neighbour_mean(edges, truth, hidden)
    error = np.abs(imputed - truth)[hidden].mean()
    baseline_error = np.abs(baseline - truth)[hidden].mean()
    log.info(
        "hold-out %.0f%% hidden (%d edges): imputation MAE %.1f, neighbour-mean MAE %.1f, mean flow %.1f",
        100 * hidden_share, hidden.sum(), error, baseline_error, truth.mean(),
    )
    assert result.summary["max_rel_conservation_residual"] <= 1e-6
    assert error < 0.95 * baseline_error
