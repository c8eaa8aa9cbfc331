"""The numpy reference of the compiled observation kernel: a test oracle.

:class:`ReferenceSimulation` is :class:`ecorust.sumo.Simulation` with its per-step state,
observations and commands computed in numpy, operation for operation as they were before
``ecorust._core.ObservationKernel`` (``crates/ecorust-control``) replaced them: libsumo's values
read vehicle by vehicle into a subscription-like dictionary, the lane table indexed in numpy,
:class:`ecorust.control.observation.ObservationBuilder` for the 41 features, and the hand-over
rule of ``Simulation._apply`` in numpy. ``test_control_kernel.py`` checks that both give
bit-identical runs; ``data/make_observation_reference.py`` records the reference runs with it.
It lives with the tests because nothing in the library runs it.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping

import numpy as np
from ecorust.control.observation import ROLE_APPROACH, ROLE_JUNCTION, ObservationBuilder, StepArrays
from ecorust.exceptions import SimulationError
from ecorust.sumo import Simulation
from ecorust.sumo.demand import TURN_CODES
from ecorust.sumo.network import NetworkInfo
from ecorust.sumo.simulation import (
    _CONTROLLED_SPEED_MODE,
    _LCA_LEFT,
    _LCA_RIGHT,
    _VAR_LANE_ID,
    _VAR_LANEPOSITION,
    _VAR_SIGNALS,
    _VAR_SPEED,
    Observations,
    _acceleration_values,
)

__all__ = ["ReferenceSimulation"]

#: Lane-table entry of lanes outside the modeled approaches (ghost feeders, exits beyond).
_OFF_NETWORK = (-1, 0, 0, -1, -1, 0.0, 0.0)
_GET_SPEED = operator.itemgetter(_VAR_SPEED)
_GET_LANE = operator.itemgetter(_VAR_LANE_ID)
_GET_POSITION = operator.itemgetter(_VAR_LANEPOSITION)
_GET_SIGNALS = operator.itemgetter(_VAR_SIGNALS)


class ReferenceSimulation(Simulation):
    """:class:`~ecorust.sumo.Simulation` with the numpy state, observation and command paths."""

    def _lane_tables(self, info: NetworkInfo) -> None:
        super()._lane_tables(info)
        self._lane_entries = [_OFF_NETWORK, *self._lane.values()]
        self._lane_row = {lane: row + 1 for row, lane in enumerate(self._lane)}
        self._lane_array = np.array(self._lane_entries, dtype=np.float64)

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self._last_reference: tuple | None = None
        self._builder = ObservationBuilder(self._timer, self.scenario.penetration)

    def _read_state(self) -> StepArrays:
        return self._step_arrays_reference(self._subscription_results())

    def _read_observations(self) -> Observations:
        return self._observations_reference()

    def _apply(self, accelerations: np.ndarray | Mapping[str, float]) -> None:
        if self._last is None:
            raise SimulationError("step(actions) needs observations() first in this step", scenario_key=self.scenario.key)
        self._apply_reference(accelerations)

    def _junction_lane(self, lane: str) -> tuple[int, int, int, int, int, float, float] | None:
        if not lane.startswith(":TL_"):
            return None
        code = self._next_edge_code
        self._next_edge_code += 1
        entry = (code * 16, 0, 1, ROLE_JUNCTION, -1, 0.0, 0.0)
        self._lane[lane] = entry
        return entry

    def _lane_rows(self, lanes: list[str]) -> np.ndarray:
        """Rows of :attr:`_lane_array` for lane ids (new junction/off-network lanes are added)."""
        row_of = self._lane_row
        rows = list(map(row_of.get, lanes))
        if None in rows:
            added = []
            for position, row in enumerate(rows):
                if row is None:
                    lane = lanes[position]
                    if lane not in row_of:
                        entry = self._junction_lane(lane) or _OFF_NETWORK
                        row_of[lane] = len(self._lane_entries) + len(added)
                        added.append(entry)
                    rows[position] = row_of[lane]
            if added:
                self._lane_entries.extend(added)
                self._lane_array = np.array(self._lane_entries, dtype=np.float64)
        return np.array(rows, dtype=np.int64)

    def _subscription_results(self) -> dict:
        """Speed, lane, lane position and signals of every vehicle, keyed like a libsumo subscription.

        Input of the numpy path (the kernel path reads the same getters in bulk).
        """
        if self._step == 0:
            return {}
        get_ids, get_lane, get_speed, get_position, get_signals = self._getters
        return {
            vehicle_id: {_VAR_SPEED: get_speed(vehicle_id), _VAR_LANE_ID: get_lane(vehicle_id),
                         _VAR_LANEPOSITION: get_position(vehicle_id), _VAR_SIGNALS: get_signals(vehicle_id)}
            for vehicle_id in get_ids()
        }

    def _step_arrays_reference(self, results: dict) -> StepArrays:
        """:meth:`step_arrays` in numpy (the reference of the compiled kernel)."""
        ids = list(results)
        values = list(results.values())
        rows = self._lane_rows(list(map(_GET_LANE, values)))  # may grow the table: index after
        table = self._lane_array[rows]
        speed = np.array(list(map(_GET_SPEED, values)), dtype=np.float64)
        position = np.array(list(map(_GET_POSITION, values)), dtype=np.float64)
        signals = np.array(list(map(_GET_SIGNALS, values)), dtype=np.int64)
        keep = table[:, 3] >= 0
        if not keep.all():
            chosen = np.flatnonzero(keep)
            ids = [ids[i] for i in chosen]
            table, speed, position, signals = table[chosen], speed[chosen], position[chosen], signals[chosen]
        index = np.array(list(map(self._index_of.__getitem__, ids)), dtype=np.int64)
        role = table[:, 3].astype(np.int64)
        speed_limit = table[:, 6]
        junction = role == ROLE_JUNCTION
        if junction.any():
            # Inside the junction the limit is that of the approach the vehicle came from.
            speed_limit = np.where(junction, self._origin_speed[index], speed_limit)
        return StepArrays(
            vehicle_ids=ids,
            index=index,
            speed_mps=speed,
            position_m=position,
            length_m=self._length[index],
            lane_key=table[:, 0].astype(np.int64),
            lane_index=table[:, 1].astype(np.int64),
            lane_count=table[:, 2].astype(np.int64),
            role=role,
            distance_to_stop_m=np.where(role == ROLE_APPROACH, np.maximum(table[:, 5] - position, 0.0), 0.0),
            signals=signals,
            speed_limit_mps=speed_limit,
        )

    def _observations_reference(self) -> Observations:
        """:meth:`observations` in numpy (the reference of the compiled kernel)."""
        state = self._step_arrays_reference(self._subscription_results())
        controlled = np.flatnonzero(self._eco[state.index]) if len(state) else np.zeros(0, np.int64)
        index = state.index[controlled]
        lane_key = state.lane_key[controlled]
        edge_code = lane_key // 16
        destination = self._destination[index]
        link = np.full(len(controlled), -1, dtype=np.int64)
        on_approach = state.role[controlled] == ROLE_APPROACH
        if on_approach.any():
            link[on_approach] = self._link_table[
                edge_code[on_approach], state.lane_index[controlled][on_approach], destination[on_approach]
            ]
        values = self._builder.build(
            state, controlled, link, self._turn[index], self._origin_length[index], self.cycle_position_s()
        )
        ids = [state.vehicle_ids[i] for i in controlled]
        self._last = ids
        self._last_reference = (
            ids, state.speed_mps[controlled], state.speed_limit_mps[controlled], state.lane_count[controlled],
            state.role[controlled], state.signals[controlled], self._turn[index],
        )
        return Observations(
            vehicle_ids=ids,
            values=values,
            speed_mps=state.speed_mps[controlled],
            speed_limit_mps=state.speed_limit_mps[controlled],
            role=state.role[controlled],
            vehicle_class=self._class[index],
            fuel=self._fuel[index],
            model_year=self._year[index],
        )

    def _apply_reference(self, accelerations: np.ndarray | Mapping[str, float]) -> None:
        """:meth:`_apply` in numpy (the reference of the compiled kernel)."""
        if self._last_reference is None:
            raise SimulationError("step(actions) needs observations() first in this step", scenario_key=self.scenario.key)
        ids, speed, limit, lanes, role, signals, turn = self._last_reference
        values = _acceleration_values(accelerations, ids)
        vehicle = self._sumo.vehicle
        low, high = self.accel_bounds_mps2
        dt = self.scenario.step_s
        finite = np.isfinite(values)
        targets = np.minimum(np.maximum(speed + np.minimum(np.maximum(np.where(finite, values, 0.0), low), high) * dt, 0.0), limit)
        # Hierarchical rule: where SUMO's lane-change model wants a change, it drives the vehicle
        # this step. LC2013 shows a lane-change wish with the blinker (SUMO sets it from the
        # model's own state), so the subscription's signal bits find the candidates without a
        # call per vehicle; only a blinker toward the vehicle's own turn is ambiguous (it may be
        # the turn signal near the junction) and is resolved with getLaneChangeState.
        blinker_left = (signals & 2) != 0
        blinker_right = (signals & 1) != 0
        changeable = (lanes > 1) & (role != ROLE_JUNCTION) & (blinker_left | blinker_right)
        turn_side = (blinker_left & (turn == TURN_CODES["left"])) | (blinker_right & (turn == TURN_CODES["right"]))
        wants = changeable & ~turn_side
        for position in np.flatnonzero(changeable & turn_side):
            vehicle_id = ids[position]
            direction = 1 if blinker_left[position] else -1
            state = vehicle.getLaneChangeState(vehicle_id, direction)[0]
            wants[position] = bool(state & (_LCA_LEFT if direction == 1 else _LCA_RIGHT))
        release = ~finite | wants
        if self.scenario.yield_to_lane_changes and release.any():
            # The controlled vehicles blocking a released vehicle's strategic lane change yield.
            yielding = set(self._blocking_followers([ids[k] for k in np.flatnonzero(release & finite)],
                                                    {ids[k] for k in np.flatnonzero(~release)}))
            if yielding:
                release = release | np.array([vehicle_id in yielding for vehicle_id in ids], dtype=bool)
        speed_set = self._speed_set
        if speed_set:
            # A vehicle that left the modeled approaches (or stopped being observed) returns to
            # its car-following model: SUMO keeps a set speed until it is reset.
            gone = speed_set.difference(ids)
            if gone:
                self._release(gone)
        set_speed = vehicle.setSpeed
        # Python lists: element access on numpy arrays costs more than the libsumo call itself.
        for vehicle_id, released, target in zip(ids, release.tolist(), targets.tolist()):
            if released:
                if vehicle_id in speed_set:
                    set_speed(vehicle_id, -1.0)
                    vehicle.setSpeedMode(vehicle_id, 31)
                    speed_set.discard(vehicle_id)
                continue
            if vehicle_id not in speed_set:
                vehicle.setSpeedMode(vehicle_id, _CONTROLLED_SPEED_MODE)
                speed_set.add(vehicle_id)
            set_speed(vehicle_id, target)
