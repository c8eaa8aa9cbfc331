"""The study's observation of every controlled vehicle, built in bulk with numpy.

:class:`ObservationBuilder` turns per-step arrays (one entry per vehicle on the modeled
approaches, read by :class:`ecorust.sumo.Simulation` from libsumo) into a
``(n_controlled, OBSERVATION_SIZE)`` float32 matrix. No per-vehicle Python objects:
neighbours are found with one sort and ``searchsorted`` per lane offset. It is the reference
definition: :class:`~ecorust.sumo.Simulation` computes the same numbers, bit for bit, in one
call of the compiled kernel ``ecorust._core.ObservationKernel`` per step (numpy's per-call
overhead dominated at ~70 vehicles); ``tests/unit/sumo/test_control_kernel.py`` holds the two
to the same recorded runs.

Features (index, name: meaning → normalisation; range after normalisation):

======  =====================  ===================================================================
index   name                   meaning and normalisation
======  =====================  ===================================================================
0       speed                  ego speed / speed limit of its lane, clipped to [0, 1.5]
1       distance_to_stop       distance to the stop line of ``TL`` (m) / 750; 0 past the line
2–4     signal_green/yellow/   one-hot state of the ego's signal link; vehicles in the junction
        red                    or leaving see green
5       time_left_in_state     s until the ego's link changes state / 120, clipped to [0, 1]
6       time_to_green_1        s until the next green onset / 120 (0 while green), [0, 1]
7       time_to_green_2        s until the green onset after that / 240, [0, 1]
8–10    loc_approaching/       one-hot location: incoming approach, inside ``TL``, outgoing
        junction/leaving       approach
11      lane_index             lane index (0 = rightmost) / max(1, lanes − 1), [0, 1]
12–14   turn_left/straight/    one-hot turn intention at ``TL``
        right
15–32   neighbours             for the leader and follower in the same, left and right lane
                               (order: same-leader, same-follower, left-leader, left-follower,
                               right-leader, right-follower) three values each: speed / speed
                               limit [0, 1.5] (0 if absent), bumper gap (m) / 100 clipped to
                               [0, 1] (1 if absent or ≥ 100 m), turn signal (−1 left, 0 none,
                               +1 right)
33–34   has_left/right_lane    1 if a lane exists on that side
35      lane_count             lanes of the ego's edge / 6, [0, 1]
36      lane_length            length of the incoming approach the ego came from (m) / 750, [0, 1]
37      green_share            green time of the ego's link / cycle, [0, 1]
38      cycle                  cycle length (s) / 180, clipped to [0, 2]
39      speed_limit            speed limit (m/s) / 30, [0, 1.5]
40      penetration            share of eco-driving vehicles, [0, 1]
======  =====================  ===================================================================

Neighbours are searched on the ego's own edge (the junction's internal lanes each count as an
edge), within the observation's gap cap of 100 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FEATURES",
    "OBSERVATION_SIZE",
    "ROLE_APPROACH",
    "ROLE_JUNCTION",
    "ROLE_EXIT",
    "StepArrays",
    "SignalTimer",
    "ObservationBuilder",
]

ROLE_APPROACH, ROLE_JUNCTION, ROLE_EXIT = 0, 1, 2
GAP_CAP_M = 100.0
LANE_LENGTH_SCALE_M = 750.0
TIME_SCALE_S = 120.0
NEIGHBOURS = ("same_leader", "same_follower", "left_leader", "left_follower", "right_leader", "right_follower")

#: Names of the observation features, in order (see the module docstring for their meaning).
FEATURES: tuple[str, ...] = (
    "speed",
    "distance_to_stop",
    "signal_green",
    "signal_yellow",
    "signal_red",
    "time_left_in_state",
    "time_to_green_1",
    "time_to_green_2",
    "loc_approaching",
    "loc_junction",
    "loc_leaving",
    "lane_index",
    "turn_left",
    "turn_straight",
    "turn_right",
    *(f"{who}_{what}" for who in NEIGHBOURS for what in ("speed", "gap", "signal")),
    "has_left_lane",
    "has_right_lane",
    "lane_count",
    "lane_length",
    "green_share",
    "cycle",
    "speed_limit",
    "penetration",
)
#: Length of one observation vector.
OBSERVATION_SIZE = len(FEATURES)


@dataclass
class StepArrays:
    """Per-step state of every vehicle on the modeled approaches (equal-length arrays).

    Attributes
    ----------
    vehicle_ids
        SUMO ids.
    index
        Row of each vehicle in the demand table.
    speed_mps, position_m, length_m
        Speed, lane position of the front bumper (m from the lane start), vehicle length.
    lane_key
        Integer code of the lane (distinct per lane; same edge ⇒ same ``lane_key // 16``).
    lane_index, lane_count
        Lane index on its edge (0 = rightmost) and the edge's lane count.
    role
        ``ROLE_APPROACH``, ``ROLE_JUNCTION`` or ``ROLE_EXIT``.
    distance_to_stop_m
        Distance to the stop line (m); 0 when not approaching.
    signals
        SUMO signal bit set (bit 0 right blinker, bit 1 left blinker).
    speed_limit_mps
        Speed limit of the vehicle's lane.
    """

    vehicle_ids: list[str]
    index: np.ndarray
    speed_mps: np.ndarray
    position_m: np.ndarray
    length_m: np.ndarray
    lane_key: np.ndarray
    lane_index: np.ndarray
    lane_count: np.ndarray
    role: np.ndarray
    distance_to_stop_m: np.ndarray
    signals: np.ndarray
    speed_limit_mps: np.ndarray

    def __len__(self) -> int:
        return len(self.vehicle_ids)


class SignalTimer:
    """Per-link signal timing of a fixed-time program, tabulated over one cycle.

    Parameters
    ----------
    phases
        ``(duration_s, state)`` of the program, in order.
    resolution_s
        Grid of the table (the simulation step).

    Attributes
    ----------
    cycle_s
        Cycle length (s).
    green_share
        Per link: green time / cycle.
    """

    def __init__(self, phases: list[tuple[float, str]], resolution_s: float = 0.5):
        self.phases = phases
        self.cycle_s = float(sum(duration for duration, _ in phases))
        self.resolution_s = resolution_s
        links = len(phases[0][1]) if phases else 0
        self.starts = np.cumsum([0.0] + [duration for duration, _ in phases[:-1]])
        grid = np.arange(0.0, self.cycle_s, resolution_s)
        self.grid_size = max(1, len(grid))
        # State code per grid point and link: 0 green, 1 yellow, 2 red.
        codes = np.full((len(grid), links), 2, dtype=np.int8)
        for start, (duration, state) in zip(self.starts, phases):
            mask = (grid >= start - 1e-9) & (grid < start + duration - 1e-9)
            code = np.array([0 if c in "Gg" else 1 if c in "yY" else 2 for c in state], dtype=np.int8)
            codes[mask] = code
        self.codes = codes
        self.green_share = (codes == 0).mean(axis=0) if len(grid) else np.zeros(links)
        # Time left in state, time to the next two green onsets, for every grid point.
        size = len(grid)
        doubled = np.concatenate([codes, codes, codes], axis=0)
        self.time_left = np.zeros((size, links))
        self.to_green_1 = np.zeros((size, links))
        self.to_green_2 = np.zeros((size, links))
        positions = np.arange(size)
        for link in range(links):
            sequence = doubled[:, link]
            change = np.flatnonzero(sequence[1:] != sequence[:-1]) + 1
            onsets = np.flatnonzero((sequence[1:] == 0) & (sequence[:-1] != 0)) + 1
            if len(change):
                following = np.searchsorted(change, positions, side="right")
                self.time_left[:, link] = (change[np.minimum(following, len(change) - 1)] - positions) * resolution_s
            else:
                self.time_left[:, link] = self.cycle_s
            if not len(onsets):  # never green (or always green)
                always = bool((sequence == 0).all())
                self.to_green_1[:, link] = 0.0 if always else self.cycle_s
                self.to_green_2[:, link] = self.cycle_s if always else 2 * self.cycle_s
                continue
            # Onsets of the tripled cycle: at least two lie ahead of every position of the first.
            following = np.searchsorted(onsets, positions, side="right")
            first = (onsets[np.minimum(following, len(onsets) - 1)] - positions) * resolution_s
            second = (onsets[np.minimum(following + 1, len(onsets) - 1)] - positions) * resolution_s
            second = np.where(following + 1 < len(onsets), second, first + self.cycle_s)
            green = sequence[:size] == 0
            self.to_green_1[:, link] = np.where(green, 0.0, first)
            self.to_green_2[:, link] = np.where(green, first, second)

    def row(self, cycle_position_s: float) -> int:
        """Grid row of a position in the cycle (s)."""
        return int(round(cycle_position_s / self.resolution_s)) % self.grid_size


class ObservationBuilder:
    """Builds the observation matrix of the controlled vehicles.

    Parameters
    ----------
    timer
        Signal timing of ``TL``.
    penetration
        Scenario penetration (context feature).
    """

    def __init__(self, timer: SignalTimer, penetration: float):
        self.timer = timer
        self.penetration = float(penetration)

    def build(
        self,
        state: StepArrays,
        controlled: np.ndarray,
        link: np.ndarray,
        turn: np.ndarray,
        approach_length_m: np.ndarray,
        cycle_position_s: float,
    ) -> np.ndarray:
        """Observations of the vehicles ``state[controlled]``.

        Parameters
        ----------
        state
            All vehicles on the modeled approaches this step.
        controlled
            Positions (into ``state``) of the controlled vehicles.
        link
            Per controlled vehicle: its signal link index at ``TL`` (−1 if unknown).
        turn
            Per controlled vehicle: turn code (0 left, 1 straight, 2 right).
        approach_length_m
            Per controlled vehicle: length of the incoming approach it came from (m).
        cycle_position_s
            Current position in the signal cycle (s).

        Returns
        -------
        numpy.ndarray
            ``(len(controlled), OBSERVATION_SIZE)`` float32.
        """
        count = len(controlled)
        out = np.zeros((count, OBSERVATION_SIZE), dtype=np.float64)
        if count == 0:
            return out.astype(np.float32)
        # Few, whole-array numpy calls: per-call overhead dominates at these batch sizes.
        limit = np.maximum(state.speed_limit_mps[controlled], 0.1)
        role = state.role[controlled]
        rows = np.arange(count)
        out[:, 0] = _clip(state.speed_mps[controlled] / limit, 0.0, 1.5)
        out[:, 1] = _clip(state.distance_to_stop_m[controlled] * (1.0 / LANE_LENGTH_SCALE_M), 0.0, 1.0)
        timer = self.timer
        if timer.codes.size:
            row = timer.row(cycle_position_s)
            known = (link >= 0) & (role == ROLE_APPROACH)
            safe_link = np.where(link >= 0, link, 0)
            code = np.where(known, timer.codes[row, safe_link], 0)
            scale = np.array([1.0 / TIME_SCALE_S, 1.0 / TIME_SCALE_S, 0.5 / TIME_SCALE_S])
            times = np.stack([timer.time_left[row, safe_link], timer.to_green_1[row, safe_link], timer.to_green_2[row, safe_link]], axis=1)
            out[:, 5:8] = np.where(known[:, None], _clip(times * scale, 0.0, 1.0), 0.0)
            out[:, 37] = np.where(link >= 0, timer.green_share[safe_link], 1.0)
        else:
            code = np.zeros(count, dtype=np.int64)
            out[:, 37] = 1.0
        out[rows, 2 + code] = 1.0
        out[rows, 8 + role] = 1.0
        lanes = state.lane_count[controlled]
        lane_index = state.lane_index[controlled]
        out[:, 11] = lane_index / np.maximum(1, lanes - 1)
        out[rows, 12 + _clip(turn, 0, 2)] = 1.0
        self._neighbours(state, controlled, limit, out)
        out[:, 33] = lane_index + 1 < lanes
        out[:, 34] = lane_index > 0
        out[:, 35] = _clip(lanes * (1.0 / 6.0), 0.0, 1.0)
        out[:, 36] = _clip(approach_length_m * (1.0 / LANE_LENGTH_SCALE_M), 0.0, 1.0)
        out[:, 38] = min(max(timer.cycle_s / 180.0, 0.0), 2.0)
        out[:, 39] = _clip(limit * (1.0 / 30.0), 0.0, 1.5)
        out[:, 40] = self.penetration
        return out.astype(np.float32)

    @staticmethod
    def _neighbours(state: StepArrays, controlled: np.ndarray, limit: np.ndarray, out: np.ndarray) -> None:
        """Leader/follower features by one sort of (lane, position) and two ``searchsorted`` calls."""
        scale = 1.0e5  # lane positions are < 1e4 m
        keys = state.lane_key * scale + state.position_m
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        size = len(sorted_keys)
        count = len(controlled)
        ego_lane = state.lane_key[controlled]
        ego_position = state.position_m[controlled]
        # (3, count) queries, one row per lane offset: same, left (+1), right (−1).
        target_lane = ego_lane + _OFFSETS
        target_index = state.lane_index[controlled] + _OFFSETS
        valid = (target_index >= 0) & (target_index < state.lane_count[controlled])
        query = (target_lane * scale + ego_position).ravel()
        blinker = (state.signals & 1).astype(np.float64) - ((state.signals & 2) >> 1)
        # One gather per search instead of one per quantity.
        packed = np.stack([state.position_m, state.length_m, state.speed_mps, state.lane_key, blinker])
        ahead = np.searchsorted(sorted_keys, query, side="right")
        behind = np.searchsorted(sorted_keys, query, side="left") - 1
        for found, columns, leader in ((ahead, _LEADER_COLUMNS, True), (behind, _FOLLOWER_COLUMNS, False)):
            inside = ((found >= 0) & (found < size)).reshape(3, count)
            position, length, speed, lane, signal = packed[:, order[np.clip(found, 0, size - 1)]].reshape(5, 3, count)
            if leader:
                gap = position - length - ego_position
            else:
                gap = (ego_position - state.length_m[controlled]) - position
            has = valid & inside & (lane == target_lane) & (gap < GAP_CAP_M)
            features = np.stack([
                np.where(has, _clip(speed / limit, 0.0, 1.5), 0.0),
                np.where(has, _clip(gap * (1.0 / GAP_CAP_M), 0.0, 1.0), 1.0),
                np.where(has, signal, 0.0),
            ])  # (feature, lane offset, vehicle)
            out[:, columns] = features.transpose(2, 1, 0).reshape(count, 9)


_OFFSETS = np.array([[0], [1], [-1]])
# Columns of (lane offset, feature) in lane-major order: same 15.., left 21.., right 27..
_LEADER_COLUMNS = np.array([15, 16, 17, 21, 22, 23, 27, 28, 29])
_FOLLOWER_COLUMNS = _LEADER_COLUMNS + 3


def _clip(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """``np.clip`` without its per-call overhead (a large share at small batch sizes)."""
    return np.minimum(np.maximum(values, low), high)
