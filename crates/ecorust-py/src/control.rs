//! Per-step state and observation kernel used by `ecorust.sumo.Simulation` (private API).
//!
//! Per simulation step, `select` keeps the vehicles on the modeled approaches (from libsumo's
//! vehicle ids and lane ids), `observe` turns their speeds, positions and signals into the state
//! arrays and the 41-feature observation matrix of the controlled ones, and `commands` turns the
//! controller's accelerations into target speeds and lane-change hand-overs. All three follow the
//! numpy reference (`ecorust.control.observation.ObservationBuilder` and `Simulation`'s state
//! reading) operation for operation, in the same floating-point order, so the results are
//! bit-identical (tested against recorded runs). The kernel exists because at ~70 vehicles per
//! step numpy's per-call overhead, not arithmetic, was the cost of the control loop (issue 5).
//!
//! Layout: the arithmetic (`StepState`, `Timer`, `build_observations`, `commands`) is plain
//! Rust with no PyO3, ready to move into a core crate (`ecorust-control`); the `#[pyclass]`
//! only extracts libsumo's values and converts the outputs. The GIL is kept:
//! a step is a few microseconds of work, less than releasing and re-taking it.

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::exceptions::{PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use std::cmp::Ordering;

/// Length of one observation vector (`ecorust.control.observation.OBSERVATION_SIZE`).
const OBSERVATION_SIZE: usize = 41;
const ROLE_APPROACH: i64 = 0;
const ROLE_JUNCTION: i64 = 1;
const GAP_CAP_M: f64 = 100.0;
const LANE_LENGTH_SCALE_M: f64 = 750.0;
const TIME_SCALE_S: f64 = 120.0;
/// Sort key of a vehicle: `lane_key * KEY_SCALE + position` (lane positions are < 1e4 m).
const KEY_SCALE: f64 = 1.0e5;
const TURN_LEFT: i64 = 0;
const TURN_RIGHT: i64 = 2;
/// Lane offsets searched for neighbours, with the first observation column of their leader
/// features: same lane 15, left (+1) 21, right (−1) 27; followers 3 columns further.
const OFFSETS: [(i64, usize); 3] = [(0, 15), (1, 21), (-1, 27)];

/// `numpy.maximum` (NaN propagates; ties keep the first argument).
fn maximum(a: f64, b: f64) -> f64 {
    if a >= b || a.is_nan() {
        a
    } else {
        b
    }
}

/// `numpy.minimum` (NaN propagates; ties keep the first argument).
fn minimum(a: f64, b: f64) -> f64 {
    if a <= b || a.is_nan() {
        a
    } else {
        b
    }
}

/// `ecorust.control.observation._clip`: `minimum(maximum(value, low), high)`.
fn clip(value: f64, low: f64, high: f64) -> f64 {
    minimum(maximum(value, low), high)
}

/// One row of the lane table: code (`edge_code * 16 + index`), index, lane count, role
/// (−1 = off the modeled approaches), distance from the lane start to the stop line, speed limit.
#[derive(Clone, Copy, Debug)]
struct LaneEntry {
    key: i64,
    index: i64,
    count: i64,
    role: i64,
    tail_m: f64,
    speed_mps: f64,
}

const OFF_NETWORK: LaneEntry = LaneEntry {
    key: -1,
    index: 0,
    count: 0,
    role: -1,
    tail_m: 0.0,
    speed_mps: 0.0,
};

/// Per-link signal timing tabulated over one cycle (`SignalTimer`'s tables, row-major).
#[derive(Clone, Debug, Default)]
struct Timer {
    links: usize,
    grid_size: usize,
    resolution_s: f64,
    cycle_s: f64,
    codes: Vec<i8>,
    time_left_s: Vec<f64>,
    to_green_1_s: Vec<f64>,
    to_green_2_s: Vec<f64>,
    green_share: Vec<f64>,
}

impl Timer {
    /// `SignalTimer.row`: `int(round(position / resolution)) % grid_size` (ties to even).
    fn row(&self, cycle_position_s: f64) -> usize {
        let rounded = (cycle_position_s / self.resolution_s).round_ties_even() as i64;
        rounded.rem_euclid(self.grid_size.max(1) as i64) as usize
    }
}

/// State of the vehicles on the modeled approaches at one step (`StepArrays`).
#[derive(Clone, Debug, Default)]
struct StepState {
    index: Vec<i64>,
    speed_mps: Vec<f64>,
    position_m: Vec<f64>,
    length_m: Vec<f64>,
    lane_key: Vec<i64>,
    lane_index: Vec<i64>,
    lane_count: Vec<i64>,
    role: Vec<i64>,
    distance_to_stop_m: Vec<f64>,
    signals: Vec<i64>,
    speed_limit_mps: Vec<f64>,
}

impl StepState {
    fn len(&self) -> usize {
        self.index.len()
    }
}

/// Inputs of the observation of one controlled vehicle beyond the step state.
struct Controlled<'a> {
    positions: &'a [usize],
    link: &'a [i64],
    turn: &'a [i64],
    approach_length_m: &'a [f64],
}

/// `ObservationBuilder.build`: the `(controlled, OBSERVATION_SIZE)` matrix, row-major; computed
/// in f64 and rounded to f32 at the end, as numpy's `astype(np.float32)`.
fn build_observations(
    state: &StepState,
    controlled: &Controlled<'_>,
    cycle_position_s: f64,
    timer: &Timer,
    penetration: f64,
) -> Result<Vec<f32>, String> {
    let count = controlled.positions.len();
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
                    return Err(format!(
                        "signal link `{link}` is outside the program's {} links",
                        timer.links
                    ));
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
        o[one_hot(2, code, 3)?] = 1.0;
        o[one_hot(8, role, 3)?] = 1.0;
        let lanes = state.lane_count[ego];
        let lane_index = state.lane_index[ego];
        o[11] = lane_index as f64 / (lanes - 1).max(1) as f64;
        o[one_hot(12, controlled.turn[row].clamp(0, 2), 3)?] = 1.0;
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

/// Column of a one-hot feature group starting at `first` with `size` members.
fn one_hot(first: usize, value: i64, size: usize) -> Result<usize, String> {
    usize::try_from(value)
        .ok()
        .filter(|&v| v < size)
        .map(|v| first + v)
        .ok_or_else(|| {
            format!(
                "one-hot value `{value}` at column {first} is outside 0–{}",
                size - 1
            )
        })
}

/// Vehicles sorted by (lane, position): leaders and followers by binary search, as
/// `ObservationBuilder._neighbours` does with one stable argsort and two `searchsorted` calls.
///
/// The numpy version searches all keys `lane_key · 1e5 + position`; since positions lie in
/// [0, 1e5), each lane's keys form one contiguous block of the sorted keys, so searching only
/// the target lane's block (same keys, same comparisons) finds the same neighbour: a search
/// that leaves the block lands on another lane, which numpy then rejects.
struct Neighbours {
    order: Vec<usize>,
    sorted_keys: Vec<f64>,
    /// Per lane present: (lane key, first, end) range into `sorted_keys`, by lane key.
    blocks: Vec<(i64, usize, usize)>,
}

impl Neighbours {
    fn new(state: &StepState) -> Self {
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
    fn features(&self, state: &StepState, ego: usize, limit: f64, o: &mut [f64]) {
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
struct LastControlled {
    speed_mps: Vec<f64>,
    speed_limit_mps: Vec<f64>,
    lane_count: Vec<i64>,
    role: Vec<i64>,
    signals: Vec<i64>,
    turn: Vec<i64>,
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
fn commands(
    last: &LastControlled,
    accelerations: &[f64],
    low: f64,
    high: f64,
    step_s: f64,
) -> Commands {
    let count = accelerations.len();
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
    (targets, release, ambiguous)
}

/// Flat row-major copy of a 2-D array (`numpy` C order).
fn flat2<T: numpy::Element + Copy>(array: &PyReadonlyArray2<'_, T>) -> Vec<T> {
    array.as_array().iter().copied().collect()
}

/// The per-step kernel: lane and link tables of one network, vehicle attributes of one run.
///
/// Private API of `ecorust.sumo.Simulation`; see the module documentation.
#[pyclass(name = "ObservationKernel", module = "ecorust._core")]
struct ObservationKernel {
    /// Lane id → row of `lanes` (a Python dict: looked up with the very string objects libsumo
    /// returns, no UTF-8 copies). Junction lanes are added on first sight.
    lane_rows: Py<PyDict>,
    lanes: Vec<LaneEntry>,
    next_edge_code: i64,
    /// `(edge codes, 16 lanes, destination legs)` signal link table, row-major.
    link_table: Vec<i64>,
    link_shape: [usize; 3],
    vehicle_rows: Option<Py<PyDict>>,
    eco: Vec<bool>,
    turn: Vec<i64>,
    destination: Vec<i64>,
    length_m: Vec<f64>,
    origin_speed_mps: Vec<f64>,
    origin_length_m: Vec<f64>,
    timer: Timer,
    penetration: f64,
    last: LastControlled,
    /// Vehicles of the last `select`: (lane row, demand row), and their ids.
    selected: Vec<(usize, usize)>,
    selected_ids: Option<Py<PyList>>,
    /// Ids of the controlled vehicles of the last `observe` (rows of `last`).
    last_ids: Option<Py<PyList>>,
}

impl ObservationKernel {
    /// Row of a lane id, adding a junction (`:TL_…`) or off-network lane on first sight.
    fn lane_row(&mut self, py: Python<'_>, lane: &Bound<'_, PyAny>) -> PyResult<usize> {
        let rows = self.lane_rows.bind(py);
        if let Some(row) = rows.get_item(lane)? {
            return row.extract::<usize>();
        }
        let name = lane.cast::<PyString>()?.to_cow()?;
        let entry = if name.starts_with(":TL_") {
            let code = self.next_edge_code;
            self.next_edge_code += 1;
            LaneEntry {
                key: code * 16,
                index: 0,
                count: 1,
                role: ROLE_JUNCTION,
                tail_m: 0.0,
                speed_mps: 0.0,
            }
        } else {
            OFF_NETWORK
        };
        self.lanes.push(entry);
        let row = self.lanes.len() - 1;
        rows.set_item(lane, row)?;
        Ok(row)
    }

    fn link(&self, edge_code: i64, lane_index: i64, destination: i64) -> PyResult<i64> {
        let [codes, lanes, legs] = self.link_shape;
        let checked = |value: i64, size: usize| usize::try_from(value).ok().filter(|&v| v < size);
        match (checked(edge_code, codes), checked(lane_index, lanes), checked(destination, legs)) {
            (Some(code), Some(lane), Some(leg)) => Ok(self.link_table[(code * lanes + lane) * legs + leg]),
            _ => Err(PyValueError::new_err(format!(
                "link table has no entry for edge code `{edge_code}`, lane `{lane_index}`, destination `{destination}`"
            ))),
        }
    }
}

#[pymethods]
impl ObservationKernel {
    /// Tables of one network: modeled lanes (ids, `(n, 4)` int key/index/count/role, `(n, 2)`
    /// float tail/speed limit), the first free edge code and the signal link table.
    #[new]
    #[pyo3(signature = (lane_ids, lane_ints, lane_floats, next_edge_code, link_table))]
    fn new(
        py: Python<'_>,
        lane_ids: Vec<Bound<'_, PyString>>,
        lane_ints: PyReadonlyArray2<'_, i64>,
        lane_floats: PyReadonlyArray2<'_, f64>,
        next_edge_code: i64,
        link_table: PyReadonlyArray3<'_, i64>,
    ) -> PyResult<Self> {
        let ints = lane_ints.as_array();
        let floats = lane_floats.as_array();
        if ints.shape() != [lane_ids.len(), 4] || floats.shape() != [lane_ids.len(), 2] {
            return Err(PyValueError::new_err(format!(
                "lane tables must be ({0}, 4) and ({0}, 2), got {1:?} and {2:?}",
                lane_ids.len(),
                ints.shape(),
                floats.shape()
            )));
        }
        let rows = PyDict::new(py);
        let mut lanes = vec![OFF_NETWORK];
        for (row, lane) in lane_ids.iter().enumerate() {
            lanes.push(LaneEntry {
                key: ints[[row, 0]],
                index: ints[[row, 1]],
                count: ints[[row, 2]],
                role: ints[[row, 3]],
                tail_m: floats[[row, 0]],
                speed_mps: floats[[row, 1]],
            });
            rows.set_item(lane, row + 1)?;
        }
        let shape = link_table.as_array().shape().to_vec();
        Ok(Self {
            lane_rows: rows.unbind(),
            lanes,
            next_edge_code,
            link_table: link_table.as_array().iter().copied().collect(),
            link_shape: [shape[0], shape[1], shape[2]],
            vehicle_rows: None,
            eco: Vec::new(),
            turn: Vec::new(),
            destination: Vec::new(),
            length_m: Vec::new(),
            origin_speed_mps: Vec::new(),
            origin_length_m: Vec::new(),
            timer: Timer::default(),
            penetration: 0.0,
            last: LastControlled::default(),
            selected: Vec::new(),
            selected_ids: None,
            last_ids: None,
        })
    }

    /// Vehicles (id → demand row, and per row: eco-driving flag, turn code, destination leg
    /// code, length, origin speed limit, origin approach length) and the signal tables of one run.
    #[pyo3(signature = (
        vehicle_rows, eco, turn, destination, length_m, origin_speed_mps, origin_length_m,
        codes, time_left_s, to_green_1_s, to_green_2_s, green_share, cycle_s, resolution_s,
        grid_size, penetration
    ))]
    #[allow(clippy::too_many_arguments)]
    fn set_run(
        &mut self,
        vehicle_rows: Bound<'_, PyDict>,
        eco: PyReadonlyArray1<'_, bool>,
        turn: PyReadonlyArray1<'_, i64>,
        destination: PyReadonlyArray1<'_, i64>,
        length_m: PyReadonlyArray1<'_, f64>,
        origin_speed_mps: PyReadonlyArray1<'_, f64>,
        origin_length_m: PyReadonlyArray1<'_, f64>,
        codes: PyReadonlyArray2<'_, i8>,
        time_left_s: PyReadonlyArray2<'_, f64>,
        to_green_1_s: PyReadonlyArray2<'_, f64>,
        to_green_2_s: PyReadonlyArray2<'_, f64>,
        green_share: PyReadonlyArray1<'_, f64>,
        cycle_s: f64,
        resolution_s: f64,
        grid_size: usize,
        penetration: f64,
    ) -> PyResult<()> {
        let vehicles = eco.len()?;
        for (name, size) in [
            ("turn", turn.len()?),
            ("destination", destination.len()?),
            ("length_m", length_m.len()?),
            ("origin_speed_mps", origin_speed_mps.len()?),
            ("origin_length_m", origin_length_m.len()?),
        ] {
            if size != vehicles {
                return Err(PyValueError::new_err(format!(
                    "`{name}` has {size} rows, `eco` has {vehicles}"
                )));
            }
        }
        self.vehicle_rows = Some(vehicle_rows.unbind());
        self.eco = eco.as_array().to_vec();
        self.turn = turn.as_array().to_vec();
        self.destination = destination.as_array().to_vec();
        self.length_m = length_m.as_array().to_vec();
        self.origin_speed_mps = origin_speed_mps.as_array().to_vec();
        self.origin_length_m = origin_length_m.as_array().to_vec();
        let links = codes.as_array().shape()[1];
        self.timer = Timer {
            links,
            grid_size,
            resolution_s,
            cycle_s,
            codes: flat2(&codes),
            time_left_s: flat2(&time_left_s),
            to_green_1_s: flat2(&to_green_1_s),
            to_green_2_s: flat2(&to_green_2_s),
            green_share: green_share.as_array().to_vec(),
        };
        self.penetration = penetration;
        self.last = LastControlled::default();
        self.last_ids = None;
        Ok(())
    }

    /// First half of a step: the vehicles (of `ids`, with their lane ids `lanes`) that are on
    /// the modeled approaches, in the order given; the kernel keeps them for `observe`.
    fn select<'py>(
        &mut self,
        py: Python<'py>,
        ids: Vec<Bound<'py, PyAny>>,
        lanes: Vec<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyList>> {
        if ids.len() != lanes.len() {
            return Err(PyValueError::new_err(format!(
                "got {} vehicle ids and {} lane ids",
                ids.len(),
                lanes.len()
            )));
        }
        let vehicle_rows = self
            .vehicle_rows
            .as_ref()
            .ok_or_else(|| PyValueError::new_err("ObservationKernel.set_run was not called"))?
            .clone_ref(py);
        let vehicle_rows = vehicle_rows.bind(py);
        self.selected.clear();
        let mut kept = Vec::with_capacity(ids.len());
        for (vehicle, lane) in ids.into_iter().zip(&lanes) {
            let lane_row = self.lane_row(py, lane)?;
            if self.lanes[lane_row].role < 0 {
                continue;
            }
            let row: usize = vehicle_rows
                .get_item(&vehicle)?
                .ok_or_else(|| {
                    PyKeyError::new_err(format!("vehicle `{vehicle}` is not in the demand table"))
                })?
                .extract()?;
            if row >= self.eco.len() {
                return Err(PyValueError::new_err(format!(
                    "demand row `{row}` of vehicle `{vehicle}` is out of range"
                )));
            }
            self.selected.push((lane_row, row));
            kept.push(vehicle);
        }
        let kept = PyList::new(py, kept)?;
        self.selected_ids = Some(kept.clone().unbind());
        Ok(kept)
    }

    /// Second half of a step: state arrays of the selected vehicles (given their speeds, lane
    /// positions and signal bits, in the order of `select`) and the observations of the
    /// controlled ones.
    ///
    /// Returns `(ids, ints, floats, controlled, controlled_ids, values)`: `ints` rows index,
    /// lane_key, lane_index, lane_count, role, signals; `floats` rows speed, position, length,
    /// distance to the stop line, speed limit; `controlled` positions into `ids`; `values`
    /// `(len(controlled), 41)` float32.
    fn observe<'py>(
        &mut self,
        py: Python<'py>,
        speed_mps: Vec<f64>,
        position_m: Vec<f64>,
        signals: Vec<i64>,
        cycle_position_s: f64,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let selected = std::mem::take(&mut self.selected);
        let ids = match self.selected_ids.take() {
            Some(ids) => ids.into_bound(py),
            None => PyList::empty(py),
        };
        if [speed_mps.len(), position_m.len(), signals.len(), ids.len()] != [selected.len(); 4] {
            return Err(PyValueError::new_err(format!(
                "observe needs one speed, position and signal per selected vehicle ({}), got {}, {}, {}",
                selected.len(),
                speed_mps.len(),
                position_m.len(),
                signals.len()
            )));
        }
        let mut state = StepState::default();
        for (k, &(lane_row, row)) in selected.iter().enumerate() {
            let entry = self.lanes[lane_row];
            let position = position_m[k];
            state.index.push(row as i64);
            state.speed_mps.push(speed_mps[k]);
            state.position_m.push(position);
            state.length_m.push(self.length_m[row]);
            state.lane_key.push(entry.key);
            state.lane_index.push(entry.index);
            state.lane_count.push(entry.count);
            state.role.push(entry.role);
            state
                .distance_to_stop_m
                .push(if entry.role == ROLE_APPROACH {
                    maximum(entry.tail_m - position, 0.0)
                } else {
                    0.0
                });
            state.signals.push(signals[k]);
            // Inside the junction the limit is that of the approach the vehicle came from.
            state.speed_limit_mps.push(if entry.role == ROLE_JUNCTION {
                self.origin_speed_mps[row]
            } else {
                entry.speed_mps
            });
        }
        let positions: Vec<usize> = (0..state.len())
            .filter(|&i| self.eco[state.index[i] as usize])
            .collect();
        let mut link = Vec::with_capacity(positions.len());
        let mut turn = Vec::with_capacity(positions.len());
        let mut approach_length_m = Vec::with_capacity(positions.len());
        let mut last = LastControlled::default();
        for &i in &positions {
            let row = state.index[i] as usize;
            link.push(if state.role[i] == ROLE_APPROACH {
                self.link(
                    state.lane_key[i].div_euclid(16),
                    state.lane_index[i],
                    self.destination[row],
                )?
            } else {
                -1
            });
            turn.push(self.turn[row]);
            approach_length_m.push(self.origin_length_m[row]);
            last.speed_mps.push(state.speed_mps[i]);
            last.speed_limit_mps.push(state.speed_limit_mps[i]);
            last.lane_count.push(state.lane_count[i]);
            last.role.push(state.role[i]);
            last.signals.push(state.signals[i]);
            last.turn.push(self.turn[row]);
        }
        let controlled = Controlled {
            positions: &positions,
            link: &link,
            turn: &turn,
            approach_length_m: &approach_length_m,
        };
        let values = build_observations(
            &state,
            &controlled,
            cycle_position_s,
            &self.timer,
            self.penetration,
        )
        .map_err(PyValueError::new_err)?;
        self.last = last;
        let count = state.len();
        let mut ints = Vec::with_capacity(6 * count);
        for column in [
            &state.index,
            &state.lane_key,
            &state.lane_index,
            &state.lane_count,
            &state.role,
            &state.signals,
        ] {
            ints.extend_from_slice(column);
        }
        let mut floats = Vec::with_capacity(5 * count);
        for column in [
            &state.speed_mps,
            &state.position_m,
            &state.length_m,
            &state.distance_to_stop_m,
            &state.speed_limit_mps,
        ] {
            floats.extend_from_slice(column);
        }
        let shape_error =
            |error: numpy::ndarray::ShapeError| PyValueError::new_err(error.to_string());
        let ints = Array2::from_shape_vec((6, count), ints)
            .map_err(shape_error)?
            .into_pyarray(py);
        let floats = Array2::from_shape_vec((5, count), floats)
            .map_err(shape_error)?
            .into_pyarray(py);
        let values: Bound<'py, PyArray2<f32>> =
            Array2::from_shape_vec((positions.len(), OBSERVATION_SIZE), values)
                .map_err(shape_error)?
                .into_pyarray(py);
        let controlled_ids = PyList::new(
            py,
            positions
                .iter()
                .map(|&i| ids.get_item(i))
                .collect::<PyResult<Vec<_>>>()?,
        )?;
        self.last_ids = Some(controlled_ids.clone().unbind());
        let controlled: Bound<'py, PyArray1<i64>> =
            PyArray1::from_vec(py, positions.iter().map(|&i| i as i64).collect());
        PyTuple::new(
            py,
            [
                ids.into_any(),
                ints.into_any(),
                floats.into_any(),
                controlled.into_any(),
                controlled_ids.into_any(),
                values.into_any(),
            ],
        )
    }

    /// The controls of the last observation's vehicles, given their accelerations (m/s²,
    /// NaN = leave to SUMO) and the comfort bounds.
    ///
    /// Returns `(commanded ids, their target speeds, released ids, ambiguous)`; `ambiguous`
    /// holds `(id, blinker direction, target speed)` of the vehicles whose blinker points
    /// toward their own turn: the caller asks SUMO's lane-change state and releases or commands
    /// them.
    #[allow(clippy::type_complexity)]
    fn commands<'py>(
        &self,
        py: Python<'py>,
        accelerations: PyReadonlyArray1<'py, f64>,
        low: f64,
        high: f64,
        step_s: f64,
    ) -> PyResult<(
        Bound<'py, PyList>,
        Vec<f64>,
        Bound<'py, PyList>,
        Vec<(Bound<'py, PyAny>, i32, f64)>,
    )> {
        let accelerations = accelerations.as_array().to_vec();
        let ids = match &self.last_ids {
            Some(ids) => ids.bind(py).clone(),
            None => PyList::empty(py),
        };
        if accelerations.len() != self.last.speed_mps.len() || ids.len() != accelerations.len() {
            return Err(PyValueError::new_err(format!(
                "got {} accelerations for {} controlled vehicles",
                accelerations.len(),
                self.last.speed_mps.len()
            )));
        }
        let (targets, release, ambiguous) = commands(&self.last, &accelerations, low, high, step_s);
        let mut pending = vec![false; targets.len()];
        let mut questions = Vec::with_capacity(ambiguous.len());
        for &(k, direction) in &ambiguous {
            pending[k] = true;
            questions.push((ids.get_item(k)?, direction, targets[k]));
        }
        let commanded = PyList::empty(py);
        let released = PyList::empty(py);
        let mut commanded_targets = Vec::with_capacity(targets.len());
        for (k, target) in targets.into_iter().enumerate() {
            if pending[k] {
                continue;
            }
            if release[k] {
                released.append(ids.get_item(k)?)?;
            } else {
                commanded.append(ids.get_item(k)?)?;
                commanded_targets.push(target);
            }
        }
        Ok((commanded, commanded_targets, released, questions))
    }
}

/// Register the kernel class on `ecorust._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ObservationKernel>()?;
    Ok(())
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
            commands(&last, &[-10.0, 5.0, f64::NAN], -3.0, 2.0, 0.5);
        assert_eq!(targets[..2], [3.5, 13.9]);
        assert_eq!(release, [false, false, true]);
        assert!(ambiguous.is_empty()); // a released vehicle needs no lane-change query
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
