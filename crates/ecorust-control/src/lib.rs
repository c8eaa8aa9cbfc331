//! Per-step state, observation and command kernel of the eco-driving control loop (pure Rust).
//!
//! Used by `ecorust.sumo.Simulation` through the `ObservationKernel` binding of `ecorust-py`
//! (private API). Per simulation step the binding keeps the vehicles on the modeled approaches,
//! fills a [`StepState`], builds the 41-feature observation matrix of the controlled vehicles
//! ([`build_observations`]) and turns the controller's accelerations into target speeds and
//! lane-change hand-overs ([`commands`]). Everything follows the numpy reference
//! (`ecorust.control.observation.ObservationBuilder` and the numpy state reading of the test
//! oracle `tests/unit/sumo/reference_simulation.py`) operation
//! for operation, in the same floating-point order, so the results are bit-identical (tested in
//! Python against recorded runs). The kernel exists because at ~70 vehicles per step numpy's
//! per-call overhead, not arithmetic, was the cost of the control loop (issue 5).

pub mod error;
pub mod plan;

pub use error::{check_rows, check_shape, ControlError};

use std::cmp::Ordering;

/// Length of one observation vector (`ecorust.control.observation.OBSERVATION_SIZE`).
pub const OBSERVATION_SIZE: usize = 41;
pub const ROLE_APPROACH: i64 = 0;
pub const ROLE_JUNCTION: i64 = 1;
pub const GAP_CAP_M: f64 = 100.0;
pub const LANE_LENGTH_SCALE_M: f64 = 750.0;
pub const TIME_SCALE_S: f64 = 120.0;
/// Sort key of a vehicle: `lane_key * KEY_SCALE + position` (lane positions are < 1e4 m).
pub const KEY_SCALE: f64 = 1.0e5;
pub const TURN_LEFT: i64 = 0;
pub const TURN_RIGHT: i64 = 2;
/// Lane offsets searched for neighbours, with the first observation column of their leader
/// features: same lane 15, left (+1) 21, right (−1) 27; followers 3 columns further.
pub const OFFSETS: [(i64, usize); 3] = [(0, 15), (1, 21), (-1, 27)];

/// `numpy.maximum` (NaN propagates; ties keep the first argument).
pub fn maximum(a: f64, b: f64) -> f64 {
    if a >= b || a.is_nan() {
        a
    } else {
        b
    }
}

/// `numpy.minimum` (NaN propagates; ties keep the first argument).
pub fn minimum(a: f64, b: f64) -> f64 {
    if a <= b || a.is_nan() {
        a
    } else {
        b
    }
}

/// `ecorust.control.observation._clip`: `minimum(maximum(value, low), high)`.
pub fn clip(value: f64, low: f64, high: f64) -> f64 {
    minimum(maximum(value, low), high)
}

/// One row of the lane table: code (`edge_code * 16 + index`), index, lane count, role
/// (−1 = off the modeled approaches), distance from the lane start to the stop line, speed limit.
#[derive(Clone, Copy, Debug)]
pub struct LaneEntry {
    pub key: i64,
    pub index: i64,
    pub count: i64,
    pub role: i64,
    pub tail_m: f64,
    pub speed_mps: f64,
}

pub const OFF_NETWORK: LaneEntry = LaneEntry {
    key: -1,
    index: 0,
    count: 0,
    role: -1,
    tail_m: 0.0,
    speed_mps: 0.0,
};

/// Per-link signal timing tabulated over one cycle (`SignalTimer`'s tables, row-major).
#[derive(Clone, Debug, Default)]
pub struct Timer {
    pub links: usize,
    pub grid_size: usize,
    pub resolution_s: f64,
    pub cycle_s: f64,
    pub codes: Vec<i8>,
    pub time_left_s: Vec<f64>,
    pub to_green_1_s: Vec<f64>,
    pub to_green_2_s: Vec<f64>,
    pub green_share: Vec<f64>,
}

impl Timer {
    /// Check that the tables fit together: each of `codes`, `time_left_s`, `to_green_1_s`,
    /// `to_green_2_s` holds `grid_size × links` values (or none: no signal program),
    /// `green_share` one per link, and the grid has a positive resolution.
    pub fn validate(&self) -> Result<(), ControlError> {
        if self.codes.is_empty() {
            return Ok(());
        }
        let cells = self.grid_size * self.links;
        for (parameter, size) in [
            ("codes", self.codes.len()),
            ("time_left_s", self.time_left_s.len()),
            ("to_green_1_s", self.to_green_1_s.len()),
            ("to_green_2_s", self.to_green_2_s.len()),
        ] {
            check_rows(parameter, size, "`grid_size × links`", cells)?;
        }
        check_rows(
            "green_share",
            self.green_share.len(),
            "the signal program's links",
            self.links,
        )?;
        if !(self.resolution_s > 0.0 && self.resolution_s.is_finite()) {
            return Err(ControlError::Setting {
                parameter: "resolution_s",
                allowed: "a positive number of seconds",
                value: self.resolution_s,
            });
        }
        if !(self.cycle_s >= 0.0 && self.cycle_s.is_finite()) {
            return Err(ControlError::Setting {
                parameter: "cycle_s",
                allowed: "a finite number of seconds ≥ 0",
                value: self.cycle_s,
            });
        }
        Ok(())
    }

    /// `SignalTimer.row`: `int(round(position / resolution)) % grid_size` (ties to even).
    pub fn row(&self, cycle_position_s: f64) -> usize {
        let rounded = (cycle_position_s / self.resolution_s).round_ties_even() as i64;
        rounded.rem_euclid(self.grid_size.max(1) as i64) as usize
    }
}

/// State of the vehicles on the modeled approaches at one step (`StepArrays`).
#[derive(Clone, Debug, Default)]
pub struct StepState {
    pub index: Vec<i64>,
    pub speed_mps: Vec<f64>,
    pub position_m: Vec<f64>,
    pub length_m: Vec<f64>,
    pub lane_key: Vec<i64>,
    pub lane_index: Vec<i64>,
    pub lane_count: Vec<i64>,
    pub role: Vec<i64>,
    pub distance_to_stop_m: Vec<f64>,
    pub signals: Vec<i64>,
    pub speed_limit_mps: Vec<f64>,
}

impl StepState {
    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }
}

/// Inputs of the observation of one controlled vehicle beyond the step state.
pub struct Controlled<'a> {
    pub positions: &'a [usize],
    pub link: &'a [i64],
    pub turn: &'a [i64],
    pub approach_length_m: &'a [f64],
}

/// `ObservationBuilder.build`: the `(controlled, OBSERVATION_SIZE)` matrix, row-major; computed
/// in f64 and rounded to f32 at the end, as numpy's `astype(np.float32)`.
///
/// `timer` must have passed [`Timer::validate`]. Errors: per-vehicle inputs of unequal length,
/// a position outside `state`, a signal link outside the program, a role outside 0–2.
pub fn build_observations(
    state: &StepState,
    controlled: &Controlled<'_>,
    cycle_position_s: f64,
    timer: &Timer,
    penetration: f64,
) -> Result<Vec<f32>, ControlError> {
    let count = controlled.positions.len();
    for (parameter, rows) in [
        ("link", controlled.link.len()),
        ("turn", controlled.turn.len()),
        ("approach_length_m", controlled.approach_length_m.len()),
    ] {
        check_rows(parameter, rows, "`positions`", count)?;
    }
    if let Some(&position) = controlled.positions.iter().find(|&&p| p >= state.len()) {
        return Err(ControlError::Data(format!(
            "controlled position `{position}` is outside the {} vehicles of the step state",
            state.len()
        )));
    }
    let mut out = Vec::with_capacity(count * OBSERVATION_SIZE);
    if count == 0 {
        return Ok(out);
    }
    let timer_row = if timer.codes.is_empty() {
        None
    } else {
        Some(timer.row(cycle_position_s))
    };
    let cycle = minimum(maximum(timer.cycle_s / 180.0, 0.0), 2.0);
    let neighbours = Neighbours::new(state);
    for (row, &ego) in controlled.positions.iter().enumerate() {
        let mut scratch = [0.0_f64; OBSERVATION_SIZE];
        let o = &mut scratch;
        let limit = maximum(state.speed_limit_mps[ego], 0.1);
        let role = state.role[ego];
        o[0] = clip(state.speed_mps[ego] / limit, 0.0, 1.5);
        o[1] = clip(
            state.distance_to_stop_m[ego] * (1.0 / LANE_LENGTH_SCALE_M),
            0.0,
            1.0,
        );
        let link = controlled.link[row];
        let code = match timer_row {
            Some(grid_row) => {
                let safe_link = usize::try_from(link).unwrap_or(0);
                if safe_link >= timer.links {
                    return Err(ControlError::SignalLink {
                        link,
                        links: timer.links,
                    });
                }
                let cell = grid_row * timer.links + safe_link;
                let known = link >= 0 && role == ROLE_APPROACH;
                if known {
                    o[5] = clip(timer.time_left_s[cell] * (1.0 / TIME_SCALE_S), 0.0, 1.0);
                    o[6] = clip(timer.to_green_1_s[cell] * (1.0 / TIME_SCALE_S), 0.0, 1.0);
                    o[7] = clip(timer.to_green_2_s[cell] * (0.5 / TIME_SCALE_S), 0.0, 1.0);
                }
                o[37] = if link >= 0 {
                    timer.green_share[safe_link]
                } else {
                    1.0
                };
                if known {
                    i64::from(timer.codes[cell])
                } else {
                    0
                }
            }
            None => {
                o[37] = 1.0;
                0
            }
        };
        o[one_hot("signal state", 2, code, 3)?] = 1.0;
        o[one_hot("role", 8, role, 3)?] = 1.0;
        let lanes = state.lane_count[ego];
        let lane_index = state.lane_index[ego];
        o[11] = lane_index as f64 / (lanes - 1).max(1) as f64;
        o[one_hot("turn", 12, controlled.turn[row].clamp(0, 2), 3)?] = 1.0;
        neighbours.features(state, ego, limit, o);
        o[33] = f64::from(u8::from(lane_index + 1 < lanes));
        o[34] = f64::from(u8::from(lane_index > 0));
        o[35] = clip(lanes as f64 * (1.0 / 6.0), 0.0, 1.0);
        o[36] = clip(
            controlled.approach_length_m[row] * (1.0 / LANE_LENGTH_SCALE_M),
            0.0,
            1.0,
        );
        o[38] = cycle;
        o[39] = clip(limit * (1.0 / 30.0), 0.0, 1.5);
        o[40] = penetration;
        out.extend(scratch.iter().map(|&value| value as f32));
    }
    Ok(out)
}

/// Column of a one-hot feature group (of the quantity `parameter`) starting at `first` with
/// `size` members.
pub fn one_hot(
    parameter: &'static str,
    first: usize,
    value: i64,
    size: usize,
) -> Result<usize, ControlError> {
    usize::try_from(value)
        .ok()
        .filter(|&v| v < size)
        .map(|v| first + v)
        .ok_or(ControlError::OneHot {
            parameter,
            value,
            column: first,
            max: size.saturating_sub(1),
        })
}

/// Vehicles sorted by (lane, position): leaders and followers by binary search, as
/// `ObservationBuilder._neighbours` does with one stable argsort and two `searchsorted` calls.
///
/// The numpy version searches all keys `lane_key · 1e5 + position`; since positions lie in
/// [0, 1e5), each lane's keys form one contiguous block of the sorted keys, so searching only
/// the target lane's block (same keys, same comparisons) finds the same neighbour: a search
/// that leaves the block lands on another lane, which numpy then rejects.
pub struct Neighbours {
    pub order: Vec<usize>,
    pub sorted_keys: Vec<f64>,
    /// Per lane present: (lane key, first, end) range into `sorted_keys`, by lane key.
    pub blocks: Vec<(i64, usize, usize)>,
}

impl Neighbours {
    pub fn new(state: &StepState) -> Self {
        let keys: Vec<f64> = (0..state.len())
            .map(|j| state.lane_key[j] as f64 * KEY_SCALE + state.position_m[j])
            .collect();
        // Stable argsort: ties keep their input order (numpy's kind="stable").
        let mut pairs: Vec<(f64, usize)> = keys.into_iter().zip(0..).collect();
        pairs.sort_unstable_by(|a, b| {
            a.0.partial_cmp(&b.0)
                .unwrap_or(Ordering::Equal)
                .then(a.1.cmp(&b.1))
        });
        let order: Vec<usize> = pairs.iter().map(|&(_, j)| j).collect();
        let sorted_keys = pairs.iter().map(|&(key, _)| key).collect();
        let mut blocks: Vec<(i64, usize, usize)> = Vec::new();
        for (at, &j) in order.iter().enumerate() {
            match blocks.last_mut() {
                Some((lane, _, end)) if *lane == state.lane_key[j] => *end = at + 1,
                _ => blocks.push((state.lane_key[j], at, at + 1)),
            }
        }
        Self {
            order,
            sorted_keys,
            blocks,
        }
    }

    /// Speed, gap and turn signal of the leader and follower in the same, left and right lane.
    pub fn features(&self, state: &StepState, ego: usize, limit: f64, o: &mut [f64]) {
        let ego_position = state.position_m[ego];
        for (offset, column) in OFFSETS {
            let target_lane = state.lane_key[ego] + offset;
            let target_index = state.lane_index[ego] + offset;
            let valid = target_index >= 0 && target_index < state.lane_count[ego];
            let block = if valid {
                self.blocks
                    .binary_search_by(|&(lane, _, _)| lane.cmp(&target_lane))
                    .ok()
                    .map(|at| self.blocks[at])
            } else {
                None
            };
            let mut found: [Option<usize>; 2] = [None, None];
            if let Some((_, first, end)) = block {
                let query = target_lane as f64 * KEY_SCALE + ego_position;
                let keys = &self.sorted_keys[first..end];
                // searchsorted side="right" (first key > query) and side="left" minus one.
                let ahead = keys.partition_point(|&key| key <= query);
                let behind = keys.partition_point(|&key| key < query);
                found = [
                    (ahead < keys.len()).then(|| self.order[first + ahead]),
                    (behind > 0).then(|| self.order[first + behind - 1]),
                ];
            }
            for (slot, (other, leader)) in found.into_iter().zip([true, false]).enumerate() {
                let (mut speed, mut gap, mut signal) = (0.0, 1.0, 0.0);
                if let Some(other) = other {
                    let distance = if leader {
                        state.position_m[other] - state.length_m[other] - ego_position
                    } else {
                        (ego_position - state.length_m[ego]) - state.position_m[other]
                    };
                    if distance < GAP_CAP_M {
                        speed = clip(state.speed_mps[other] / limit, 0.0, 1.5);
                        gap = clip(distance * (1.0 / GAP_CAP_M), 0.0, 1.0);
                        let bits = state.signals[other];
                        signal = (bits & 1) as f64 - ((bits & 2) >> 1) as f64;
                    }
                }
                let first = column + 3 * slot;
                o[first] = speed;
                o[first + 1] = gap;
                o[first + 2] = signal;
            }
        }
    }
}

/// The controlled vehicles of the last observation, as `Simulation._apply` needs them.
#[derive(Clone, Debug, Default)]
pub struct LastControlled {
    pub speed_mps: Vec<f64>,
    pub speed_limit_mps: Vec<f64>,
    pub lane_count: Vec<i64>,
    pub role: Vec<i64>,
    pub signals: Vec<i64>,
    pub turn: Vec<i64>,
}

/// Target speed and release flag per vehicle, and the (position, blinker direction) pairs that
/// need SUMO's lane-change state.
type Commands = (Vec<f64>, Vec<bool>, Vec<(usize, i32)>);

/// Target speeds and hand-overs (`Simulation._apply`'s arithmetic).
///
/// Returns per vehicle the target speed `clip(v + clip(a, low, high)·dt, 0, limit)`, whether it
/// is released to SUMO (no finite acceleration, or LC2013's blinker shows a lane-change wish),
/// and the positions whose blinker points toward their own turn with the blinker's direction
/// (+1 left, −1 right): those need SUMO's lane-change state to decide.
///
/// Errors: `accelerations` not one per vehicle of `last`, or `last`'s columns of unequal length.
pub fn commands(
    last: &LastControlled,
    accelerations: &[f64],
    low: f64,
    high: f64,
    step_s: f64,
) -> Result<Commands, ControlError> {
    let count = accelerations.len();
    let vehicles = "the controlled vehicles of the last observation";
    for (parameter, rows) in [
        ("accelerations", count),
        ("speed_limit_mps", last.speed_limit_mps.len()),
        ("lane_count", last.lane_count.len()),
        ("role", last.role.len()),
        ("signals", last.signals.len()),
        ("turn", last.turn.len()),
    ] {
        check_rows(parameter, rows, vehicles, last.speed_mps.len())?;
    }
    let mut targets = Vec::with_capacity(count);
    let mut release = Vec::with_capacity(count);
    let mut ambiguous = Vec::new();
    for (k, &value) in accelerations.iter().enumerate() {
        let finite = value.is_finite();
        let acceleration = minimum(maximum(if finite { value } else { 0.0 }, low), high);
        targets.push(minimum(
            maximum(last.speed_mps[k] + acceleration * step_s, 0.0),
            last.speed_limit_mps[k],
        ));
        let left = last.signals[k] & 2 != 0;
        let right = last.signals[k] & 1 != 0;
        let changeable = last.lane_count[k] > 1 && last.role[k] != ROLE_JUNCTION && (left || right);
        let turn_side =
            (left && last.turn[k] == TURN_LEFT) || (right && last.turn[k] == TURN_RIGHT);
        if changeable && turn_side && finite {
            ambiguous.push((k, if left { 1 } else { -1 }));
        }
        release.push(!finite || (changeable && !turn_side));
    }
    Ok((targets, release, ambiguous))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(lane_key: &[i64], position_m: &[f64], speed_mps: &[f64]) -> StepState {
        let n = lane_key.len();
        StepState {
            index: (0..n as i64).collect(),
            speed_mps: speed_mps.to_vec(),
            position_m: position_m.to_vec(),
            length_m: vec![5.0; n],
            lane_key: lane_key.to_vec(),
            lane_index: lane_key.iter().map(|key| key % 16).collect(),
            lane_count: vec![2; n],
            role: vec![ROLE_APPROACH; n],
            distance_to_stop_m: position_m.iter().map(|p| 200.0 - p).collect(),
            signals: vec![0; n],
            speed_limit_mps: vec![10.0; n],
        }
    }

    #[test]
    fn neighbours_in_same_and_left_lane() {
        // Ego on lane 0 at 50 m; leader 30 m ahead on lane 0; a car on lane 1 at 60 m.
        let state = state(&[0, 0, 1], &[50.0, 80.0, 60.0], &[5.0, 10.0, 8.0]);
        let positions = [0];
        let controlled = Controlled {
            positions: &positions,
            link: &[-1],
            turn: &[1],
            approach_length_m: &[200.0],
        };
        let out = build_observations(&state, &controlled, 0.0, &Timer::default(), 1.0)
            .unwrap_or_default();
        assert_eq!(out.len(), OBSERVATION_SIZE);
        assert_eq!(out[15], 1.0); // same-lane leader speed 10 / 10
        assert!((out[16] - 0.25).abs() < 1e-12); // gap 80 − 5 − 50 = 25 m
        assert_eq!(out[19], 1.0); // no same-lane follower: gap 1
        assert!((out[21] - 0.8).abs() < 1e-12); // left leader speed 8 / 10
        assert!((out[22] - 0.05).abs() < 1e-12); // gap 60 − 5 − 50 = 5 m
        assert_eq!(out[28], 1.0); // no right lane
        assert_eq!((out[33], out[34]), (1.0, 0.0));
        assert_eq!(out[37], 1.0); // unknown link: green share 1
    }

    #[test]
    fn commands_clip_and_release() {
        let last = LastControlled {
            speed_mps: vec![5.0, 13.0, 4.0],
            speed_limit_mps: vec![13.9; 3],
            lane_count: vec![2; 3],
            role: vec![ROLE_APPROACH; 3],
            signals: vec![0, 0, 2],
            turn: vec![1, 1, TURN_LEFT],
        };
        let (targets, release, ambiguous) =
            commands(&last, &[-10.0, 5.0, f64::NAN], -3.0, 2.0, 0.5).unwrap_or_default();
        assert_eq!(targets[..2], [3.5, 13.9]);
        assert_eq!(release, [false, false, true]);
        assert!(ambiguous.is_empty()); // a released vehicle needs no lane-change query
        let error = commands(&last, &[0.0; 2], -3.0, 2.0, 0.5).map_err(|error| error.to_string());
        assert_eq!(
            error,
            Err(
                "`accelerations` has 2 rows, the controlled vehicles of the last observation has 3"
                    .to_string()
            )
        );
    }

    #[test]
    fn bad_inputs_are_typed_errors_naming_the_parameter() {
        let state = state(&[0, 0], &[50.0, 80.0], &[5.0, 10.0]);
        let positions = [0];
        let mut controlled = Controlled {
            positions: &positions,
            link: &[3],
            turn: &[1],
            approach_length_m: &[200.0],
        };
        let timer = Timer {
            links: 2,
            grid_size: 2,
            resolution_s: 0.5,
            cycle_s: 1.0,
            codes: vec![0; 4],
            time_left_s: vec![1.0; 4],
            to_green_1_s: vec![0.0; 4],
            to_green_2_s: vec![1.0; 4],
            green_share: vec![0.5; 2],
        };
        assert_eq!(timer.validate(), Ok(()));
        assert_eq!(
            build_observations(&state, &controlled, 0.0, &timer, 1.0),
            Err(ControlError::SignalLink { link: 3, links: 2 })
        );
        controlled.link = &[0, 1];
        assert_eq!(
            build_observations(&state, &controlled, 0.0, &timer, 1.0),
            Err(ControlError::Length {
                parameter: "link",
                rows: 2,
                reference: "`positions`",
                expected: 1
            })
        );
        let mut bad_state = state.clone();
        bad_state.role[0] = 5;
        controlled.link = &[-1];
        let error = build_observations(&bad_state, &controlled, 0.0, &timer, 1.0)
            .map_err(|error| error.to_string());
        assert_eq!(
            error,
            Err("`role` value `5` (observation column 8) is outside 0–2".to_string())
        );
        let short = Timer {
            time_left_s: vec![1.0; 3],
            ..timer.clone()
        };
        assert!(matches!(
            short.validate(),
            Err(ControlError::Length {
                parameter: "time_left_s",
                ..
            })
        ));
        let no_grid = Timer {
            resolution_s: 0.0,
            ..timer
        };
        assert!(matches!(
            no_grid.validate(),
            Err(ControlError::Setting {
                parameter: "resolution_s",
                ..
            })
        ));
    }

    #[test]
    fn timer_row_rounds_half_to_even() {
        let timer = Timer {
            grid_size: 180,
            resolution_s: 0.5,
            ..Timer::default()
        };
        assert_eq!(timer.row(0.25), 0);
        assert_eq!(timer.row(0.75), 2);
        assert_eq!(timer.row(90.0), 0);
    }
}
