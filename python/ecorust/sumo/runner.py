"""``run(scenario, controller, seed)``: one complete simulation, and batches of them."""

from __future__ import annotations

import logging
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import polars as pl

from ecorust.control import Controller, get_controller
from ecorust.exceptions import ConfigError, EcorustError, SimulationError
from ecorust.sumo.metrics import SimulationResult
from ecorust.sumo.scenario import Scenario
from ecorust.sumo.simulation import Simulation

__all__ = ["run", "run_many", "SimulationResult"]

logger = logging.getLogger(__name__)


def run(
    scenario: Scenario,
    controller: str | Controller = "human",
    seed: int = 0,
    *,
    conditions: pl.DataFrame | None = None,
    suite: Any = "neuralmoves",
    safety: bool = True,
    score_emissions: bool = True,
) -> SimulationResult:
    """Simulate ``scenario`` with ``controller`` and return trajectories and metrics.

    Parameters
    ----------
    scenario
        The scenario (step 0.5 s, 50 warm-up steps, 1500 measured steps by default).
    controller
        ``human``, ``glosa``, ``random``, ``policy:PATH``, ... or a :class:`Controller`.
    seed
        Seed of demand, vehicle draws and SUMO; the same seed gives identical trajectories.
    conditions
        Emission conditions (``condition, temperature_c, humidity_pct``) scored in one pass;
        default :data:`ecorust.emissions.DEFAULT_CONDITIONS`.
    suite
        Emission suite name/path or a loaded suite.
    safety
        Record SUMO SSM conflicts (TTC, DRAC, PET). This multiplies SUMO's run time by about 5;
        pass ``False`` where the safety measures are not needed.
    score_emissions
        Score CO2 (``result.emissions``).

    Returns
    -------
    SimulationResult
        Trajectories (DESIGN §3) and metrics (:mod:`ecorust.sumo.metrics`).

    Raises
    ------
    SimulationError
        SUMO failed; carries the scenario key and simulation time.

    Examples
    --------
    >>> from ecorust.sumo import Leg, Scenario, run
    >>> from ecorust.sumo.signal import default_plan
    >>> legs = (Leg("A", 1, 1, 100.0, 13.9, inflow_vph_per_lane=300.0), Leg("C", 1, 1, 100.0, 13.9, angle_deg=180.0,
    ...         inflow_vph_per_lane=300.0))
    >>> scenario = Scenario("doc", legs, default_plan(legs), horizon_steps=200)
    >>> result = run(scenario, "human", seed=1, safety=False, score_emissions=False)
    >>> result.metrics["throughput_veh"] > 0
    True
    """
    spec = controller if isinstance(controller, str) else None
    controller = get_controller(controller)
    simulation = Simulation(scenario, controller, safety=safety)
    try:
        simulation.reset(seed)
        if controller.needs_observations:
            while not simulation.done:
                observation = simulation.observations()
                if len(observation):
                    simulation.step(controller.act(observation.values, observation.vehicle_ids))
                else:
                    simulation.step(None)
        else:
            simulation.advance()
        result = simulation.finish(conditions=conditions, suite=suite, score_emissions=score_emissions)
        if spec is not None:
            # Label the result by the spec it was asked for (`plan:speed_step=0.5`, not `plan`), as
            # failed results are, so that runs of one controller with different settings stay apart.
            result.controller = spec
        return result
    except SimulationError:
        raise
    except EcorustError:
        raise
    except Exception as error:  # a SUMO/libsumo failure of another type
        raise SimulationError(f"simulation failed: {error}", scenario_key=scenario.key, sim_time_s=simulation.time_s) from error
    finally:
        simulation.close()


def _run_task(arguments: tuple[Scenario, str, int, dict[str, Any]]) -> SimulationResult:
    scenario, controller, seed, options = arguments
    try:
        return run(scenario, controller, seed, **options)
    except EcorustError as error:
        logger.warning("simulation `%s` seed %s failed: %s", scenario.key, seed, error)
        return _failed_result(arguments, f"{type(error).__name__}: {error}")
    except Exception as error:  # keep the batch going; record the failure
        return _failed_result(arguments, f"{type(error).__name__}: {error}\n{traceback.format_exc(limit=3)}")


def _failed_result(arguments: tuple[Scenario, str, int, dict[str, Any]], error: str) -> SimulationResult:
    scenario, controller, seed, _ = arguments
    return SimulationResult(
        scenario_key=scenario.key, controller=str(controller), seed=seed, trajectories=pl.DataFrame(),
        metrics={}, approaches=pl.DataFrame(), failed=True, error=error,
    )


def run_many(
    tasks: Sequence[tuple[Scenario, str, int]],
    *,
    workers: int = 1,
    on_result: Callable[[SimulationResult], None] | None = None,
    isolate: bool | None = None,
    **options: Any,
) -> list[SimulationResult]:
    """Run ``(scenario, controller name, seed)`` tasks, in worker processes when ``workers > 1``.

    A failed simulation is returned with ``failed=True`` and its error; the batch continues. With
    worker processes (:func:`ecorust.executor.map_isolated`) that holds for a SUMO crash too: the
    worker that segfaulted is replaced and only its run is recorded as failed.

    Parameters
    ----------
    tasks
        What to run; controllers by name (they must be picklable).
    workers
        Processes (≥ 1).
    on_result
        Called with every result as it arrives (progress bars).
    isolate
        Run in worker processes even when ``workers == 1``, so that a native crash cannot end the
        calling process. Default: isolate when ``workers > 1``.
    **options
        Passed to :func:`run`.

    Returns
    -------
    list[SimulationResult]
        In the order of ``tasks``.

    Raises
    ------
    ConfigError
        If ``workers < 1``.
    """
    from ecorust.executor import map_isolated

    if workers < 1:
        raise ConfigError(f"workers must be ≥ 1, got `{workers}`")
    arguments = [(scenario, controller, seed, options) for scenario, controller, seed in tasks]
    results: list[SimulationResult | None] = [None] * len(arguments)
    if not (workers > 1 if isolate is None else isolate):
        for index, item in enumerate(arguments):
            results[index] = _run_task(item)
            if on_result is not None:
                on_result(results[index])
        return [result for result in results if result is not None]
    for index, result, lost in map_isolated(_run_task, arguments, workers=workers):
        results[index] = result if lost is None else _failed_result(arguments[index], f"SUMO crashed: {lost}")
        if on_result is not None:
            on_result(results[index])
    return [result for result in results if result is not None]
