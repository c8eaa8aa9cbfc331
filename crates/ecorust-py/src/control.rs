//! Per-step state and observation kernel used by `ecorust.sumo.Simulation` (private API).
//!
//! Per simulation step, `select` keeps the vehicles on the modeled approaches (from libsumo's
//! vehicle ids and lane ids), `observe` turns their speeds, positions and signals into the state
//! arrays and the 41-feature observation matrix of the controlled ones, and `commands` turns the
//! controller's accelerations into target speeds and lane-change hand-overs. All three follow the
//! numpy reference (`ecorust.control.observation.ObservationBuilder` and the numpy state
//! reading of `tests/unit/sumo/reference_simulation.py`) operation for operation, in the same
//! floating-point order, so the results are bit-identical (tested against recorded runs). The kernel
//! exists because at ~70 vehicles per step numpy's per-call overhead, not arithmetic, was the cost
//! of the control loop (issue 5).
//!
//! Layout: the arithmetic (`StepState`, `Timer`, `build_observations`, `commands`) lives in the
//! pure-Rust core crate `ecorust-control`; the `#[pyclass]` here only extracts libsumo's values
//! and converts the outputs. The GIL is kept:
//! a step is a few microseconds of work, less than releasing and re-taking it.

use ecorust_control::*;
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};

/// A core error as its typed Python exception (through the conversion point in `errors.rs`).
fn raise(error: ControlError) -> PyErr {
    crate::errors::CoreError::from(error).into()
}

/// Flat row-major copy of a 2-D array (`numpy` C order).
fn flat2<T: numpy::Element + Copy>(array: &PyReadonlyArray2<'_, T>) -> Vec<T> {
    array.as_array().iter().copied().collect()
}

/// The per-step kernel: lane and link tables of one network, vehicle attributes of one run.
///
/// Private API of `ecorust.sumo.Simulation`; see the module documentation. Bad inputs raise
/// `DataError` (shapes, lengths, unknown vehicles or links) or `ConfigError` (settings, call
/// order) through `errors.rs`, with the parameter named.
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
            _ => Err(raise(ControlError::NoLink { edge_code, lane_index, destination })),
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
        check_shape("lane_ints", ints.shape(), &[lane_ids.len(), 4]).map_err(raise)?;
        check_shape("lane_floats", floats.shape(), &[lane_ids.len(), 2]).map_err(raise)?;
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
            check_rows(name, size, "`eco`", vehicles).map_err(raise)?;
        }
        let table_shape = codes.as_array().shape().to_vec();
        for (name, shape) in [
            ("time_left_s", time_left_s.as_array().shape()),
            ("to_green_1_s", to_green_1_s.as_array().shape()),
            ("to_green_2_s", to_green_2_s.as_array().shape()),
        ] {
            check_shape(name, shape, &table_shape).map_err(raise)?;
        }
        if !(0.0..=1.0).contains(&penetration) {
            return Err(raise(ControlError::Setting {
                parameter: "penetration",
                allowed: "a share in 0–1",
                value: penetration,
            }));
        }
        self.vehicle_rows = Some(vehicle_rows.unbind());
        self.eco = eco.as_array().to_vec();
        self.turn = turn.as_array().to_vec();
        self.destination = destination.as_array().to_vec();
        self.length_m = length_m.as_array().to_vec();
        self.origin_speed_mps = origin_speed_mps.as_array().to_vec();
        self.origin_length_m = origin_length_m.as_array().to_vec();
        let links = table_shape[1];
        let timer = Timer {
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
        timer.validate().map_err(raise)?;
        self.timer = timer;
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
        check_rows("lanes", lanes.len(), "`ids`", ids.len()).map_err(raise)?;
        let vehicle_rows = self
            .vehicle_rows
            .as_ref()
            .ok_or_else(|| raise(ControlError::NoRun { method: "select" }))?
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
                    raise(ControlError::UnknownVehicle {
                        vehicle: vehicle.to_string(),
                    })
                })?
                .extract()?;
            if row >= self.eco.len() {
                return Err(raise(ControlError::DemandRow {
                    vehicle: vehicle.to_string(),
                    row,
                    rows: self.eco.len(),
                }));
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
        let vehicles = "the vehicles of the last `select`";
        for (name, rows) in [
            ("speed_mps", speed_mps.len()),
            ("position_m", position_m.len()),
            ("signals", signals.len()),
            ("ids", ids.len()),
        ] {
            check_rows(name, rows, vehicles, selected.len()).map_err(raise)?;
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
        .map_err(raise)?;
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
        // The shapes follow from the lengths above; a failure is a bug of this kernel.
        let shape_error = |error: numpy::ndarray::ShapeError| -> PyErr {
            crate::errors::CoreError::new(
                crate::errors::Kind::Ecorust,
                format!("internal error in ObservationKernel.observe (please report): {error}"),
            )
            .into()
        };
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
        check_rows(
            "accelerations",
            accelerations.len(),
            "the controlled vehicles of the last observation",
            ids.len(),
        )
        .map_err(raise)?;
        let (targets, release, ambiguous) =
            commands(&self.last, &accelerations, low, high, step_s).map_err(raise)?;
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
    m.add_class::<Planner>()?;
    m.add_function(wrap_pyfunction!(plan_one, m)?)?;
    Ok(())
}

// ------------------------------------------------------------------------------------------
// Planner (controller `plan`)

use crate::errors::{detach, CoreError};
use ecorust_control::plan::{arrival, plan_all, plan_holds, ExitRule, Ahead, Plan, PlanInput, PlanKind, PlanSettings, QueueSettings, RateTable};
use std::collections::HashMap;

/// A plan as Python sees it: `(kind, distances (m), speeds (m/s), arrival (s), CO2 (g))`.
type PlanTuple = (i64, Vec<f64>, Vec<f64>, f64, f64);
/// A stored plan and the time (s) it was made.
type StoredPlanTuple = (i64, Vec<f64>, Vec<f64>, f64, f64, f64);
/// Per-vehicle commanded accelerations and the plan kind of each row.
type CommandArrays<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<i64>>);

fn config_error(message: String) -> PyErr {
    CoreError::from(ecorust_control::ControlError::Config(message)).into()
}

/// Planner settings from name → value (unknown names are a `ConfigError`).
fn plan_settings(settings: &HashMap<String, f64>) -> PyResult<PlanSettings> {
    let mut s = PlanSettings::default();
    for (name, &value) in settings {
        match name.as_str() {
            "speed_step" => s.speed_step = value,
            "stages" => s.stages = value as usize,
            "min_stage_m" => s.min_stage_m = value,
            "accel_min" => s.accel_min = value,
            "accel_max" => s.accel_max = value,
            "departure_stages" => s.departure_stages = value as usize,
            "departure_accel" => s.departure_accel = value,
            "time_value_g_per_s" => s.time_value_g_per_s = value,
            "time_step_s" => s.time_step_s = value,
            "slack_s" => s.slack_s = value,
            "allow_stop" => s.allow_stop = value != 0.0,
            "tau_s" => s.tau_s = value,
            "hold_s" => s.hold_s = value,
            "follower_weight" => s.follower_weight = value,
            "follower_count" => s.follower_count = value.max(0.0) as usize,
            "cooperative" => s.cooperative = value != 0.0,
            "leader_release" => s.leader_release = value != 0.0,
            "stop_penalty_g" => s.stop_penalty_g = value,
            "tube_mps" => s.tube_mps = value,
            "coarse_step" => s.coarse_step = value,
            "distance_price_g_per_s_km" => s.distance_price_g_per_s_km = value,
            "exit_dp" => s.exit_dp = value != 0.0,
            "exit_accel" => s.exit_accel = value,
            _ => return Err(config_error(format!("unknown plan setting `{name}`"))),
        }
    }
    s.validate().map_err(CoreError::from)?;
    Ok(s)
}

/// The eco-approach planner of controller `plan` (`ecorust.control.plan`): rate tables of the
/// scoring suite, settings, and the current plan of every controlled vehicle.
#[pyclass(name = "Planner", module = "ecorust._core")]
struct Planner {
    tables: Vec<RateTable>,
    settings: PlanSettings,
    queue: QueueSettings,
    replan_s: f64,
    /// Vehicle key → (plan, time it was made, the input it was made from).
    plans: HashMap<i64, (Plan, f64, PlanInput)>,
    /// Plans made since construction (diagnostics).
    planned: u64,
    /// Departures of the exit rule (`exit_dp`), per (rate table, speed limit).
    exit: ExitRule,
}

#[pymethods]
impl Planner {
    /// `tables`: `(models, speeds, accels)` g/s on the grid `speed = i · speed_step`,
    /// `accel = accel_min + j · accel_step`; `settings` and `queue`: name → value.
    #[new]
    #[pyo3(signature = (tables, speed_step, accel_min, accel_step, settings, queue, replan_s))]
    fn new(
        tables: PyReadonlyArray3<'_, f64>,
        speed_step: f64,
        accel_min: f64,
        accel_step: f64,
        settings: HashMap<String, f64>,
        queue: HashMap<String, f64>,
        replan_s: f64,
    ) -> PyResult<Self> {
        let array = tables.as_array();
        let [models, speeds, accels] = [array.shape()[0], array.shape()[1], array.shape()[2]];
        let mut built = Vec::with_capacity(models);
        for model in 0..models {
            let values: Vec<f64> = array.slice(numpy::ndarray::s![model, .., ..]).iter().copied().collect();
            built.push(RateTable::new(speed_step, accel_min, accel_step, speeds, accels, values).map_err(CoreError::from)?);
        }
        let s = plan_settings(&settings)?;
        let mut q = QueueSettings::default();
        for (name, &value) in &queue {
            match name.as_str() {
                "saturation_headway_s" => q.saturation_headway_s = value,
                "startup_s" => q.startup_s = value,
                "human_accel" => q.human_accel = value,
                "spacing_m" => q.spacing_m = value,
                "standing_mps" => q.standing_mps = value,
                "green_margin_s" => q.green_margin_s = value,
                "ego_lead_s" => q.ego_lead_s = value,
                "moving_headway_s" => q.moving_headway_s = value,
                _ => return Err(CoreError::from(ecorust_control::ControlError::Config(format!("unknown queue setting `{name}`"))).into()),
            }
        }
        if !(replan_s >= 0.0 && replan_s.is_finite()) {
            return Err(CoreError::from(ecorust_control::ControlError::Config(format!("replan_s must be ≥ 0, got {replan_s}"))).into());
        }
        Ok(Self { tables: built, settings: s, queue: q, replan_s, plans: HashMap::new(), planned: 0, exit: ExitRule::default() })
    }

    /// Accelerations of the controlled vehicles at time `now_s`, and the kind of their plans
    /// (0 free, 1 glide, 2 stop, −1 not on the approach).
    ///
    /// `lane_key`, `distance_m`, `speed_mps`: every vehicle on the incoming approaches (the
    /// queue seen by infrastructure detection). Per controlled vehicle: its key, row in those
    /// arrays (−1: not on an approach), speed, speed limit, rate table, and `(3, 2)` green
    /// windows (s from now; `inf` where unknown).
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (now_s, lane_key, distance_m, speed_mps, keys, rows, speed, limit, table, windows))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        now_s: f64,
        lane_key: PyReadonlyArray1<'_, i64>,
        distance_m: PyReadonlyArray1<'_, f64>,
        speed_mps: PyReadonlyArray1<'_, f64>,
        keys: PyReadonlyArray1<'_, i64>,
        rows: PyReadonlyArray1<'_, i64>,
        speed: PyReadonlyArray1<'_, f64>,
        limit: PyReadonlyArray1<'_, f64>,
        table: PyReadonlyArray1<'_, i64>,
        windows: PyReadonlyArray3<'_, f64>,
    ) -> PyResult<CommandArrays<'py>> {
        let lane_key = lane_key.as_slice()?.to_vec();
        let distance = distance_m.as_slice()?.to_vec();
        let lane_speed = speed_mps.as_slice()?.to_vec();
        let keys = keys.as_slice()?.to_vec();
        let rows = rows.as_slice()?.to_vec();
        let speed = speed.as_slice()?.to_vec();
        let limit = limit.as_slice()?.to_vec();
        let table = table.as_slice()?.to_vec();
        let w = windows.as_array();
        let n = keys.len();
        if lane_key.len() != distance.len() || lane_key.len() != lane_speed.len() {
            return Err(CoreError::from(ecorust_control::ControlError::Data("lane_key, distance_m and speed_mps must have equal lengths".into())).into());
        }
        if [rows.len(), speed.len(), limit.len(), table.len()].iter().any(|&l| l != n) || w.shape() != [n, 3, 2] {
            return Err(CoreError::from(ecorust_control::ControlError::Data(format!(
                "per-vehicle inputs must all have {n} rows and windows ({n}, 3, 2), got windows {:?}",
                w.shape()
            ))).into());
        }
        let window_rows: Vec<Vec<(f64, f64)>> = (0..n)
            .map(|i| (0..3).map(|k| (w[[i, k, 0]], w[[i, k, 1]])).filter(|(a, b)| a.is_finite() && b.is_finite() && b > a).collect())
            .collect();
        let mut plans = std::mem::take(&mut self.plans);
        let mut exit = std::mem::take(&mut self.exit);
        let tables = &self.tables;
        let settings = &self.settings;
        let queue = &self.queue;
        let replan_s = self.replan_s;
        let (accel, kinds, made, kept, exit_kept) = detach(py, move || -> Result<_, CoreError> {
            let lanes = lane_key.len();
            for (i, &r) in rows.iter().enumerate() {
                if r >= lanes as i64 {
                    return Err(ecorust_control::ControlError::Data(format!("row {r} of vehicle {i} is outside the {lanes} approach vehicles")).into());
                }
                if table[i] < 0 {
                    return Err(ecorust_control::ControlError::Data(format!("vehicle {i} has rate table {}", table[i])).into());
                }
            }
            let mut controlled = vec![false; lanes];
            for &r in &rows {
                if r >= 0 {
                    controlled[r as usize] = true;
                }
            }
            // With `cooperative`, the planned crossing (s from now) of each controlled vehicle
            // whose current plan glides or cruises through, from its last plan (plans made in
            // this call are not seen by the others: every vehicle plans in parallel).
            let mut planned_s = vec![f64::NAN; lanes];
            if settings.cooperative {
                for i in 0..n {
                    if rows[i] < 0 {
                        continue;
                    }
                    if let Some((plan, at, _)) = plans.get(&keys[i]) {
                        if plan.kind != PlanKind::Stop && plan.arrival_s.is_finite() {
                            planned_s[rows[i] as usize] = at + plan.arrival_s - now_s;
                        }
                    }
                }
            }
            // Whether approach vehicle `j` is ahead of the one at `row`: same lane, closer to the
            // stop line.
            let ahead_of = |j: usize, row: usize| j != row && lane_key[j] == lane_key[row] && distance[j] < distance[row];
            // Which vehicles need a new plan, and their inputs.
            let mut todo = Vec::new();
            let mut inputs = Vec::new();
            for i in 0..n {
                if rows[i] < 0 {
                    continue;
                }
                let fresh = plans.get(&keys[i]).map(|(_, at, _)| now_s - at < replan_s - 1e-9).unwrap_or(false);
                if fresh {
                    continue;
                }
                let row = rows[i] as usize;
                let ahead: Vec<Ahead> = (0..lanes)
                    .filter(|&j| ahead_of(j, row))
                    .map(|j| Ahead { planned_s: planned_s[j], ..Ahead::detected(distance[j], lane_speed[j]) })
                    .collect();
                let mut input = arrival(distance[row], speed[i], limit[i], table[i] as usize, &ahead, &window_rows[i], queue, settings);
                if settings.follower_weight > 0.0 {
                    // The human vehicles behind it in its lane, nearest first, up to the next
                    // controlled vehicle (it plans its own platoon).
                    let mut behind: Vec<usize> = (0..lanes)
                        .filter(|&j| j != row && lane_key[j] == lane_key[row] && distance[j] > distance[row])
                        .collect();
                    behind.sort_by(|&a, &b| distance[a].total_cmp(&distance[b]));
                    input.followers = behind
                        .into_iter()
                        .take_while(|j| !controlled[*j])
                        .take(settings.follower_count)
                        .map(|j| Ahead::detected(distance[j], lane_speed[j]))
                        .collect();
                }
                // Re-planning a vehicle whose situation has not changed would give its plan again.
                if let Some((plan, at, old)) = plans.get(&keys[i]) {
                    if plan_holds(plan, old, *at, &input, now_s, settings) {
                        continue;
                    }
                }
                todo.push(i);
                inputs.push(input);
            }
            let results = plan_all(&inputs, tables, settings);
            let made = results.len();
            for ((i, result), input) in todo.into_iter().zip(results).zip(inputs) {
                plans.insert(keys[i], (result?, now_s, input));
            }
            let mut accel = vec![f64::NAN; n];
            let mut kinds = vec![-1i64; n];
            for i in 0..n {
                if rows[i] < 0 {
                    accel[i] = exit.command(tables, table[i] as usize, limit[i], speed[i], settings)?;
                    continue;
                }
                if let Some((plan, at, _)) = plans.get(&keys[i]) {
                    let row = rows[i] as usize;
                    let mut elapsed = now_s - at;
                    if settings.leader_release && plan.kind == PlanKind::Stop && elapsed < plan.release_s {
                        // The vehicle directly ahead in its lane has moved off: start now.
                        let leader = (0..lanes)
                            .filter(|&j| ahead_of(j, row))
                            .max_by(|&a, &b| distance[a].total_cmp(&distance[b]));
                        if leader.is_some_and(|j| lane_speed[j] > queue.standing_mps && speed[i] <= queue.standing_mps) {
                            elapsed = f64::INFINITY;
                        }
                    }
                    accel[i] = plan.command(distance[row], speed[i], elapsed, settings);
                    kinds[i] = plan.kind.code();
                }
            }
            // Forget the vehicles that are no longer controlled.
            let live: std::collections::HashSet<i64> = keys.iter().copied().collect();
            plans.retain(|key, _| live.contains(key));
            Ok((accel, kinds, made, plans, exit))
        })?;
        self.plans = kept;
        self.exit = exit_kept;
        self.planned += made as u64;
        Ok((accel.into_pyarray(py), kinds.into_pyarray(py)))
    }

    /// Plans made since construction.
    #[getter]
    fn planned(&self) -> u64 {
        self.planned
    }

    /// Forget every plan (a new run).
    fn clear(&mut self) {
        self.plans.clear();
    }

    /// The current plan of a vehicle: `(kind, distances, speeds, arrival_s, co2_g, made_at_s)` or `None`.
    fn plan_of(&self, key: i64) -> Option<StoredPlanTuple> {
        self.plans.get(&key).map(|(p, at, _)| (p.kind.code(), p.distance_m.clone(), p.speed_mps.clone(), p.arrival_s, p.co2_g, *at))
    }
}

/// One plan with explicit inputs (tests, the offline per-vehicle optimum):
/// `(kind, distances, speeds, arrival_s, co2_g)`.
#[pyfunction]
#[pyo3(signature = (table, speed_step, accel_min, accel_step, distance_m, speed_mps, speed_limit_mps, earliest_s, latest_s, arrival_speed_cap_mps, stop_distance_m, release_s, settings))]
#[allow(clippy::too_many_arguments)]
fn plan_one(
    py: Python<'_>,
    table: PyReadonlyArray2<'_, f64>,
    speed_step: f64,
    accel_min: f64,
    accel_step: f64,
    distance_m: f64,
    speed_mps: f64,
    speed_limit_mps: f64,
    earliest_s: f64,
    latest_s: f64,
    arrival_speed_cap_mps: f64,
    stop_distance_m: f64,
    release_s: f64,
    settings: HashMap<String, f64>,
) -> PyResult<PlanTuple> {
    let shape = table.as_array().shape().to_vec();
    let values = flat2(&table);
    let planner = Planner::new_from(values, shape[0], shape[1], speed_step, accel_min, accel_step, settings)?;
    let input = ecorust_control::plan::PlanInput {
        distance_m, speed_mps, speed_limit_mps, table: 0, earliest_s, latest_s, arrival_speed_cap_mps, stop_distance_m, release_s,
        followers: Vec::new(), windows: Vec::new(),
    };
    let (tables, settings) = (planner.0, planner.1);
    let plan = detach(py, move || ecorust_control::plan::plan_vehicle(&input, &tables, &settings).map_err(CoreError::from))?;
    Ok((plan.kind.code(), plan.distance_m, plan.speed_mps, plan.arrival_s, plan.co2_g))
}

impl Planner {
    fn new_from(
        values: Vec<f64>,
        speeds: usize,
        accels: usize,
        speed_step: f64,
        accel_min: f64,
        accel_step: f64,
        settings: HashMap<String, f64>,
    ) -> PyResult<(Vec<RateTable>, PlanSettings)> {
        let table = RateTable::new(speed_step, accel_min, accel_step, speeds, accels, values).map_err(CoreError::from)?;
        let s = plan_settings(&settings)?;
        Ok((vec![table], s))
    }
}
