//! Model-based eco-approach planning (controller `plan`): arrival windows and minimum-CO2 speed
//! profiles by dynamic programming against the scoring suite's own rates.
//!
//! Per controlled vehicle on an incoming approach:
//!
//! 1. **Arrival window** ([`arrival`]): the vehicles ahead in its lane, front first, are given
//!    predicted stop-line crossing times: each crosses no earlier than its kinematic earliest
//!    time (accelerating at `human_accel` to the speed limit), no earlier than the vehicle ahead
//!    plus the saturation headway, and inside a green interval (a vehicle standing at the head
//!    of the queue crosses `startup_s` after the green onset). The ego's earliest crossing time
//!    follows by the same rule with its own (controller) acceleration; the window closes at the
//!    end of that green minus `green_margin_s`. The number of vehicles predicted to be standing
//!    in the queue when the ego's green begins gives the place where the ego would stop. With
//!    `cooperative` (default), a controlled vehicle ahead whose plan glides or cruises through is
//!    predicted to cross when its plan says instead (its planned time, no earlier than the one
//!    ahead of it allows, inside a green).
//! 2. **Speed profile** ([`plan_vehicle`]): dynamic programming over a (distance, speed) grid,
//!    from the current speed to the stop line and on over a departure stretch at whose end the
//!    vehicle is at the speed limit. A transition between grid speeds over one distance stage has
//!    constant acceleration; its cost is the suite's CO2 rate ([`RateTable`], Simpson's rule in
//!    time) times its duration. The departure and a first, time-free pass over the approach
//!    charge the value of time `time_value_g_per_s` per second; when that pass crosses inside
//!    the arrival window it is the plan (a free approach). Otherwise a forward DP over
//!    (distance stage, speed, time bin) ([`timed`]) finds the cheapest approach that crosses in
//!    the window (each cell keeps its cheapest label with its exact time; crossings later than
//!    the window's opening are charged the value of time), pruned by a lower bound on the CO2
//!    still to come when a stop profile is known to be cheaper (with `tube_mps` > 0 and a fine
//!    grid, only through the speeds near a coarse pass's profile: [`tube`]). Stopping is the
//!    alternative: come to rest at the queue tail, idle until released, start again, depart; its
//!    CO2 plus `stop_penalty_g` is compared with the glide's and the cheaper profile is kept
//!    (default −10 g: a glide must save more than 10 g, since its slow column costs the lane more
//!    than a standing start does once controlled vehicles start at up to 2 m/s²).
//! 3. **Command** ([`Plan::command`]): the planned speed at the vehicle's current distance and
//!    the stage's acceleration, with a proportional correction toward the planned speed.
//!
//! All of it is deterministic (no random draws); [`plan_all`] plans many vehicles with rayon.

use crate::error::ControlError;
use rayon::prelude::*;

const INF: f64 = f64::INFINITY;

/// Most time bins per layer of the timed DP ([`timed`]).
const MAX_TIME_BINS: f64 = 48.0;

/// CO2 rates (g/s) of one vehicle model at one emission condition on a regular (speed, accel)
/// grid: row-major `values[speed_index * accels + accel_index]`; bilinear in between, clamped
/// at the edges.
#[derive(Clone, Debug)]
pub struct RateTable {
    pub speed_step: f64,
    pub accel_min: f64,
    pub accel_step: f64,
    pub speeds: usize,
    pub accels: usize,
    pub values: Vec<f64>,
}

impl RateTable {
    /// A checked table (speed grid starts at 0 m/s).
    pub fn new(
        speed_step: f64,
        accel_min: f64,
        accel_step: f64,
        speeds: usize,
        accels: usize,
        values: Vec<f64>,
    ) -> Result<Self, ControlError> {
        if !(speed_step > 0.0 && accel_step > 0.0 && accel_min.is_finite()) {
            return Err(ControlError::Config(format!(
                "rate table needs speed_step > 0, accel_step > 0 and a finite accel_min (got {speed_step}, {accel_step}, {accel_min})"
            )));
        }
        if speeds < 2 || accels < 2 || values.len() != speeds * accels {
            return Err(ControlError::Data(format!(
                "rate table of {speeds} speeds × {accels} accelerations needs {} values, got {}",
                speeds * accels,
                values.len()
            )));
        }
        if let Some(position) = values.iter().position(|v| !v.is_finite() || *v < 0.0) {
            return Err(ControlError::Data(format!(
                "rate table value {} at row {position} must be finite and ≥ 0",
                values[position]
            )));
        }
        Ok(Self {
            speed_step,
            accel_min,
            accel_step,
            speeds,
            accels,
            values,
        })
    }

    /// Rate (g/s) at speed `v` (m/s) and acceleration `a` (m/s²).
    pub fn rate(&self, v: f64, a: f64) -> f64 {
        self.rate_in(v, self.accel_cell(a))
    }

    /// The acceleration column left of `a` and the weight of the one right of it.
    fn accel_cell(&self, a: f64) -> (usize, f64) {
        let y = ((a - self.accel_min) / self.accel_step).clamp(0.0, (self.accels - 1) as f64);
        // y ≥ 0: truncation is the floor.
        let j = (y as usize).min(self.accels - 2);
        (j, y - j as f64)
    }

    /// [`RateTable::rate`] at speed `v` in the acceleration cell `(j, fy)` of
    /// [`RateTable::accel_cell`].
    fn rate_in(&self, v: f64, (j, fy): (usize, f64)) -> f64 {
        let x = (v / self.speed_step).clamp(0.0, (self.speeds - 1) as f64);
        let i = (x as usize).min(self.speeds - 2);
        let fx = x - i as f64;
        let at = |i: usize, j: usize| self.values[i * self.accels + j];
        (1.0 - fx) * ((1.0 - fy) * at(i, j) + fy * at(i, j + 1))
            + fx * ((1.0 - fy) * at(i + 1, j) + fy * at(i + 1, j + 1))
    }

    /// Lowest rate of a moving vehicle (speeds above 0) within the acceleration bounds.
    pub fn min_rate(&self, accel_min: f64, accel_max: f64) -> f64 {
        let columns: Vec<usize> = (0..self.accels)
            .filter(|&j| {
                let a = self.accel_min + j as f64 * self.accel_step;
                a >= accel_min - 1e-9 && a <= accel_max + 1e-9
            })
            .collect();
        let mut low = INF;
        for i in 1..self.speeds {
            for &j in &columns {
                low = low.min(self.values[i * self.accels + j]);
            }
        }
        if low.is_finite() {
            low
        } else {
            0.0
        }
    }
}

/// Settings of the planner (documented in `ecorust.control.plan`). The Python controller passes
/// every setting; its defaults differ from these in `departure_accel` (0.5) and `exit_dp` (on)
/// since 2026-12-24, which the kernel's own tests do not assume.
#[derive(Clone, Debug)]
pub struct PlanSettings {
    /// Speed grid step (m/s).
    pub speed_step: f64,
    /// Distance stages from the vehicle to the stop line.
    pub stages: usize,
    /// Shortest stage (m): fewer stages on short distances.
    pub min_stage_m: f64,
    /// Planned acceleration bounds (m/s²).
    pub accel_min: f64,
    pub accel_max: f64,
    /// Departure stages past the stop line; the departure stretch is long enough to reach the
    /// speed limit from rest at `departure_accel`.
    pub departure_stages: usize,
    pub departure_accel: f64,
    /// Value of time on the departure and of an unconstrained approach (g/s).
    pub time_value_g_per_s: f64,
    /// Time bin of the timed DP (s) and how much later than the window's opening it may plan
    /// to cross (s).
    pub time_step_s: f64,
    pub slack_s: f64,
    /// Consider stopping at the queue tail.
    pub allow_stop: bool,
    /// Speed tracking time constant of [`Plan::command`] (s).
    pub tau_s: f64,
    /// Longest time (s) a plan is kept while its inputs still hold ([`plan_holds`]); 0: a plan
    /// is replaced at every re-plan.
    pub hold_s: f64,
    /// Weight of the human followers' predicted CO2 in the choice between the glide and the stop
    /// profile ([`follower_co2`]); 0 (default): the ego's own CO2 only.
    pub follower_weight: f64,
    /// Most followers predicted behind a vehicle.
    pub follower_count: usize,
    /// Use the planned stop-line crossing of a controlled vehicle ahead (gliding or free, as
    /// its plan says) in [`arrival`] instead of predicting it as a human that queues: V2V / a
    /// roadside unit that plans every connected vehicle of the approach knows those plans.
    pub cooperative: bool,
    /// Release a vehicle standing at its stop as soon as the vehicle directly ahead of it in its
    /// lane moves off (faster than [`QueueSettings::standing_mps`]), as a human driver starts,
    /// instead of waiting for the planned release; the binding applies it.
    pub leader_release: bool,
    /// Grams added to the stop profile's CO2 when choosing between gliding to the window and
    /// stopping (0: the vehicle's own CO2 only; default −10, see below): a price for what a standing start
    /// costs the lane (a queue that discharges from rest clears fewer vehicles per green than
    /// one that arrives moving). Negative values price the glide instead: the slow column a
    /// glide makes behind it, which stores fewer vehicles in the lane than a standing queue.
    pub stop_penalty_g: f64,
    /// Half-width (m/s) of the speed tube of the timed DP; 0 (default): the timed DP searches
    /// the whole speed grid. With `tube_mps > 0` and a grid finer than `coarse_step`, the timed
    /// DP first runs on the coarse grid (`coarse_step` m/s) and then, on the fine grid, only
    /// through the speeds within `tube_mps` of the coarse profile at each node ([`tube`]); the
    /// glide of lower objective of the two is kept.
    pub tube_mps: f64,
    /// Speed step (m/s) of the coarse pass of the tube.
    pub coarse_step: f64,
    /// Price (g per second per km of distance from the stop line) that the timed DP adds to each
    /// second of a glide, at the distance where it is spent; 0 (default): CO2 alone. It ranks the
    /// glides that cross in the window: with it, a glide spends its slow seconds near the stop
    /// line rather than where it entered the approach, which keeps the lane's entry moving. The
    /// glide-vs-stop choice compares priced costs too (a stop is priced for its approach and for
    /// its wait where it stands: little, at the front of the queue). [`Plan::co2_g`] stays the
    /// profile's own CO2.
    pub distance_price_g_per_s_km: f64,
    /// Past the stop line (in the junction and on the exit leg), accelerate as the departure DP
    /// of the vehicle's (rate table, speed limit) does from its current speed ([`ExitRule`])
    /// instead of at `min((limit − v) / tau, departure_accel)`; false (default): the rule.
    pub exit_dp: bool,
    /// Acceleration cap (m/s²) past the stop line: when > 0, a vehicle there accelerates toward the
    /// limit at `min((limit − v) / tau, exit_accel)`, whatever `exit_dp` says; 0 (default): off.
    pub exit_accel: f64,
}

impl Default for PlanSettings {
    fn default() -> Self {
        Self {
            speed_step: 1.0,
            stages: 20,
            min_stage_m: 3.0,
            accel_min: -2.5,
            accel_max: 2.0,
            departure_stages: 10,
            departure_accel: 1.0,
            time_value_g_per_s: 1.0,
            time_step_s: 1.0,
            slack_s: 20.0,
            allow_stop: true,
            tau_s: 1.0,
            hold_s: 6.0,
            follower_weight: 0.0,
            follower_count: 5,
            cooperative: true,
            leader_release: false,
            stop_penalty_g: -10.0,
            tube_mps: 0.0,
            coarse_step: 1.0,
            distance_price_g_per_s_km: 0.0,
            exit_dp: false,
            exit_accel: 0.0,
        }
    }
}

impl PlanSettings {
    /// Check the settings.
    pub fn validate(&self) -> Result<(), ControlError> {
        let ok = self.speed_step > 0.0
            && self.stages >= 1
            && self.min_stage_m > 0.0
            && self.accel_min < 0.0
            && self.accel_max > 0.0
            && self.departure_stages >= 1
            && self.departure_accel > 0.0
            && self.exit_accel.is_finite()
            && self.exit_accel >= 0.0
            && self.time_value_g_per_s.is_finite()
            && self.time_value_g_per_s >= 0.0
            && self.tau_s > 0.0
            && self.time_step_s > 0.0
            && self.slack_s >= 0.0
            && self.hold_s >= 0.0
            && self.hold_s.is_finite()
            && self.follower_weight.is_finite()
            && self.follower_weight >= 0.0
            && self.stop_penalty_g.is_finite()
            && self.tube_mps.is_finite()
            && self.tube_mps >= 0.0
            && self.coarse_step > 0.0
            && self.distance_price_g_per_s_km.is_finite()
            && self.distance_price_g_per_s_km >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(ControlError::Config(format!(
                "invalid plan settings: {self:?}"
            )))
        }
    }
}

/// What the planner needs about one vehicle (times relative to now, distances to the stop line).
#[derive(Clone, Debug)]
pub struct PlanInput {
    pub distance_m: f64,
    pub speed_mps: f64,
    pub speed_limit_mps: f64,
    /// Index of its [`RateTable`].
    pub table: usize,
    /// The window: cross the stop line no earlier than `earliest_s`, no later than `latest_s`.
    pub earliest_s: f64,
    pub latest_s: f64,
    /// Highest useful speed at the stop line (the discharging queue ahead).
    pub arrival_speed_cap_mps: f64,
    /// Where it would stand if it stopped (m before the stop line) and when it would start again.
    pub stop_distance_m: f64,
    pub release_s: f64,
    /// The human-driven vehicles behind it in its lane, nearest first (empty unless
    /// `follower_weight > 0`), and the green windows of its link (s from now), for [`follower_co2`].
    pub followers: Vec<Ahead>,
    pub windows: Vec<(f64, f64)>,
}

/// Which profile was chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanKind {
    /// No constraint was active: the unconstrained profile at the departure's value of time.
    Free,
    /// Slowed (or hurried) to cross inside the window.
    Glide,
    /// Stop at the queue tail and wait.
    Stop,
}

impl PlanKind {
    pub fn code(self) -> i64 {
        match self {
            PlanKind::Free => 0,
            PlanKind::Glide => 1,
            PlanKind::Stop => 2,
        }
    }
}

/// A planned profile: speed at nodes given by their distance to the stop line (decreasing,
/// negative past it).
#[derive(Clone, Debug)]
pub struct Plan {
    pub kind: PlanKind,
    pub distance_m: Vec<f64>,
    pub speed_mps: Vec<f64>,
    /// Node where the vehicle stands still (stop plans), and how long after planning it starts.
    pub stop_node: Option<usize>,
    pub release_s: f64,
    /// Predicted stop-line crossing time (s after planning) and CO2 of the profile (g).
    pub arrival_s: f64,
    pub co2_g: f64,
    /// The approach's λ (g/s).
    pub lambda: f64,
}

impl Plan {
    /// Acceleration (m/s²) at `distance_m` before the stop line, speed `speed_mps`, `elapsed_s`
    /// after planning: the stage's acceleration plus `(planned − actual speed) / tau`.
    pub fn command(
        &self,
        distance_m: f64,
        speed_mps: f64,
        elapsed_s: f64,
        settings: &PlanSettings,
    ) -> f64 {
        let n = self.distance_m.len();
        let limit = self.speed_mps.last().copied().unwrap_or(speed_mps);
        let clampa = |a: f64| a.clamp(settings.accel_min, settings.accel_max);
        let mut at = distance_m;
        if let Some(stop) = self.stop_node.filter(|&k| k < n) {
            if distance_m <= self.distance_m[stop] + 0.5 {
                if elapsed_s < self.release_s {
                    return settings.accel_min;
                }
                // Released: a vehicle standing at (or up to 0.5 m short of) its stop node starts
                // on the restart stage, not on the last metres of the stage into the stop.
                at = distance_m.min(self.distance_m[stop] - 1e-6);
            }
        }
        match self.stage_at(at) {
            Some((a, planned)) => clampa(a + (planned - speed_mps) / settings.tau_s),
            None => clampa((limit - speed_mps) / settings.tau_s),
        }
    }

    /// Planned speed (m/s) at `distance_m` before the stop line (the last node's past the plan).
    pub fn speed_at(&self, distance_m: f64) -> f64 {
        match self.stage_at(distance_m) {
            Some((_, planned)) => planned,
            None => self.speed_mps.last().copied().unwrap_or(0.0),
        }
    }

    /// The acceleration of the stage holding `distance_m` (constant over the stage) and the
    /// planned speed there; `None` past the last node (or for a plan of fewer than 2 nodes).
    fn stage_at(&self, distance_m: f64) -> Option<(f64, f64)> {
        let n = self.distance_m.len();
        if n < 2 || distance_m <= self.distance_m[n - 1] {
            return None;
        }
        // Stage k: distance_m[k] >= distance > distance_m[k + 1].
        let mut k = 0;
        while k + 2 < n && self.distance_m[k + 1] >= distance_m {
            k += 1;
        }
        let length = self.distance_m[k] - self.distance_m[k + 1];
        let (v0, v1) = (self.speed_mps[k], self.speed_mps[k + 1]);
        let a = if length > 0.0 {
            (v1 * v1 - v0 * v0) / (2.0 * length)
        } else {
            0.0
        };
        let along = (self.distance_m[k] - distance_m).clamp(0.0, length);
        Some((a, (v0 * v0 + 2.0 * a * along).max(0.0).sqrt()))
    }
}

/// Whether `plan`, made at `made_s` from `old`, still holds at `now_s` for the vehicle's new
/// input `new`, so that re-planning would reproduce it up to the grid: the plan is younger
/// than `hold_s`; the arrival window (in absolute time) and the release from a stop moved by
/// less than `time_step_s`; the place to stop by less than a metre; the speed cap at the line by
/// less than one speed step; and the vehicle is within one speed step of its planned speed.
pub fn plan_holds(
    plan: &Plan,
    old: &PlanInput,
    made_s: f64,
    new: &PlanInput,
    now_s: f64,
    s: &PlanSettings,
) -> bool {
    let close = |a: f64, b: f64, tolerance: f64| {
        (a.is_infinite() && b.is_infinite() && a == b) || (a - b).abs() <= tolerance
    };
    now_s - made_s < s.hold_s
        && old.table == new.table
        && close(
            old.earliest_s + made_s,
            new.earliest_s + now_s,
            s.time_step_s,
        )
        && close(old.latest_s + made_s, new.latest_s + now_s, s.time_step_s)
        && close(old.release_s + made_s, new.release_s + now_s, s.time_step_s)
        && close(old.stop_distance_m, new.stop_distance_m, 1.0)
        && close(
            old.arrival_speed_cap_mps,
            new.arrival_speed_cap_mps,
            s.speed_step,
        )
        && close(plan.speed_at(new.distance_m), new.speed_mps, s.speed_step)
}

/// Transition costs over one stage length: `(co2 g, duration s)` from every grid speed to
/// every grid speed, with the feasible target range per source speed.
struct Stage {
    co2: Vec<f64>,
    dt: Vec<f64>,
    range: Vec<(usize, usize)>,
}

fn transition(
    table: &RateTable,
    va: f64,
    vb: f64,
    ds: f64,
    s: &PlanSettings,
) -> Option<(f64, f64)> {
    if va + vb <= 1e-9 {
        return None;
    }
    let a = (vb * vb - va * va) / (2.0 * ds);
    if a < s.accel_min - 1e-9 || a > s.accel_max + 1e-9 {
        return None;
    }
    let dt = 2.0 * ds / (va + vb);
    let cell = table.accel_cell(a);
    let co2 = dt
        * (table.rate_in(va, cell)
            + 4.0 * table.rate_in(0.5 * (va + vb), cell)
            + table.rate_in(vb, cell))
        / 6.0;
    Some((co2, dt))
}

fn stage(table: &RateTable, grid: &[f64], ds: f64, s: &PlanSettings) -> Stage {
    let n = grid.len();
    let mut co2 = vec![INF; n * n];
    let mut dt = vec![INF; n * n];
    let mut range = vec![(n, 0); n];
    for (a, &va) in grid.iter().enumerate() {
        let low = (va * va + 2.0 * s.accel_min * ds).max(0.0).sqrt();
        let high = (va * va + 2.0 * s.accel_max * ds).sqrt();
        for (b, &vb) in grid.iter().enumerate() {
            if vb < low - 1e-9 || vb > high + 1e-9 {
                continue;
            }
            if let Some((c, t)) = transition(table, va, vb, ds, s) {
                co2[a * n + b] = c;
                dt[a * n + b] = t;
                let r = &mut range[a];
                r.0 = r.0.min(b);
                r.1 = r.1.max(b + 1);
            }
        }
    }
    Stage { co2, dt, range }
}

/// Row of transitions from an off-grid speed `v0`.
fn first_row(
    table: &RateTable,
    grid: &[f64],
    v0: f64,
    ds: f64,
    s: &PlanSettings,
) -> Vec<Option<(f64, f64)>> {
    grid.iter()
        .map(|&vb| transition(table, v0, vb, ds, s))
        .collect()
}

/// Solution of one DP pass: grid indices of nodes 1..=stages, and its totals.
struct Path {
    nodes: Vec<usize>,
    time: f64,
    co2: f64,
}

/// Backward DP over `stages` equal stages from `v0` with terminal values; `None` if infeasible.
fn solve(
    first: &[Option<(f64, f64)>],
    st: &Stage,
    stages: usize,
    terminal: &[f64],
    lambda: f64,
    buffers: &mut (Vec<f64>, Vec<f64>, Vec<usize>),
) -> Option<Path> {
    let n = terminal.len();
    let (next, current, choice) = buffers;
    next.clear();
    next.extend_from_slice(terminal);
    current.resize(n, INF);
    choice.clear();
    choice.resize(stages.saturating_sub(1) * n, usize::MAX);
    // Nodes stages-1 .. 1: value of standing at node i with grid speed a.
    for i in (1..stages).rev() {
        for a in 0..n {
            let (lo, hi) = st.range[a];
            let mut best = INF;
            let mut arg = usize::MAX;
            for (b, &tail) in next.iter().enumerate().take(hi).skip(lo) {
                let v = st.co2[a * n + b] + lambda * st.dt[a * n + b] + tail;
                if v < best {
                    best = v;
                    arg = b;
                }
            }
            current[a] = best;
            choice[(i - 1) * n + a] = arg;
        }
        std::mem::swap(next, current);
    }
    let mut best = INF;
    let mut arg = usize::MAX;
    for (b, item) in first.iter().enumerate() {
        if let Some((c, t)) = item {
            let v = c + lambda * t + next[b];
            if v < best {
                best = v;
                arg = b;
            }
        }
    }
    if !best.is_finite() {
        return None;
    }
    let mut nodes = Vec::with_capacity(stages);
    nodes.push(arg);
    let (c0, t0) = first[arg].unwrap_or((INF, INF));
    let (mut co2, mut time) = (c0, t0);
    let mut a = arg;
    for i in 1..stages {
        let b = choice[(i - 1) * n + a];
        if b == usize::MAX {
            return None;
        }
        co2 += st.co2[a * n + b];
        time += st.dt[a * n + b];
        nodes.push(b);
        a = b;
    }
    Some(Path { nodes, time, co2 })
}

/// Forward DP over (distance stage, speed, time bin) from `v0`: minimum CO2 to the stop line
/// plus the terminal value, crossing in `[earliest, latest]`, later crossings charged the value
/// of time. Each (stage, speed, bin) cell keeps its cheapest label with its exact time.
#[allow(clippy::too_many_arguments)]
fn timed(
    first: &[Option<(f64, f64)>],
    st: &Stage,
    stages: usize,
    ds: f64,
    terminal: &[f64],
    earliest: f64,
    latest: f64,
    limit: f64,
    s: &PlanSettings,
    prune: Option<(f64, &[f64], f64, f64)>,
    band: Option<&[(usize, usize)]>,
) -> Option<Path> {
    if !latest.is_finite() || latest < earliest {
        return None;
    }
    let n = terminal.len();
    // The speeds each layer may take: the whole grid, or the tube's range.
    let allowed = |layer: usize| band.map_or((0, n), |b| b[layer]);
    // Branch and bound: a label whose CO2 so far plus a lower bound of the rest (layer-major,
    // `n` per layer) reaches `bound` cannot give a profile cheaper than the alternative.
    // The rest also takes at least until the window opens, at no less than the lowest rate of a
    // moving vehicle (`floor`, g/s), and ends with a departure of at least `min_departure` g.
    let (bound, lower, floor, min_departure) = prune.unwrap_or((INF, &[], 0.0, 0.0));
    // The lower bound of the rest from (layer, speed b), looked up once per target speed.
    let rest_at = |layer: usize, b: usize| {
        if bound.is_finite() {
            lower[layer * n + b]
        } else {
            INF
        }
    };
    let hopeless = |rest: f64, c: f64, t: f64| {
        bound.is_finite() && c + rest.max(floor * (earliest - t) + min_departure) >= bound
    };
    // Bins of `time_step_s`, widened for far-off windows so that a layer has at most
    // `MAX_TIME_BINS` (a crossing 100 s away is planned to 2.5 s; re-planning refines it as the
    // vehicle approaches; windows within about 50 s keep the 1-s bins).
    let span = latest - stages as f64 * ds / limit;
    let step = s.time_step_s.max(span / MAX_TIME_BINS);
    let inverse = 1.0 / step;
    // Feasible time bins of node i (1..=stages): no earlier than at the speed limit all the
    // way, no later than leaves the rest at the speed limit before `latest`.
    let remaining = |node: usize| (stages - node) as f64 * ds / limit;
    let low: Vec<usize> = (1..=stages)
        .map(|i| ((i as f64 * ds / limit) / step).floor() as usize)
        .collect();
    let high: Vec<usize> = (1..=stages)
        .map(|i| ((latest - remaining(i)).max(0.0) / step).floor() as usize + 1)
        .collect();
    let width: Vec<usize> = low
        .iter()
        .zip(&high)
        .map(|(l, h)| h.saturating_sub(*l).max(1))
        .collect();
    let mut offset = vec![0usize; stages + 1];
    for i in 0..stages {
        offset[i + 1] = offset[i] + n * width[i];
    }
    let total = offset[stages];
    let mut cost = vec![INF; total + 1];
    let mut time = vec![0.0; total + 1];
    let mut back = vec![u32::MAX; total + 1];
    // The finite labels of one source row: (cell, CO2, time).
    let mut labels: Vec<(usize, f64, f64)> =
        Vec::with_capacity(width.iter().max().copied().unwrap_or(0));
    // Cell of node i (0-based layer), speed b, time t; None outside the layer's window.
    let cell = |i: usize, b: usize, t: f64| -> Option<usize> {
        let k = (t * inverse) as usize;
        if k < low[i] || k >= low[i] + width[i] {
            return None;
        }
        Some(offset[i] + b * width[i] + (k - low[i]))
    };
    // The distance price (g/s) of the stretch into node i + 1 (0-based layer i): at its middle,
    // (stages - i - 0.5) stages before the line.
    let price_per_s = s.distance_price_g_per_s_km / 1000.0;
    let price_at = |i: usize| price_per_s * (stages as f64 - i as f64 - 0.5) * ds;
    let (first_lo, first_hi) = allowed(0);
    for (b, item) in first.iter().enumerate() {
        if b < first_lo || b >= first_hi {
            continue;
        }
        if let Some((c, t)) = *item {
            let c = c + price_at(0) * t;
            if t + remaining(1) > latest || hopeless(rest_at(0, b), c, t) {
                continue;
            }
            if let Some(at) = cell(0, b, t) {
                if c < cost[at] {
                    cost[at] = c;
                    time[at] = t;
                }
            }
        }
    }
    // Every cell of layer i receives its labels in the order of their source (speed a, then
    // bin): looping over the target speed b before the source bin visits them in that order
    // too, and a source row's labels come in increasing time (one per bin), so that the first
    // one too late for the window ends the row.
    for i in 1..stages {
        let slack = remaining(i + 1);
        let (from_offset, from_width) = (offset[i - 1], width[i - 1]);
        let (to_offset, to_width, to_low) = (offset[i], width[i], low[i]);
        // Layer i - 1 is read and layer i written.
        let (cost_from, cost_to) = cost.split_at_mut(to_offset);
        let (time_from, time_to) = time.split_at_mut(to_offset);
        let back_to = &mut back[to_offset..];
        // The last cell of the arrays takes the labels that lose (a write without a branch).
        let spare = back_to.len() - 1;
        let (layer_lo, layer_hi) = allowed(i);
        let price = price_at(i);
        for a in 0..n {
            let row = from_offset + a * from_width;
            labels.clear();
            labels.extend(
                (row..row + from_width)
                    .filter(|&from| cost_from[from].is_finite())
                    .map(|from| (from, cost_from[from], time_from[from])),
            );
            if labels.is_empty() {
                continue;
            }
            let (lo, hi) = st.range[a];
            for b in lo.max(layer_lo)..hi.min(layer_hi) {
                let (dt, rest) = (st.dt[a * n + b], rest_at(i, b));
                let co2 = st.co2[a * n + b] + price * dt;
                let row_b = b * to_width;
                for &(from, c, t) in &labels {
                    let t2 = t + dt;
                    if t2 + slack > latest {
                        break;
                    }
                    let c2 = c + co2;
                    if hopeless(rest, c2, t2) {
                        continue;
                    }
                    // The bin as `(t2 * inverse) as usize` for any below 2^63 (t2 > 0), without
                    // the costlier conversion to u64; one below the layer's first wraps past
                    // its width.
                    let k = (((t2 * inverse) as i64).max(0) as usize).wrapping_sub(to_low);
                    if k >= to_width {
                        continue;
                    }
                    let at = row_b + k;
                    let at = std::hint::select_unpredictable(c2 < cost_to[at], at, spare);
                    cost_to[at] = c2;
                    time_to[at] = t2;
                    back_to[at] = from as u32;
                }
            }
        }
    }
    let last = stages - 1;
    let mut best = INF;
    let mut arg = usize::MAX;
    for (b, value) in terminal.iter().enumerate().take(n) {
        if !value.is_finite() {
            continue;
        }
        for k in 0..width[last] {
            let at = offset[last] + b * width[last] + k;
            let (c, t) = (cost[at], time[at]);
            if !c.is_finite() || t < earliest - 1e-6 {
                continue;
            }
            let total = c + terminal[b] + s.time_value_g_per_s * (t - earliest);
            if total < best {
                best = total;
                arg = at;
            }
        }
    }
    if arg == usize::MAX {
        return None;
    }
    let (arrival, mut co2) = (time[arg], cost[arg]);
    let mut nodes = vec![0usize; stages];
    let mut at = arg;
    for i in (0..stages).rev() {
        nodes[i] = (at - offset[i]) / width[i];
        if i > 0 {
            at = back[at] as usize;
        }
    }
    if price_per_s > 0.0 {
        // The path's CO2 without the price.
        co2 = first[nodes[0]].map_or(INF, |(c, _)| c)
            + nodes
                .windows(2)
                .map(|w| st.co2[w[0] * n + w[1]])
                .sum::<f64>();
    }
    Some(Path {
        nodes,
        time: arrival,
        co2,
    })
}

/// A glide profile to the stop line (see `plan_with`).
struct Glide {
    speeds: Vec<f64>,
    ds: f64,
    line: usize,
    time: f64,
    co2: f64,
    kind: PlanKind,
}

/// The coarse pass of a tube: the fine grid's index range per node, and the coarse glide itself
/// (its line speed moved to the nearest fine grid speed; `None` when that is above the cap).
struct Tube {
    band: Vec<(usize, usize)>,
    glide: Option<Glide>,
}

/// The speed tube of the timed DP on the fine grid `grid` ([`PlanSettings::tube_mps`]): the
/// same timed DP on the coarse grid of `coarse_step` m/s (its own stages, the departure's values
/// interpolated to its speeds, no pruning), and for each fine node (1..=`stages`, `ds` apart)
/// the range of fine grid indices within `tube_mps` of the coarse profile's speed there (linear
/// in distance between coarse nodes), with the coarse glide itself as a candidate (the tube's
/// search is pruned by the stop profile and can miss a glide the coarse grid finds). `None`
/// when the tube is off, the grid is not finer than the coarse one, or the coarse DP finds no
/// crossing in the window.
#[allow(clippy::too_many_arguments)]
fn tube(
    input: &PlanInput,
    table: &RateTable,
    dep: &Departure,
    grid: &[f64],
    s: &PlanSettings,
    stages: usize,
    ds: f64,
    (earliest, latest): (f64, f64),
    cap: f64,
) -> Option<Tube> {
    let n = grid.len();
    if s.tube_mps <= 0.0 || s.coarse_step <= (grid[1] - grid[0]) + 1e-9 {
        return None;
    }
    let limit = input.speed_limit_mps;
    let coarse = speed_grid(limit, s.coarse_step);
    // The coarse grid's own shortest stage (as in `plan_with`).
    let min_stage = min_stage_for(s, limit, coarse[1] - coarse[0]);
    let coarse_stages = stage_count(input.distance_m, min_stage, s.stages);
    let coarse_ds = input.distance_m / coarse_stages as f64;
    let v0 = input.speed_mps.clamp(0.0, limit);
    let st = stage(table, &coarse, coarse_ds, s);
    let first = first_row(table, &coarse, v0, coarse_ds, s);
    // The departure's value at a coarse speed: linear between the fine grid's (uniform, 0..limit).
    let value_at = |v: f64| -> f64 {
        let x = (v / limit * (n - 1) as f64).clamp(0.0, (n - 1) as f64);
        let i = (x as usize).min(n - 2);
        let f = x - i as f64;
        let (a, b) = (dep.value[i], dep.value[i + 1]);
        match (a.is_finite(), b.is_finite()) {
            (true, true) => (1.0 - f) * a + f * b,
            (true, false) => a,
            (false, true) => b,
            _ => INF,
        }
    };
    let terminal = capped_terminal(&coarse, |b| value_at(coarse[b]), cap.max(coarse[1]));
    let path = timed(
        &first,
        &st,
        coarse_stages,
        coarse_ds,
        &terminal,
        earliest,
        latest,
        limit,
        s,
        None,
        None,
    )?;
    // The coarse profile: (distance to the line, speed) at its nodes, start first.
    let mut at_d = Vec::with_capacity(coarse_stages + 1);
    let mut at_v = Vec::with_capacity(coarse_stages + 1);
    at_d.push(input.distance_m);
    at_v.push(v0);
    for (i, &b) in path.nodes.iter().enumerate() {
        at_d.push(input.distance_m - coarse_ds * (i + 1) as f64);
        at_v.push(coarse[b]);
    }
    let speed_at = |d: f64| -> f64 {
        let k = at_d
            .iter()
            .position(|&x| x <= d)
            .unwrap_or(at_d.len() - 1)
            .max(1);
        let (d0, d1, v0, v1) = (at_d[k - 1], at_d[k], at_v[k - 1], at_v[k]);
        if d0 - d1 <= 1e-12 {
            v1
        } else {
            v0 + (v1 - v0) * ((d0 - d).clamp(0.0, d0 - d1) / (d0 - d1))
        }
    };
    let band = (1..=stages)
        .map(|i| {
            let v = speed_at(input.distance_m - ds * i as f64);
            let lo = grid.partition_point(|&g| g < v - s.tube_mps - 1e-9);
            let hi = grid.partition_point(|&g| g <= v + s.tube_mps + 1e-9);
            (lo, hi.max(lo))
        })
        .collect();
    let line_speed = at_v.last().copied().unwrap_or(0.0);
    let line = ((line_speed / limit * (n - 1) as f64).round() as usize).min(n - 1);
    let glide = (grid[line] <= cap + 1e-9 && line > 0).then(|| Glide {
        speeds: at_v[1..].to_vec(),
        ds: coarse_ds,
        line,
        time: path.time,
        co2: path.co2,
        kind: PlanKind::Glide,
    });
    Some(Tube { band, glide })
}

/// Lower bounds of the CO2 from each (layer, speed) of the approach DP to the end of the
/// departure: the time-free minimum over the stages left (layer `stages − 1` is the stop line,
/// whose value is `terminal_co2`). Layer-major, `n` values per layer.
fn co2_lower_bounds(st: &Stage, stages: usize, terminal_co2: &[f64]) -> Vec<f64> {
    let n = terminal_co2.len();
    let mut lower = vec![INF; stages * n];
    lower[(stages - 1) * n..].copy_from_slice(terminal_co2);
    for layer in (0..stages - 1).rev() {
        for a in 0..n {
            let (lo, hi) = st.range[a];
            let mut best = INF;
            for b in lo..hi {
                best = best.min(st.co2[a * n + b] + lower[(layer + 1) * n + b]);
            }
            lower[layer * n + a] = best;
        }
    }
    lower
}

/// Departure: value (co2 + time value × time) from each line speed to the speed limit at the
/// end of the departure stretch, with the policy to trace it.
struct Departure {
    value: Vec<f64>,
    /// CO2 of the departure traced from each line speed.
    co2: Vec<f64>,
    choice: Vec<usize>,
    st: Stage,
    ds: f64,
    stages: usize,
}

fn departure(table: &RateTable, grid: &[f64], s: &PlanSettings) -> Departure {
    let n = grid.len();
    let top = grid[n - 1];
    let length =
        (top * top / (2.0 * s.departure_accel)).max(s.min_stage_m * s.departure_stages as f64);
    // No shorter than one grid step at the top speed needs: below about 10.5 m/s on the 1-m/s
    // grid, `length / stages` is too short to reach the limit's grid speed from the one below,
    // which made the departure infeasible from every line speed but the limit's: glides had to
    // cross at the limit, and a vehicle standing at the line planned to stay there (SLC
    // intersection 19, 20 mph: −71 % throughput).
    let ds = (length / s.departure_stages as f64).max(min_stage_for(s, top, grid[1] - grid[0]));
    let st = stage(table, grid, ds, s);
    let mut next = vec![INF; n];
    next[n - 1] = 0.0;
    let mut current = vec![INF; n];
    let mut choice = vec![usize::MAX; s.departure_stages * n];
    for i in (0..s.departure_stages).rev() {
        for a in 0..n {
            let (lo, hi) = st.range[a];
            let mut best = INF;
            let mut arg = usize::MAX;
            for (b, &tail) in next.iter().enumerate().take(hi).skip(lo) {
                let v = st.co2[a * n + b] + s.time_value_g_per_s * st.dt[a * n + b] + tail;
                if v < best {
                    best = v;
                    arg = b;
                }
            }
            current[a] = best;
            choice[i * n + a] = arg;
        }
        std::mem::swap(&mut next, &mut current);
    }
    let mut dep = Departure {
        value: next,
        co2: Vec::new(),
        choice,
        st,
        ds,
        stages: s.departure_stages,
    };
    dep.co2 = (0..n).map(|a| dep.trace(a).1).collect();
    dep
}

impl Departure {
    /// Grid nodes after the line from line speed index `a`, and the departure's CO2 and time.
    fn trace(&self, mut a: usize) -> (Vec<usize>, f64, f64) {
        let n = self.value.len();
        let (mut co2, mut time) = (0.0, 0.0);
        let mut nodes = Vec::with_capacity(self.stages);
        for i in 0..self.stages {
            let b = self.choice[i * n + a];
            if b == usize::MAX {
                break;
            }
            co2 += self.st.co2[a * n + b];
            time += self.st.dt[a * n + b];
            nodes.push(b);
            a = b;
        }
        (nodes, co2, time)
    }
}

/// The acceleration of a vehicle past the stop line under [`PlanSettings::exit_dp`]: the first
/// stage of the departure DP of its (rate table, speed limit), taken from its current speed as if
/// the departure stretch began where it is (a receding horizon), interpolated between the two grid
/// speeds around it. From the top grid speed on, and below it where the DP has no move, it tracks
/// the limit at `(limit − v) / tau`. Departures are computed once per (table, limit) and kept.
#[derive(Default)]
pub struct ExitRule {
    departures: std::collections::HashMap<(usize, u64), (Vec<f64>, Departure)>,
}

impl ExitRule {
    /// Acceleration (m/s²) of a controlled vehicle past the stop line at `speed` under `limit`:
    /// with [`PlanSettings::exit_accel`] > 0, `min((limit − v) / tau, exit_accel)`; else with
    /// [`PlanSettings::exit_dp`], [`ExitRule::accel`]; else `min((limit − v) / tau,
    /// departure_accel)` (at least 0.1 m/s² of it). Never below `accel_min`.
    pub fn command(
        &mut self,
        tables: &[RateTable],
        table: usize,
        limit: f64,
        speed: f64,
        s: &PlanSettings,
    ) -> Result<f64, ControlError> {
        let toward = (limit - speed) / s.tau_s;
        if s.exit_accel > 0.0 {
            Ok(toward.clamp(s.accel_min, s.exit_accel))
        } else if s.exit_dp {
            self.accel(tables, table, limit, speed, s)
        } else {
            Ok(toward.clamp(s.accel_min, s.departure_accel.max(0.1)))
        }
    }

    /// Acceleration (m/s², within the planned bounds) of a vehicle at `speed` under `limit`.
    pub fn accel(
        &mut self,
        tables: &[RateTable],
        table: usize,
        limit: f64,
        speed: f64,
        s: &PlanSettings,
    ) -> Result<f64, ControlError> {
        let toward = ((limit - speed) / s.tau_s).clamp(s.accel_min, s.accel_max);
        if !(limit > 0.0 && limit.is_finite() && speed.is_finite()) {
            return Err(ControlError::Data(format!(
                "exit rule: speed limit {limit} and speed {speed} must be finite, the limit > 0"
            )));
        }
        let rates = tables.get(table).ok_or_else(|| {
            ControlError::Unknown(format!(
                "rate table {table} does not exist ({} tables)",
                tables.len()
            ))
        })?;
        let (grid, dep) = self
            .departures
            .entry((table, limit.to_bits()))
            .or_insert_with(|| {
                let grid = speed_grid(limit, s.speed_step);
                let dep = departure(rates, &grid, s);
                (grid, dep)
            });
        let n = grid.len();
        let v = speed.max(0.0);
        if v >= grid[n - 1] {
            return Ok(toward);
        }
        // First-stage acceleration of the DP from grid node `a`: (v_b² − v_a²) / 2Δs.
        let first = |a: usize| -> Option<f64> {
            let b = dep.choice[a];
            (b != usize::MAX).then(|| (grid[b] * grid[b] - grid[a] * grid[a]) / (2.0 * dep.ds))
        };
        let step = grid[1] - grid[0];
        let a = ((v / step).floor() as usize).min(n - 2);
        let w = ((v - grid[a]) / step).clamp(0.0, 1.0);
        let planned = match (first(a), first(a + 1)) {
            (Some(lo), Some(hi)) => lo + w * (hi - lo),
            (Some(lo), None) => lo,
            (None, Some(hi)) => hi,
            (None, None) => return Ok(toward),
        };
        Ok(planned.clamp(s.accel_min, s.accel_max).min(toward.max(0.0)))
    }
}

fn speed_grid(limit: f64, step: f64) -> Vec<f64> {
    let count = ((limit / step).round() as usize).max(2);
    (0..=count)
        .map(|j| limit * j as f64 / count as f64)
        .collect()
}

/// Shortest stage (m) on a speed grid of step `dv` up to `limit`: long enough to change speed by
/// one grid step at the top speed within the acceleration bounds (else the grid locks the
/// speed), Δs ≥ v·Δv / a, and no shorter than `s.min_stage_m`.
fn min_stage_for(s: &PlanSettings, limit: f64, dv: f64) -> f64 {
    s.min_stage_m
        .max(1.05 * (2.0 * limit * dv + dv * dv) / (2.0 * s.accel_max.min(-s.accel_min)))
}

/// Stages over `distance` m: as many as fit at `min_stage` m each, 1 to `most`.
fn stage_count(distance: f64, min_stage: f64, most: usize) -> usize {
    ((distance / min_stage).floor() as usize).clamp(1, most)
}

/// Terminal values of the approach DP: the departure's value from each line speed up to `cap`.
fn capped_terminal(grid: &[f64], value_at: impl Fn(usize) -> f64, cap: f64) -> Vec<f64> {
    grid.iter()
        .enumerate()
        .map(|(b, &v)| if v <= cap + 1e-9 { value_at(b) } else { INF })
        .collect()
}

/// Plan one vehicle (see the module documentation).
pub fn plan_vehicle(
    input: &PlanInput,
    tables: &[RateTable],
    s: &PlanSettings,
) -> Result<Plan, ControlError> {
    let table = checked_table(input, tables)?;
    let dep = departure(table, &speed_grid(input.speed_limit_mps, s.speed_step), s);
    plan_with(input, table, &dep, s)
}

/// The input's rate table, after checking the input's values.
fn checked_table<'a>(
    input: &PlanInput,
    tables: &'a [RateTable],
) -> Result<&'a RateTable, ControlError> {
    let table = tables.get(input.table).ok_or_else(|| {
        ControlError::Unknown(format!(
            "rate table {} does not exist ({} tables)",
            input.table,
            tables.len()
        ))
    })?;
    let finite = [
        input.distance_m,
        input.speed_mps,
        input.speed_limit_mps,
        input.earliest_s,
        input.stop_distance_m,
        input.release_s,
    ];
    if finite.iter().any(|v| !v.is_finite())
        || input.speed_limit_mps <= 0.0
        || input.distance_m < 0.0
    {
        return Err(ControlError::Data(format!(
            "plan input has a non-finite or negative value: {input:?}"
        )));
    }
    Ok(table)
}

/// [`plan_vehicle`] with the departure of its (table, speed limit) computed once.
fn plan_with(
    input: &PlanInput,
    table: &RateTable,
    dep: &Departure,
    s: &PlanSettings,
) -> Result<Plan, ControlError> {
    let limit = input.speed_limit_mps;
    let grid = speed_grid(limit, s.speed_step);
    let n = grid.len();
    let v0 = input.speed_mps.clamp(0.0, limit);
    let line_nodes = |ds: f64, stages: usize, start: f64| -> Vec<f64> {
        (0..=stages).map(|i| start - ds * i as f64).collect()
    };
    let min_stage = min_stage_for(s, limit, grid[1] - grid[0]);
    let s = &PlanSettings {
        min_stage_m: min_stage,
        ..s.clone()
    };
    let mut buffers = (Vec::new(), Vec::new(), Vec::new());
    let idle = table.rate(0.0, 0.0);

    // Very close to the line (or past it): depart.
    if input.distance_m < 0.5 * s.min_stage_m {
        let line = line_nodes(dep.ds, dep.stages, 0.0);
        let mut speeds = vec![v0];
        let start = grid.iter().position(|&g| g >= v0 - 1e-9).unwrap_or(n - 1);
        let (nodes, co2, _) = dep.trace(start);
        speeds.extend(nodes.iter().map(|&b| grid[b]));
        let mut distance = line;
        distance.truncate(speeds.len());
        return Ok(Plan {
            kind: PlanKind::Free,
            distance_m: distance,
            speed_mps: speeds,
            stop_node: None,
            release_s: 0.0,
            arrival_s: 0.0,
            co2_g: co2,
            lambda: s.time_value_g_per_s,
        });
    }

    // Glide: approach DP, terminal = departure value, arrival speed capped. First without a
    // time constraint (value of time of the departure); when that crosses outside the window,
    // the (distance, speed, time) DP with the window as a hard constraint.
    let stages = stage_count(input.distance_m, s.min_stage_m, s.stages);
    let ds = input.distance_m / stages as f64;
    let st = stage(table, &grid, ds, s);
    let first = first_row(table, &grid, v0, ds, s);
    let cap = input.arrival_speed_cap_mps.max(grid[1]);
    let terminal = capped_terminal(&grid, |b| dep.value[b], cap);
    let base_lambda = s.time_value_g_per_s;
    // A glide: its node speeds (`ds` apart from the vehicle), the fine grid index of its line
    // speed (where the departure starts), and its time and CO2 to the line.
    let on_grid = |path: Path, kind: PlanKind| Glide {
        speeds: path.nodes.iter().map(|&b| grid[b]).collect(),
        ds,
        line: path.nodes.last().copied().unwrap_or(0),
        time: path.time,
        co2: path.co2,
        kind,
    };
    let mut glide: Option<Glide> = None;
    if let Some(base) = solve(&first, &st, stages, &terminal, base_lambda, &mut buffers) {
        if base.time >= input.earliest_s - 1e-6 && base.time <= input.latest_s {
            glide = Some(on_grid(base, PlanKind::Free));
        }
    }
    // The stop profile is cheap (two time-free passes): with it first, the timed DP prunes every
    // glide that cannot emit less than stopping.
    let with_followers = s.follower_weight > 0.0 && !input.followers.is_empty();
    let mut stop_first: Option<Option<Plan>> = None;
    if glide.is_none() {
        let latest = input.latest_s.min(input.earliest_s + s.slack_s);
        let stop = if s.allow_stop {
            stop_profile(input, table, &grid, dep, s, v0, idle, &mut buffers)
        } else {
            None
        };
        // Pruning by the stop's own CO2 would drop the glides the followers' cost may favour.
        let bound = stop
            .as_ref()
            .map(|p| p.co2_g + s.stop_penalty_g + distance_price(p, s))
            .filter(|c| c.is_finite() && !with_followers);
        let lower = bound.map(|_| {
            let capped: Vec<f64> = (0..n)
                .map(|b| {
                    if terminal[b].is_finite() {
                        dep.co2[b]
                    } else {
                        INF
                    }
                })
                .collect();
            co2_lower_bounds(&st, stages, &capped)
        });
        let moving = table.min_rate(s.accel_min, s.accel_max);
        let min_departure = (0..n)
            .filter(|&b| terminal[b].is_finite())
            .map(|b| dep.co2[b])
            .fold(INF, f64::min);
        let prune = bound.zip(lower.as_deref()).map(|(b, l)| {
            (
                b,
                l,
                moving,
                if min_departure.is_finite() {
                    min_departure
                } else {
                    0.0
                },
            )
        });
        // With a tube, the glide is searched in it only (a glide outside it that beats the stop
        // is not looked for: that search would cost the whole grid again).
        let window = (input.earliest_s, latest);
        let coarse = tube(input, table, dep, &grid, s, stages, ds, window, cap);
        let band = coarse.as_ref().map(|c| c.band.as_slice());
        let solved = timed(
            &first,
            &st,
            stages,
            ds,
            &terminal,
            input.earliest_s,
            latest,
            limit,
            s,
            prune,
            band,
        );
        // The timed DP's objective: CO2 to the line, the departure's value from the line speed,
        // and the value of time of crossing later than the window opens.
        let objective = |co2: f64, line: usize, time: f64| {
            co2 + terminal[line] + s.time_value_g_per_s * (time - input.earliest_s)
        };
        let fine = solved.map(|path| on_grid(path, PlanKind::Glide));
        // With a tube, the coarse glide is a candidate too (the search inside the tube, pruned
        // by the stop, can miss the glides the coarse grid finds): the one of lower objective.
        glide = match (fine, coarse.and_then(|c| c.glide)) {
            (Some(f), Some(c)) => Some(
                if objective(c.co2, c.line, c.time) < objective(f.co2, f.line, f.time) {
                    c
                } else {
                    f
                },
            ),
            (f, c) => f.or(c),
        };
        stop_first = Some(stop);
    }
    let glide_plan = glide.map(|g| {
        let (after, dep_co2, _) = dep.trace(g.line);
        let mut speeds = vec![v0];
        speeds.extend(&g.speeds);
        let mut distance = line_nodes(g.ds, g.speeds.len(), input.distance_m);
        distance.extend((1..=after.len()).map(|i| -dep.ds * i as f64));
        speeds.extend(after.iter().map(|&b| grid[b]));
        Plan {
            kind: g.kind,
            distance_m: distance,
            speed_mps: speeds,
            stop_node: None,
            release_s: 0.0,
            arrival_s: g.time,
            co2_g: g.co2 + dep_co2,
            lambda: base_lambda,
        }
    });
    if let Some(plan) = &glide_plan {
        if plan.kind == PlanKind::Free || !s.allow_stop {
            return Ok(plan.clone());
        }
    }

    // Stop: come to rest at the queue tail, wait, start again, depart.
    let stop_plan = match stop_first {
        Some(stop) if s.allow_stop => stop,
        _ if s.allow_stop || glide_plan.is_none() => {
            stop_profile(input, table, &grid, dep, s, v0, idle, &mut buffers)
        }
        _ => None,
    };
    if std::env::var_os("ECORUST_PLAN_DEBUG").is_some() {
        eprintln!("glide {glide_plan:?}\nstop {stop_plan:?}");
    }
    match (glide_plan, stop_plan) {
        (Some(g), Some(p)) => {
            // With followers: the profile whose own CO2 plus the followers' predicted CO2 is lower.
            let (own_g, own_p) = if with_followers {
                let end = departure_end(&g, &p);
                (
                    g.co2_g + s.follower_weight * follower_co2(&g, input, table, s, end),
                    p.co2_g + s.follower_weight * follower_co2(&p, input, table, s, end),
                )
            } else {
                (g.co2_g, p.co2_g)
            };
            let (own_g, own_p) = (own_g + distance_price(&g, s), own_p + distance_price(&p, s));
            Ok(if own_p + s.stop_penalty_g < own_g {
                p
            } else {
                g
            })
        }
        (Some(g), None) => Ok(g),
        (None, Some(p)) => Ok(p),
        (None, None) => Ok(brake_plan(input, v0, s)),
    }
}

/// The distance price of a plan ([`PlanSettings::distance_price_g_per_s_km`], g): each second
/// before the stop line times its distance from the line, at the stretch's middle, and for a
/// stop the wait at the place where it stands.
fn distance_price(plan: &Plan, s: &PlanSettings) -> f64 {
    let w = s.distance_price_g_per_s_km / 1000.0;
    if w <= 0.0 {
        return 0.0;
    }
    let (d, v) = (&plan.distance_m, &plan.speed_mps);
    let (mut price, mut time) = (0.0, 0.0);
    for i in 1..d.len().min(v.len()) {
        if d[i] < -1e-9 {
            break;
        }
        if plan.stop_node == Some(i - 1) {
            price += d[i - 1] * (plan.release_s - time).max(0.0);
            time = time.max(plan.release_s);
        }
        let dt = 2.0 * (d[i - 1] - d[i]) / (v[i - 1] + v[i]).max(1e-9);
        price += 0.5 * (d[i - 1] + d[i]) * dt;
        time += dt;
    }
    w * price
}

/// Where the later-ending of two plans' departures ends (m, negative: past the line): the common
/// end to which [`follower_co2`] prices the followers behind either.
fn departure_end(a: &Plan, b: &Plan) -> f64 {
    let end = |p: &Plan| p.distance_m.last().copied().unwrap_or(0.0);
    end(a).max(end(b))
}

/// IDM of the predicted human followers ([`follower_co2`]): desired time headway (s), minimum
/// gap (m), comfortable deceleration (m/s²), vehicle length (m); their acceleration is
/// `QueueSettings::human_accel` as measured (1.5 m/s²).
const FOLLOWER_HEADWAY_S: f64 = 1.0;
const FOLLOWER_MIN_GAP_M: f64 = 2.5;
const FOLLOWER_DECEL: f64 = 2.0;
const FOLLOWER_ACCEL: f64 = 1.5;
const VEHICLE_LENGTH_M: f64 = 5.0;
/// Hardest braking of a predicted follower (m/s²): it stops for red only if it can within it.
const FOLLOWER_EMERGENCY_DECEL: f64 = 4.5;
/// Time step (s) and horizon (s) of the follower prediction; a follower still short of the end
/// of the ego's departure at the horizon is charged the cruise to it.
const FOLLOWER_DT_S: f64 = 0.5;
const FOLLOWER_HORIZON_S: f64 = 150.0;

/// Predicted CO2 (g, the ego's rate table) of the human followers in `input.followers` while they
/// drive behind `plan` to the stop line and on to `end_m` (the end of the ego's departure,
/// negative: past the line). The ego drives its plan as [`Plan::command`] would; each follower is
/// an IDM vehicle behind the one ahead of it that also stops for red at the line (the green
/// windows of the ego's link; after the last known window the light is taken as green) unless it
/// is too close to stop at 4.5 m/s². Deterministic.
pub fn follower_co2(
    plan: &Plan,
    input: &PlanInput,
    table: &RateTable,
    s: &PlanSettings,
    end_m: f64,
) -> f64 {
    let limit = input.speed_limit_mps.max(0.1);
    let count = input.followers.len().min(s.follower_count);
    if count == 0 {
        return 0.0;
    }
    let green = |t: f64| -> bool {
        match input.windows.last() {
            None => true,
            Some(&(_, last_end)) if t >= last_end => true,
            _ => input.windows.iter().any(|&(a, b)| t >= a && t < b),
        }
    };
    let idm = |v: f64, gap: f64, dv: f64| -> f64 {
        let desired = FOLLOWER_MIN_GAP_M
            + (v * FOLLOWER_HEADWAY_S + v * dv / (2.0 * (FOLLOWER_ACCEL * FOLLOWER_DECEL).sqrt()))
                .max(0.0);
        FOLLOWER_ACCEL * (1.0 - (v / limit).powi(4) - (desired / gap.max(0.1)).powi(2))
    };
    let (mut ego_d, mut ego_v) = (input.distance_m, input.speed_mps);
    let mut d: Vec<f64> = input.followers[..count]
        .iter()
        .map(|f| f.distance_m)
        .collect();
    let mut v: Vec<f64> = input.followers[..count]
        .iter()
        .map(|f| f.speed_mps.max(0.0))
        .collect();
    let mut done = vec![false; count];
    let mut co2 = 0.0;
    let steps = (FOLLOWER_HORIZON_S / FOLLOWER_DT_S) as usize;
    for k in 0..steps {
        let t = k as f64 * FOLLOWER_DT_S;
        let red = !green(t);
        let (mut lead_d, mut lead_v) = (ego_d, ego_v);
        for j in 0..count {
            let (dj, vj) = (d[j], v[j]);
            if done[j] {
                (lead_d, lead_v) = (dj, vj);
                continue;
            }
            let mut a = idm(vj, dj - lead_d - VEHICLE_LENGTH_M, vj - lead_v);
            if red && dj > 0.0 && vj * vj <= 2.0 * FOLLOWER_EMERGENCY_DECEL * dj.max(0.01) {
                a = a.min(idm(vj, dj, vj));
            }
            let a = a.clamp(-FOLLOWER_EMERGENCY_DECEL, FOLLOWER_ACCEL);
            let v_next = (vj + a * FOLLOWER_DT_S).max(0.0);
            let a_eff = (v_next - vj) / FOLLOWER_DT_S;
            co2 += table.rate(0.5 * (vj + v_next), a_eff) * FOLLOWER_DT_S;
            d[j] = dj - 0.5 * (vj + v_next) * FOLLOWER_DT_S;
            v[j] = v_next;
            if d[j] <= end_m {
                done[j] = true;
            }
            (lead_d, lead_v) = (d[j], v[j]);
        }
        if done.iter().all(|&x| x) {
            return co2;
        }
        // The ego follows its plan.
        let a = plan.command(ego_d.max(end_m), ego_v, t, s);
        let v_next = (ego_v + a * FOLLOWER_DT_S).clamp(0.0, limit);
        ego_d -= 0.5 * (ego_v + v_next) * FOLLOWER_DT_S;
        ego_v = v_next;
    }
    // Still on the way at the horizon: the cruise to the end at the speed limit.
    let cruise = table.rate(limit, 0.0);
    for j in 0..count {
        if !done[j] {
            co2 += cruise * (d[j] - end_m).max(0.0) / limit;
        }
    }
    co2
}

/// Fallback when no grid profile exists (e.g. too close to stop smoothly): brake to a stop at
/// the line at the firmest planned rate; SUMO's safe speed does the rest.
fn brake_plan(input: &PlanInput, v0: f64, s: &PlanSettings) -> Plan {
    Plan {
        kind: PlanKind::Stop,
        distance_m: vec![input.distance_m, 0.0],
        speed_mps: vec![v0, 0.0],
        stop_node: Some(1),
        release_s: input.release_s,
        arrival_s: input.earliest_s,
        co2_g: INF,
        lambda: s.accel_min,
    }
}

#[allow(clippy::too_many_arguments)]
fn stop_profile(
    input: &PlanInput,
    table: &RateTable,
    grid: &[f64],
    dep: &Departure,
    s: &PlanSettings,
    v0: f64,
    idle: f64,
    buffers: &mut (Vec<f64>, Vec<f64>, Vec<usize>),
) -> Option<Plan> {
    let n = grid.len();
    let stand = (input.distance_m - input.stop_distance_m.max(0.0)).max(0.0);
    let gap = input.distance_m - stand;
    let mut distance = vec![input.distance_m];
    let mut speeds = vec![v0];
    let (mut co2, mut time) = (0.0, 0.0);
    let stop_node;
    if stand >= 0.5 * s.min_stage_m {
        let stages = stage_count(stand, s.min_stage_m, s.stages);
        let ds = stand / stages as f64;
        let st = stage(table, grid, ds, s);
        let first = first_row(table, grid, v0, ds, s);
        let mut terminal = vec![INF; n];
        terminal[0] = 0.0;
        // Waiting costs idle, so time spent approaching the stop saves idle: λ = −idle.
        let path = solve(&first, &st, stages, &terminal, -idle, buffers);
        if std::env::var_os("ECORUST_PLAN_DEBUG").is_some() {
            eprintln!(
                "stop approach {stages} {ds} {:?}",
                path.as_ref().map(|p| (p.time, p.co2))
            );
        }
        let path = path?;
        co2 += path.co2;
        time += path.time;
        for (i, &b) in path.nodes.iter().enumerate() {
            distance.push(input.distance_m - ds * (i + 1) as f64);
            speeds.push(grid[b]);
        }
        stop_node = distance.len() - 1;
    } else {
        if v0 > 1.0 {
            return None; // moving and already at the place to stand: no smooth stop
        }
        stop_node = 0;
        speeds[0] = 0.0;
    }
    let t_stop = time;
    // Start again from rest over the gap to the line, then depart.
    let mut restart_d = Vec::new();
    let mut restart_v = Vec::new();
    let (mut restart_co2, mut restart_time) = (0.0, 0.0);
    let line_speed;
    if gap >= 0.5 * s.min_stage_m {
        let stages = stage_count(gap, s.min_stage_m, s.stages);
        let ds = gap / stages as f64;
        let st = stage(table, grid, ds, s);
        let first = first_row(table, grid, 0.0, ds, s);
        let path = solve(
            &first,
            &st,
            stages,
            &dep.value,
            s.time_value_g_per_s,
            buffers,
        )?;
        restart_co2 = path.co2;
        restart_time = path.time;
        for (i, &b) in path.nodes.iter().enumerate() {
            restart_d.push(stand - ds * (i + 1) as f64);
            restart_v.push(grid[b]);
        }
        line_speed = path.nodes.last().copied().unwrap_or(0);
    } else {
        line_speed = 0;
        if let Some(last) = distance.last_mut() {
            *last = (*last).max(0.0);
        }
    }
    // Wait until released, and never cross before the window opens.
    let wait = (input.release_s - t_stop)
        .max(input.earliest_s - t_stop - restart_time)
        .max(0.0);
    co2 += wait * idle + restart_co2;
    time = t_stop + wait + restart_time;
    distance.extend(restart_d);
    speeds.extend(restart_v);
    let arrival = time;
    let (after, dep_co2, _) = dep.trace(line_speed);
    co2 += dep_co2;
    distance.extend((1..=after.len()).map(|i| -dep.ds * i as f64));
    speeds.extend(after.iter().map(|&b| grid[b]));
    // Distances must decrease strictly (a zero-length stop segment is merged).
    let mut clean_d = Vec::with_capacity(distance.len());
    let mut clean_v = Vec::with_capacity(distance.len());
    let mut node = stop_node;
    for (i, (&d, &v)) in distance.iter().zip(&speeds).enumerate() {
        if let Some(&last) = clean_d.last() {
            if d >= last - 1e-9 {
                if i <= stop_node {
                    node = node.saturating_sub(1);
                }
                continue;
            }
        }
        clean_d.push(d);
        clean_v.push(v);
    }
    Some(Plan {
        kind: PlanKind::Stop,
        distance_m: clean_d,
        speed_mps: clean_v,
        stop_node: Some(node),
        release_s: t_stop + wait,
        arrival_s: arrival,
        co2_g: co2,
        lambda: s.time_value_g_per_s,
    })
}

/// Plan many vehicles in parallel (rayon); results in input order.
pub fn plan_all(
    inputs: &[PlanInput],
    tables: &[RateTable],
    s: &PlanSettings,
) -> Vec<Result<Plan, ControlError>> {
    // Departures depend only on the (rate table, speed limit): one per pair, shared.
    let mut keys: Vec<(usize, u64)> = inputs
        .iter()
        .filter(|i| {
            i.table < tables.len() && i.speed_limit_mps.is_finite() && i.speed_limit_mps > 0.0
        })
        .map(|i| (i.table, i.speed_limit_mps.to_bits()))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    let departures: std::collections::HashMap<(usize, u64), Departure> = keys
        .par_iter()
        .map(|&(t, limit)| {
            (
                (t, limit),
                departure(
                    &tables[t],
                    &speed_grid(f64::from_bits(limit), s.speed_step),
                    s,
                ),
            )
        })
        .collect();
    inputs
        .par_iter()
        .with_min_len(4)
        .map(|input| {
            let table = checked_table(input, tables)?;
            match departures.get(&(input.table, input.speed_limit_mps.to_bits())) {
                Some(dep) => plan_with(input, table, dep, s),
                None => plan_vehicle(input, tables, s),
            }
        })
        .collect()
}

/// Queue model of [`arrival`].
#[derive(Clone, Debug)]
pub struct QueueSettings {
    /// Saturation headway between queued vehicles crossing the stop line (s).
    pub saturation_headway_s: f64,
    /// Time from the green onset to the crossing of the vehicle at the head of the queue (s).
    pub startup_s: f64,
    /// Acceleration of the (human) vehicles ahead when predicting their crossing (m/s²).
    pub human_accel: f64,
    /// Road length of one queued vehicle (m).
    pub spacing_m: f64,
    /// A vehicle slower than this is counted as standing (m/s).
    pub standing_mps: f64,
    /// Do not plan to cross later than this before the end of green (s).
    pub green_margin_s: f64,
    /// A moving (planned) vehicle crosses no earlier than this after the green onset (s).
    pub ego_lead_s: f64,
    /// Headway behind a vehicle that crosses without having stopped (s).
    pub moving_headway_s: f64,
}

impl Default for QueueSettings {
    fn default() -> Self {
        Self {
            saturation_headway_s: 2.8,
            startup_s: 4.0,
            human_accel: 1.5,
            spacing_m: 7.5,
            standing_mps: 0.5,
            green_margin_s: 1.0,
            ego_lead_s: 1.0,
            moving_headway_s: 1.5,
        }
    }
}

/// A vehicle ahead in the ego's lane: distance to the stop line (m) and speed (m/s), and, for
/// a controlled vehicle whose plan glides or cruises through (not a stop plan), its planned
/// stop-line crossing time (s from now; `NaN` when not known).
#[derive(Clone, Copy, Debug)]
pub struct Ahead {
    pub distance_m: f64,
    pub speed_mps: f64,
    pub planned_s: f64,
}

impl Ahead {
    /// A vehicle seen by detection only (no plan known).
    pub fn detected(distance_m: f64, speed_mps: f64) -> Self {
        Self {
            distance_m,
            speed_mps,
            planned_s: f64::NAN,
        }
    }
}

/// Time to cover `distance` from speed `v` accelerating at `a` up to `limit`, then cruising.
pub fn kinematic_time(distance: f64, v: f64, limit: f64, a: f64) -> f64 {
    let v = v.clamp(0.0, limit);
    let accel_distance = (limit * limit - v * v) / (2.0 * a);
    if distance <= accel_distance {
        ((v * v + 2.0 * a * distance).sqrt() - v) / a
    } else {
        (limit - v) / a + (distance - accel_distance) / limit.max(0.1)
    }
}

/// First time ≥ `t_min` inside a green window (`(start, end)` pairs, relative to now, sorted);
/// a vehicle that waits for the onset crosses `startup` after it. `(time, window index)`;
/// `None` beyond the last window.
fn place(t_min: f64, windows: &[(f64, f64)], startup: f64, margin: f64) -> Option<(f64, usize)> {
    for (index, &(start, end)) in windows.iter().enumerate() {
        let t = t_min.max(if start > 0.0 { start + startup } else { start });
        if t <= end - margin {
            return Some((t, index));
        }
    }
    None
}

/// The ego's [`PlanInput`] from the vehicles ahead in its lane (front first, any order accepted)
/// and the green windows of its signal link (relative to now).
#[allow(clippy::too_many_arguments)]
pub fn arrival(
    distance_m: f64,
    speed_mps: f64,
    speed_limit_mps: f64,
    table: usize,
    ahead: &[Ahead],
    windows: &[(f64, f64)],
    q: &QueueSettings,
    s: &PlanSettings,
) -> PlanInput {
    let limit = speed_limit_mps.max(0.1);
    let mut sorted: Vec<Ahead> = ahead
        .iter()
        .copied()
        .filter(|v| v.distance_m < distance_m)
        .collect();
    sorted.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
    let mut t_prev = -INF;
    let mut v_prev = limit;
    let mut window_prev = usize::MAX;
    let mut waiting = 0usize;
    let mut prev_waited = false;
    let last_window = windows.len();
    for vehicle in &sorted {
        let t_kin = kinematic_time(vehicle.distance_m, vehicle.speed_mps, limit, q.human_accel);
        let headway = if prev_waited {
            q.saturation_headway_s
        } else {
            q.moving_headway_s
        };
        // A cooperative vehicle ahead that plans to glide through crosses when it planned to
        // (no earlier than the one ahead of it allows, inside a green, led in like the ego).
        let planned = s.cooperative && vehicle.planned_s.is_finite() && vehicle.planned_s >= 0.0;
        let (t_min, startup) = if planned {
            (vehicle.planned_s.max(t_prev + headway), q.ego_lead_s)
        } else {
            (t_kin.max(t_prev + headway), q.startup_s)
        };
        let (t, w) = place(t_min, windows, startup, 0.0)
            .unwrap_or((t_min.max(windows.last().map_or(0.0, |w| w.1)), last_window));
        if w != window_prev {
            waiting = 0;
        }
        let waits = if planned {
            t > t_min + 1.0
        } else {
            t > t_kin + 1.0
        };
        prev_waited = waits;
        v_prev = if waits {
            let x = waiting as f64 * q.spacing_m + 1.0;
            waiting += 1;
            (2.0 * q.human_accel * x).sqrt().min(limit)
        } else {
            (vehicle.speed_mps.powi(2) + 2.0 * q.human_accel * vehicle.distance_m)
                .sqrt()
                .min(limit)
        };
        t_prev = t;
        window_prev = w;
    }
    let t_kin = kinematic_time(distance_m, speed_mps, limit, s.accel_max);
    let headway = if prev_waited {
        q.saturation_headway_s
    } else {
        q.moving_headway_s
    };
    let t_min = t_kin.max(t_prev + headway);
    let (earliest, w, latest) = match place(t_min, windows, q.ego_lead_s, q.green_margin_s) {
        Some((t, w)) => (t, w, windows[w].1 - q.green_margin_s),
        None => (
            t_min.max(windows.last().map_or(0.0, |w| w.1)),
            last_window,
            INF,
        ),
    };
    let same = w == window_prev;
    let cap = if same && t_prev.is_finite() {
        (v_prev + q.human_accel * q.saturation_headway_s).min(limit)
    } else {
        limit
    };
    let standing = if same { waiting } else { 0 };
    let stop_distance = standing as f64 * q.spacing_m;
    let restart = (2.0 * stop_distance.max(1.0) / s.accel_max).sqrt();
    PlanInput {
        distance_m,
        speed_mps,
        speed_limit_mps: limit,
        table,
        earliest_s: earliest,
        latest_s: latest,
        arrival_speed_cap_mps: cap,
        stop_distance_m: stop_distance.min(distance_m),
        release_s: (earliest - restart).max(0.0),
        followers: Vec::new(),
        windows: windows.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A physical rate model of a passenger car: idle 0.5 g/s plus 0.3 g/s per W/kg of positive
    /// tractive power (rolling 0.1 m/s², drag 0.0003 v³), and, as the neural MOVES surrogates
    /// have it, crawling (0 < v < 3 m/s) at about twice idle.
    fn table() -> RateTable {
        let (speeds, accels) = (41, 51);
        let mut values = Vec::new();
        for i in 0..speeds {
            let v = i as f64 * 0.5;
            for j in 0..accels {
                let a = -3.0 + j as f64 * 0.1;
                let power = v * (a + 0.1) + 0.0003 * v * v * v;
                let crawl = if v > 0.0 && v < 3.0 { 0.5 } else { 0.0 };
                values.push(0.5 + 0.3 * power.max(0.0) + crawl);
            }
        }
        RateTable::new(0.5, -3.0, 0.1, speeds, accels, values).unwrap_or_else(|_| unreachable!())
    }

    fn input(distance: f64, speed: f64, earliest: f64) -> PlanInput {
        PlanInput {
            distance_m: distance,
            speed_mps: speed,
            speed_limit_mps: 14.0,
            table: 0,
            earliest_s: earliest,
            latest_s: INF,
            arrival_speed_cap_mps: 14.0,
            stop_distance_m: 0.0,
            release_s: (earliest - 1.0).max(0.0),
            followers: Vec::new(),
            windows: Vec::new(),
        }
    }

    /// A rate table of `rate(v, a)` on the grid of [`table`].
    fn table_of(rate: impl Fn(f64, f64) -> f64) -> RateTable {
        let (speeds, accels) = (41, 51);
        let values = (0..speeds)
            .flat_map(|i| (0..accels).map(move |j| (i as f64 * 0.5, -3.0 + j as f64 * 0.1)))
            .map(|(v, a)| rate(v, a))
            .collect();
        RateTable::new(0.5, -3.0, 0.1, speeds, accels, values).unwrap_or_else(|_| unreachable!())
    }

    #[test]
    fn the_exit_rule_departs_as_the_rates_price_acceleration() -> Result<(), ControlError> {
        let s = PlanSettings::default();
        // Only time costs (a flat 1 g/s): the fastest departure, at the planned bound less the
        // 1-m/s grid (from rest over the 9.8-m first stage, 6 m/s: 36 / 19.6 = 1.84 m/s²).
        let flat = [table_of(|_, _| 1.0)];
        let mut rule = ExitRule::default();
        let fast = rule.accel(&flat, 0, 14.0, 0.0, &s)?;
        assert!((fast - 36.0 / 19.6).abs() < 1e-9, "{fast}");
        // Acceleration above 0.8 m/s² costs 20 g/s more: the departure is as gentle as the
        // stretch allows (it reaches the limit at its end, 1 m/s² on average).
        let gentle_rates = [table_of(|_, a| 1.0 + if a > 0.8 { 20.0 } else { 0.0 })];
        let mut rule = ExitRule::default();
        let gentle = rule.accel(&gentle_rates, 0, 14.0, 0.0, &s)?;
        assert!(gentle > 0.0 && gentle <= 1.25, "{gentle}");
        for v in [2.0, 5.5, 9.0] {
            let a = rule.accel(&gentle_rates, 0, 14.0, v, &s)?;
            let b = ExitRule::default().accel(&flat, 0, 14.0, v, &s)?;
            // Never faster than the time-only departure; slower where the grid leaves room (at
            // 9 m/s both take the next grid speed, 10 m/s, in the 9.8-m stage).
            assert!(
                a > 0.0 && a <= b + 1e-12 && (v > 6.0 || a < b),
                "at {v} m/s: {a} against {b}"
            );
        }
        // At the limit it holds it; above, it slows toward it; a table that does not exist is an error.
        assert_eq!(rule.accel(&gentle_rates, 0, 14.0, 14.0, &s)?, 0.0);
        assert!(rule.accel(&gentle_rates, 0, 14.0, 15.0, &s)? < 0.0);
        assert!(rule.accel(&gentle_rates, 3, 14.0, 5.0, &s).is_err());
        assert!(rule.accel(&gentle_rates, 0, f64::NAN, 5.0, &s).is_err());
        Ok(())
    }

    #[test]
    fn the_past_the_line_command_takes_the_cap_then_the_dp_then_the_rule(
    ) -> Result<(), ControlError> {
        let flat = [table_of(|_, _| 1.0)];
        let mut rule = ExitRule::default();
        // The rule: toward the limit at (limit − v) / tau, at most departure_accel (1 m/s²).
        let s = PlanSettings::default();
        assert_eq!(rule.command(&flat, 0, 14.0, 0.0, &s)?, 1.0);
        assert!((rule.command(&flat, 0, 14.0, 13.5, &s)? - 0.5).abs() < 1e-12);
        assert_eq!(rule.command(&flat, 0, 14.0, 30.0, &s)?, s.accel_min);
        // exit_dp: the departure DP's first stage (the known answer of the test above).
        let dp = PlanSettings {
            exit_dp: true,
            ..s.clone()
        };
        assert!((rule.command(&flat, 0, 14.0, 0.0, &dp)? - 36.0 / 19.6).abs() < 1e-9);
        // The cap overrides both.
        let capped = PlanSettings {
            exit_accel: 0.75,
            ..dp.clone()
        };
        assert_eq!(rule.command(&flat, 0, 14.0, 0.0, &capped)?, 0.75);
        assert!((rule.command(&flat, 0, 14.0, 13.5, &capped)? - 0.5).abs() < 1e-12);
        assert!(PlanSettings {
            exit_accel: -1.0,
            ..s.clone()
        }
        .validate()
        .is_err());
        assert!(PlanSettings {
            exit_accel: f64::INFINITY,
            ..s
        }
        .validate()
        .is_err());
        Ok(())
    }

    #[test]
    fn rate_table_is_bilinear_and_rejects_bad_shapes() {
        let t = RateTable::new(1.0, -1.0, 1.0, 2, 3, vec![0.0, 1.0, 2.0, 1.0, 2.0, 3.0])
            .unwrap_or_else(|_| unreachable!());
        assert!((t.rate(0.5, 0.5) - 2.0).abs() < 1e-12);
        assert!((t.rate(5.0, -9.0) - 1.0).abs() < 1e-12); // clamped
        assert!(RateTable::new(1.0, -1.0, 1.0, 2, 3, vec![0.0; 5]).is_err());
        assert!(RateTable::new(1.0, -1.0, 1.0, 2, 2, vec![0.0, f64::NAN, 0.0, 0.0]).is_err());
    }

    #[test]
    fn free_road_cruises_at_the_limit() {
        let s = PlanSettings::default();
        let plan = plan_vehicle(&input(300.0, 14.0, 0.0), &[table()], &s)
            .unwrap_or_else(|_| unreachable!());
        assert_eq!(plan.kind, PlanKind::Free);
        assert!(
            plan.speed_mps.iter().all(|&v| v > 13.0),
            "{:?}",
            plan.speed_mps
        );
        assert!((plan.arrival_s - 300.0 / 14.0).abs() < 1.0);
    }

    #[test]
    fn constant_speed_arrival_at_green_onset() {
        // 300 m, 10 m/s, green opens in 30 s: holding 10 m/s arrives exactly at the onset.
        let s = PlanSettings::default();
        let mut i = input(300.0, 10.0, 30.0);
        i.speed_limit_mps = 14.0;
        let plan = plan_vehicle(&i, &[table()], &s).unwrap_or_else(|_| unreachable!());
        assert_eq!(plan.kind, PlanKind::Glide);
        assert!(
            plan.arrival_s >= 30.0 - 1e-6 && plan.arrival_s < 31.5,
            "{}",
            plan.arrival_s
        );
        let approach: Vec<f64> = plan
            .speed_mps
            .iter()
            .zip(&plan.distance_m)
            .filter(|(_, d)| **d >= 0.0)
            .map(|(v, _)| *v)
            .collect();
        let spread = approach
            .iter()
            .fold(0.0_f64, |m, v| m.max((v - 10.0).abs()));
        assert!(spread <= 1.0, "speeds {approach:?}");
    }

    #[test]
    fn a_distance_price_moves_the_slow_part_of_a_glide_toward_the_line() {
        // 250 m at the limit with the green 45 s away and stopping not allowed: the glide must
        // lose about 27 s. Priced, it spends its slow seconds nearer the line, crosses in the same
        // window, and its own CO2 is no lower than the unpriced optimum's (up to the time bins).
        // A price of 10 g/s per km is 2.5 g/s at the approach's start, 0 at the line.
        let i = input(250.0, 14.0, 45.0);
        let plain = PlanSettings {
            allow_stop: false,
            ..PlanSettings::default()
        };
        let priced = PlanSettings {
            distance_price_g_per_s_km: 10.0,
            ..plain.clone()
        };
        let a = plan_vehicle(&i, &[table()], &plain).unwrap_or_else(|_| unreachable!());
        let b = plan_vehicle(&i, &[table()], &priced).unwrap_or_else(|_| unreachable!());
        // Seconds before the line weighted by their distance from it (the price of either plan
        // at the same rate): lower when the slow part is nearer the line.
        let distance_seconds = |p: &Plan| distance_price(p, &priced);
        assert_eq!((a.kind, b.kind), (PlanKind::Glide, PlanKind::Glide));
        for p in [&a, &b] {
            assert!(
                p.arrival_s >= 45.0 - 1e-6 && p.arrival_s <= 45.0 + plain.slack_s,
                "{}",
                p.arrival_s
            );
        }
        assert!(
            distance_seconds(&b) < 0.9 * distance_seconds(&a),
            "priced {} m·s against {} m·s: {:?} / {:?}",
            distance_seconds(&b),
            distance_seconds(&a),
            b.speed_mps,
            a.speed_mps
        );
        assert!(
            b.co2_g >= a.co2_g - 0.5,
            "priced {} g, plain {} g",
            b.co2_g,
            a.co2_g
        );
        // The reported CO2 is the profile's own, not the priced objective.
        let own: f64 = b
            .distance_m
            .windows(2)
            .zip(b.speed_mps.windows(2))
            .filter(|(d, _)| d[1] >= 0.0)
            .map(|(d, v)| {
                transition(&table(), v[0], v[1], d[0] - d[1], &priced).map_or(0.0, |x| x.0)
            })
            .sum();
        assert!(
            own <= b.co2_g + 1e-6,
            "approach CO2 {own} g within the plan's {} g",
            b.co2_g
        );
        assert!(PlanSettings {
            distance_price_g_per_s_km: -1.0,
            ..plain
        }
        .validate()
        .is_err());
    }

    #[test]
    fn stops_when_the_wait_is_long() {
        // 40 m before the line at 10 m/s with 60 s to wait: gliding that slowly is impossible
        // or dearer than a clean stop.
        let s = PlanSettings::default();
        let plan = plan_vehicle(&input(40.0, 10.0, 60.0), &[table()], &s)
            .unwrap_or_else(|_| unreachable!());
        assert_eq!(plan.kind, PlanKind::Stop);
        assert!(plan.arrival_s >= 60.0 - 1.5);
    }

    /// A plan from `input` with the glide or the stop forced (the choice itself is what the
    /// follower weight changes).
    fn forced(input: &PlanInput, stop: bool) -> Plan {
        let s = PlanSettings::default();
        let t = table();
        let grid = speed_grid(input.speed_limit_mps, s.speed_step);
        let dep = departure(&t, &grid, &s);
        if stop {
            let mut buffers = (Vec::new(), Vec::new(), Vec::new());
            stop_profile(
                input,
                &t,
                &grid,
                &dep,
                &s,
                input.speed_mps,
                t.rate(0.0, 0.0),
                &mut buffers,
            )
            .unwrap_or_else(|| unreachable!())
        } else {
            plan_with(
                input,
                &t,
                &dep,
                &PlanSettings {
                    allow_stop: false,
                    ..s
                },
            )
            .unwrap_or_else(|_| unreachable!())
        }
    }

    #[test]
    fn followers_on_a_free_road_cost_their_cruise() {
        // Ego and one follower 30 m behind, both at the 14-m/s limit, always green: the follower
        // cruises the 330 m to the end of the departure (300 m + 30 m behind + 0 past the plan's
        // end, which the follower reaches at the limit): CO2 ≈ cruise rate × distance / speed.
        let mut ego = input(300.0, 14.0, 0.0);
        ego.followers = vec![Ahead::detected(330.0, 14.0)];
        let plan = plan_vehicle(&ego, &[table()], &PlanSettings::default())
            .unwrap_or_else(|_| unreachable!());
        let end = plan.distance_m.last().copied().unwrap_or(0.0);
        let expected = table().rate(14.0, 0.0) * (330.0 - end) / 14.0;
        let got = follower_co2(&plan, &ego, &table(), &PlanSettings::default(), end);
        assert!(
            (got - expected).abs() < 0.05 * expected,
            "{got} vs {expected}"
        );
        // No followers: nothing to add.
        assert_eq!(
            follower_co2(
                &plan,
                &input(300.0, 14.0, 0.0),
                &table(),
                &PlanSettings::default(),
                end
            ),
            0.0
        );
    }

    #[test]
    fn a_stopping_leader_costs_its_followers_more_than_a_glide() {
        // Red for 20 s, then green for 40 s; ego 200 m before the line at 14 m/s, two humans
        // behind at 14 m/s. Gliding lets them roll through behind it; stopping makes them stop too.
        let mut ego = input(200.0, 14.0, 20.0);
        ego.latest_s = 60.0;
        ego.windows = vec![(20.0, 60.0), (110.0, 150.0)];
        ego.followers = vec![Ahead::detected(230.0, 14.0), Ahead::detected(260.0, 14.0)];
        let (glide, stop) = (forced(&ego, false), forced(&ego, true));
        assert_eq!((glide.kind, stop.kind), (PlanKind::Glide, PlanKind::Stop));
        let end = departure_end(&glide, &stop);
        let s = PlanSettings::default();
        let (behind_glide, behind_stop) = (
            follower_co2(&glide, &ego, &table(), &s, end),
            follower_co2(&stop, &ego, &table(), &s, end),
        );
        assert!(
            behind_glide > 0.0 && behind_stop > behind_glide,
            "glide {behind_glide} stop {behind_stop}"
        );
        // Deterministic.
        assert_eq!(behind_stop, follower_co2(&stop, &ego, &table(), &s, end));
    }

    #[test]
    fn the_follower_cost_can_turn_a_stop_into_a_glide() {
        // 60 m before the line at 8 m/s, green from 30 s to 60 s: alone the ego stops (its own
        // CO2: 56 g against 62 g gliding); the four humans 20 m apart behind it emit 338 g behind
        // the stop and 309 g behind the glide, so with them the glide wins (371 g < 394 g).
        let mut ego = input(60.0, 8.0, 30.0);
        ego.latest_s = 60.0;
        ego.windows = vec![(30.0, 60.0), (120.0, 150.0)];
        ego.followers = (1..=4)
            .map(|k| Ahead::detected(60.0 + 20.0 * k as f64, 8.0))
            .collect();
        // Without the stop penalty (the choice here is between own and followers' CO2 only).
        let own = PlanSettings {
            stop_penalty_g: 0.0,
            ..PlanSettings::default()
        };
        let alone = plan_vehicle(&ego, &[table()], &own).unwrap_or_else(|_| unreachable!());
        let platoon = PlanSettings {
            follower_weight: 1.0,
            ..own
        };
        let with = plan_vehicle(&ego, &[table()], &platoon).unwrap_or_else(|_| unreachable!());
        assert_eq!(alone.kind, PlanKind::Stop);
        assert_eq!(with.kind, PlanKind::Glide);
        assert!(with.arrival_s >= 30.0 - 1e-6 && with.arrival_s <= 60.0);
    }

    /// The plan of `ego` alone with the default settings but `stop_penalty_g = penalty`.
    fn with_stop_penalty(ego: &PlanInput, penalty: f64) -> Plan {
        let s = PlanSettings {
            stop_penalty_g: penalty,
            ..PlanSettings::default()
        };
        plan_vehicle(ego, &[table()], &s).unwrap_or_else(|_| unreachable!())
    }

    #[test]
    fn the_stop_penalty_turns_a_stop_into_a_glide_only_beyond_the_difference() {
        // The case above alone: the stop wins by the difference of the two profiles' own CO2
        // (≈ 6 g). A penalty below that difference keeps the stop; one clearly above it gives
        // the glide. (Not "just above": the timed DP's branch and bound prunes against the
        // stop's CO2 + penalty with a bound that is exact only up to its time bins, here ≈ 2 g.)
        let mut ego = input(60.0, 8.0, 30.0);
        ego.latest_s = 60.0;
        let (glide, stop) = (forced(&ego, false), forced(&ego, true));
        let gap = glide.co2_g - stop.co2_g;
        assert!(gap > 1.0, "{gap}");
        let with = |penalty: f64| with_stop_penalty(&ego, penalty);
        assert_eq!(with(0.0).kind, PlanKind::Stop);
        assert_eq!(with(gap - 0.5).kind, PlanKind::Stop);
        let glides = with(gap + 3.0);
        assert_eq!(glides.kind, PlanKind::Glide);
        assert!((glides.co2_g - glide.co2_g).abs() < 1e-6 * glide.co2_g.max(1.0));
    }

    #[test]
    fn a_negative_stop_penalty_turns_a_glide_into_a_stop_only_beyond_the_difference() {
        // 200 m out at 14 m/s, green from 25 s: alone the ego glides (its own CO2 is below the
        // stop's). A negative penalty (a price on the glide) smaller than the difference keeps
        // the glide; one clearly beyond it gives the stop profile, unchanged.
        let ego = input(200.0, 14.0, 25.0);
        let (glide, stop) = (forced(&ego, false), forced(&ego, true));
        let gap = stop.co2_g - glide.co2_g;
        assert!(gap > 1.0, "{gap}");
        let with = |penalty: f64| with_stop_penalty(&ego, penalty);
        assert_eq!(with(0.0).kind, PlanKind::Glide);
        assert_eq!(with(-(gap - 0.5)).kind, PlanKind::Glide);
        let stops = with(-(gap + 3.0));
        assert_eq!(stops.kind, PlanKind::Stop);
        assert!((stops.co2_g - stop.co2_g).abs() < 1e-6 * stop.co2_g.max(1.0));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(PlanSettings {
                stop_penalty_g: bad,
                ..PlanSettings::default()
            }
            .validate()
            .is_err());
        }
    }

    #[test]
    fn followers_stop_for_red_when_their_leader_is_through() {
        // The ego crosses at once (always green for it in the plan), the follower 150 m behind
        // meets a red from 5 s to 45 s: it must wait, so it emits more than on an open road.
        let mut ego = input(100.0, 14.0, 0.0);
        ego.followers = vec![Ahead::detected(250.0, 14.0)];
        let plan = plan_vehicle(&ego, &[table()], &PlanSettings::default())
            .unwrap_or_else(|_| unreachable!());
        let end = plan.distance_m.last().copied().unwrap_or(0.0);
        let open = follower_co2(&plan, &ego, &table(), &PlanSettings::default(), end);
        ego.windows = vec![(0.0, 5.0), (45.0, 90.0), (135.0, 180.0)];
        let red = follower_co2(&plan, &ego, &table(), &PlanSettings::default(), end);
        assert!(
            red > open + 10.0 * table().rate(0.0, 0.0),
            "red {red} open {open}"
        );
    }

    #[test]
    fn never_crosses_before_the_window() {
        let s = PlanSettings::default();
        for &(d, v, t) in &[
            (200.0, 14.0, 25.0),
            (120.0, 8.0, 40.0),
            (60.0, 3.0, 10.0),
            (500.0, 14.0, 70.0),
        ] {
            let plan =
                plan_vehicle(&input(d, v, t), &[table()], &s).unwrap_or_else(|_| unreachable!());
            assert!(
                plan.arrival_s >= t - 1e-6,
                "{d} {v} {t}: {}",
                plan.arrival_s
            );
        }
    }

    #[test]
    fn command_follows_the_plan_and_holds_at_the_stop() {
        let s = PlanSettings::default();
        let plan = plan_vehicle(&input(40.0, 10.0, 60.0), &[table()], &s)
            .unwrap_or_else(|_| unreachable!());
        let a = plan.command(40.0, 10.0, 0.0, &s);
        assert!(a < 0.0, "{a} {plan:?}");
        if let Some(node) = plan.stop_node {
            assert_eq!(
                plan.command(plan.distance_m[node], 0.0, 1.0, &s),
                s.accel_min,
                "{plan:?}"
            );
        }
    }

    #[test]
    fn the_departure_reaches_the_limit_from_every_line_speed() {
        // Every speed limit from 5 to 30 m/s on the three grids: from each grid speed the traced
        // departure ends at the limit, at a finite value. Before the fix the 1-m/s grid failed
        // below about 10.5 m/s (20 mph = 8.94 m/s: only from the limit itself).
        let (t, mut failures) = (table(), Vec::new());
        for step in [1.0, 0.5, 0.25] {
            let s = PlanSettings {
                speed_step: step,
                ..PlanSettings::default()
            };
            for k in 0..=100 {
                let limit = 5.0 + 0.25 * k as f64;
                let grid = speed_grid(limit, step);
                let dep = departure(&t, &grid, &s);
                for a in 0..grid.len() - 1 {
                    let (nodes, _, _) = dep.trace(a);
                    if !dep.value[a].is_finite() || nodes.last() != Some(&(grid.len() - 1)) {
                        failures.push((step, limit, a));
                    }
                }
            }
        }
        assert!(
            failures.is_empty(),
            "{} failures, first {:?}",
            failures.len(),
            &failures[..failures.len().min(5)]
        );
    }

    #[test]
    fn a_vehicle_standing_at_the_line_of_a_20_mph_approach_starts_on_green() {
        // 0.75 m before the line, standing, green now, limit 8.94 m/s: before the fix the plan
        // was the single node (0 m, 0 m/s) and its command 0, for ever.
        let s = PlanSettings::default();
        for distance in [0.3, 0.75, 1.5, 3.0, 6.0] {
            let mut i = input(distance, 0.0, 0.0);
            i.speed_limit_mps = 8.9408;
            i.arrival_speed_cap_mps = 8.9408;
            let plan = plan_vehicle(&i, &[table()], &s).unwrap_or_else(|_| unreachable!());
            let last = plan.speed_mps.last().copied().unwrap_or(0.0);
            assert!((last - 8.9408).abs() < 1e-9, "{distance} m: {plan:?}");
            let command = plan.command(distance, 0.0, 0.0, &s);
            assert!(command > 0.5, "{distance} m: command {command}, {plan:?}");
        }
    }

    #[test]
    fn a_released_vehicle_starts_even_if_it_stopped_short_of_its_stop_node() {
        // Stop 40 m out, released at 20 s. Standing 0.3 m short of the node, before its release
        // it holds; after it, it starts (before the fix it kept braking on the last metres of
        // the stage into the stop until the next re-plan).
        let s = PlanSettings::default();
        let plan = plan_vehicle(&input(80.0, 10.0, 60.0), &[table()], &s)
            .unwrap_or_else(|_| unreachable!());
        assert_eq!(plan.kind, PlanKind::Stop, "{plan:?}");
        let node = plan.stop_node.unwrap_or_else(|| unreachable!());
        let short = plan.distance_m[node] + 0.3;
        assert_eq!(plan.command(short, 0.0, 0.0, &s), s.accel_min);
        let released = plan.command(short, 0.0, plan.release_s + 0.5, &s);
        assert!(released > 0.0, "{released} {plan:?}");
        assert!(plan.command(plan.distance_m[node], 0.0, plan.release_s + 0.5, &s) > 0.0);
    }

    #[test]
    fn queue_delays_the_window() {
        let s = PlanSettings::default();
        let q = QueueSettings::default();
        let windows = [(20.0, 50.0), (110.0, 140.0)];
        let ahead: Vec<Ahead> = (0..5)
            .map(|k| Ahead::detected(1.0 + 7.5 * k as f64, 0.0))
            .collect();
        let alone = arrival(200.0, 14.0, 14.0, 0, &[], &windows, &q, &s);
        let queued = arrival(200.0, 14.0, 14.0, 0, &ahead, &windows, &q, &s);
        assert!((alone.earliest_s - (20.0 + q.ego_lead_s)).abs() < 1e-9);
        assert!(
            (queued.earliest_s - (20.0 + q.startup_s + 5.0 * q.saturation_headway_s)).abs() < 1e-9
        );
        assert!((queued.stop_distance_m - 5.0 * 7.5).abs() < 1e-9);
        assert!(queued.arrival_speed_cap_mps < 14.0);
        // Too many to clear this green: the next one.
        let long: Vec<Ahead> = (0..20)
            .map(|k| Ahead::detected(1.0 + 7.5 * k as f64, 0.0))
            .collect();
        let late = arrival(300.0, 14.0, 14.0, 0, &long, &windows, &q, &s);
        assert!(late.earliest_s >= 110.0);
    }

    #[test]
    fn a_cooperative_leader_crosses_when_it_planned() {
        // Red until 20 s. The leader, 100 m out at 5 m/s, plans to glide through at 22 s. As a
        // human it is predicted to cross after its start-up at 24 s and the ego a saturation
        // headway later; with its plan known it crosses at 22 s and the ego follows at the
        // moving headway. A leader that plans a time before the green is held to the onset.
        let windows = [(20.0, 50.0), (110.0, 140.0)];
        let q = QueueSettings::default();
        let leader = Ahead {
            planned_s: 22.0,
            ..Ahead::detected(100.0, 5.0)
        };
        let plain = PlanSettings {
            cooperative: false,
            ..PlanSettings::default()
        };
        let cooperative = PlanSettings::default();
        let human = arrival(200.0, 10.0, 14.0, 0, &[leader], &windows, &q, &plain);
        let coop = arrival(200.0, 10.0, 14.0, 0, &[leader], &windows, &q, &cooperative);
        assert!((human.earliest_s - (20.0 + q.startup_s + q.saturation_headway_s)).abs() < 1e-9);
        assert!((coop.earliest_s - (22.0 + q.moving_headway_s)).abs() < 1e-9);
        assert_eq!(
            coop.stop_distance_m, 0.0,
            "a gliding leader leaves no queue to stop behind"
        );
        let early = Ahead {
            planned_s: 5.0,
            ..leader
        };
        let held = arrival(200.0, 10.0, 14.0, 0, &[early], &windows, &q, &cooperative);
        assert!((held.earliest_s - (20.0 + q.ego_lead_s + q.saturation_headway_s)).abs() < 1e-9);
        // Unknown plans (NaN) fall back to the queue model.
        let unknown = arrival(
            200.0,
            10.0,
            14.0,
            0,
            &[Ahead::detected(100.0, 5.0)],
            &windows,
            &q,
            &cooperative,
        );
        assert_eq!(unknown.earliest_s, human.earliest_s);
    }

    /// Deterministic spread of plan inputs (free, glide, stop, queued, near the line).
    fn spread(count: usize) -> Vec<PlanInput> {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..count)
            .map(|_| {
                let limit = 11.0 + 8.0 * next();
                let distance = 300.0 * next();
                let speed = limit * next();
                let earliest = 60.0 * next() * next();
                let window = 10.0 + 30.0 * next();
                let queued = (6.0 * next()).floor() * 7.5;
                PlanInput {
                    distance_m: distance,
                    speed_mps: speed,
                    speed_limit_mps: limit,
                    table: 0,
                    earliest_s: earliest,
                    latest_s: if next() < 0.3 { INF } else { earliest + window },
                    arrival_speed_cap_mps: if queued > 0.0 { limit * next() } else { limit },
                    stop_distance_m: queued.min(distance),
                    release_s: (earliest - 1.0).max(0.0),
                    followers: Vec::new(),
                    windows: Vec::new(),
                }
            })
            .collect()
    }

    /// Timing and fingerprint of `plan_vehicle` on [`spread`] (`cargo test --release -p
    /// ecorust-control plan_timing -- --ignored --nocapture`; `ECORUST_PLAN_GOLDEN=FILE` writes the
    /// plans to FILE, or compares with it when it exists; `ECORUST_PLAN_SETTINGS` as below).
    #[test]
    #[ignore]
    fn plan_timing() {
        // `ECORUST_PLAN_SETTINGS="speed_step=0.25,tube_mps=2"` times other settings.
        let mut s = PlanSettings::default();
        for pair in std::env::var("ECORUST_PLAN_SETTINGS")
            .unwrap_or_default()
            .split(',')
        {
            match pair.split_once('=') {
                Some(("speed_step", v)) => s.speed_step = v.parse().unwrap_or(s.speed_step),
                Some(("tube_mps", v)) => s.tube_mps = v.parse().unwrap_or(s.tube_mps),
                Some(("coarse_step", v)) => s.coarse_step = v.parse().unwrap_or(s.coarse_step),
                Some(("time_step_s", v)) => s.time_step_s = v.parse().unwrap_or(s.time_step_s),
                _ => {}
            }
        }
        let (tables, inputs) = (vec![table()], spread(4000));
        let started = std::time::Instant::now();
        let mut by = std::collections::BTreeMap::new();
        let plans: Vec<Plan> = inputs
            .iter()
            .map(|i| {
                let t = std::time::Instant::now();
                let p = plan_vehicle(i, &tables, &s).unwrap_or_else(|_| unreachable!());
                let e = by
                    .entry((p.kind.code(), i.speed_mps < 0.5))
                    .or_insert((0usize, 0.0));
                e.0 += 1;
                e.1 += t.elapsed().as_secs_f64();
                p
            })
            .collect();
        let elapsed = started.elapsed().as_secs_f64();
        for ((kind, standing), (count, time)) in &by {
            eprintln!("kind {kind} standing {standing}: {count} plans, {:.0} µs each, {:.0} % of the time", 1e6 * time / *count as f64, 100.0 * time / elapsed);
        }
        let mut kinds = [0usize; 3];
        for p in &plans {
            kinds[p.kind.code() as usize] += 1;
        }
        eprintln!(
            "{:.1} µs per plan over {} plans (free/glide/stop {kinds:?}); {:.2} g per plan (finite ones, summed over all plans)",
            1e6 * elapsed / plans.len() as f64,
            plans.len(),
            plans
                .iter()
                .map(|p| p.co2_g)
                .filter(|c| c.is_finite())
                .sum::<f64>()
                / plans.len() as f64
        );
        let text: String = plans
            .iter()
            .map(|p| {
                format!(
                    "{} {:?} {:?} {:.9} {:.9}\n",
                    p.kind.code(),
                    p.distance_m,
                    p.speed_mps,
                    p.arrival_s,
                    p.co2_g
                )
            })
            .collect();
        if let Some(path) = std::env::var_os("ECORUST_PLAN_GOLDEN") {
            match std::fs::read_to_string(&path) {
                Ok(old) => {
                    let differ = old
                        .lines()
                        .zip(text.lines())
                        .filter(|(a, b)| a != b)
                        .count();
                    eprintln!("{differ} of {} plans differ from {path:?}", plans.len());
                }
                Err(_) => std::fs::write(&path, &text).unwrap_or_else(|_| unreachable!()),
            }
        }
    }

    #[test]
    fn a_plan_holds_only_while_its_inputs_do() {
        let s = PlanSettings::default();
        let old = input(200.0, 10.0, 30.0);
        let plan = plan_vehicle(&old, &[table()], &s).unwrap_or_else(|_| unreachable!());
        // 2 s later, having driven along the plan: the same absolute window.
        let travelled = 2.0 * plan.speed_at(old.distance_m);
        let mut new = input(
            old.distance_m - travelled,
            plan.speed_at(old.distance_m - travelled),
            old.earliest_s - 2.0,
        );
        new.release_s = old.release_s - 2.0;
        assert!(plan_holds(&plan, &old, 100.0, &new, 102.0, &s));
        // Too old, a window moved by 3 s, a vehicle 2 m/s off its plan, another queue place.
        assert!(!plan_holds(
            &plan,
            &old,
            100.0,
            &new,
            100.0 + s.hold_s + 0.1,
            &s
        ));
        let moved = PlanInput {
            earliest_s: new.earliest_s + 3.0,
            release_s: new.release_s + 3.0,
            ..new.clone()
        };
        assert!(!plan_holds(&plan, &old, 100.0, &moved, 102.0, &s));
        let off = PlanInput {
            speed_mps: new.speed_mps + 2.0,
            ..new.clone()
        };
        assert!(!plan_holds(&plan, &old, 100.0, &off, 102.0, &s));
        let queued = PlanInput {
            stop_distance_m: 7.5,
            ..new.clone()
        };
        assert!(!plan_holds(&plan, &old, 100.0, &queued, 102.0, &s));
        // hold_s = 0: every re-plan makes a new plan.
        let always = PlanSettings {
            hold_s: 0.0,
            ..s.clone()
        };
        assert!(!plan_holds(&plan, &old, 100.0, &new, 102.0, &always));
    }

    #[test]
    fn plan_all_matches_one_by_one() {
        let s = PlanSettings::default();
        let inputs: Vec<PlanInput> = (0..16)
            .map(|k| input(50.0 + 20.0 * k as f64, 5.0 + 0.5 * k as f64, 3.0 * k as f64))
            .collect();
        let tables = [table()];
        let all = plan_all(&inputs, &tables, &s);
        for (i, result) in inputs.iter().zip(all) {
            let one = plan_vehicle(i, &tables, &s).unwrap_or_else(|_| unreachable!());
            let many = result.unwrap_or_else(|_| unreachable!());
            assert_eq!(one.speed_mps, many.speed_mps);
        }
        let mut bad = input(50.0, 5.0, 0.0);
        bad.table = 3;
        assert!(matches!(
            plan_vehicle(&bad, &tables, &s),
            Err(ControlError::Unknown(_))
        ));
    }

    /// The timed DP's objective of a path: CO2 to the line, the terminal value, and the value of
    /// time of a crossing later than the window's opening.
    fn objective(p: &Path, terminal: &[f64], earliest: f64, s: &PlanSettings) -> f64 {
        p.co2 + terminal[*p.nodes.last().unwrap_or(&0)] + s.time_value_g_per_s * (p.time - earliest)
    }

    #[test]
    fn a_tube_stays_close_to_the_whole_grid() {
        let table = table();
        let mut gaps = [Vec::new(), Vec::new()];
        for input in spread(300) {
            let s = PlanSettings {
                speed_step: 0.25,
                ..PlanSettings::default()
            };
            let limit = input.speed_limit_mps;
            let grid = speed_grid(limit, s.speed_step);
            let n = grid.len();
            let min_stage = min_stage_for(&s, limit, grid[1] - grid[0]);
            let s = PlanSettings {
                min_stage_m: min_stage,
                ..s
            };
            if input.distance_m < 0.5 * min_stage || !input.latest_s.is_finite() {
                continue;
            }
            let dep = departure(&table, &grid, &s);
            let stages = stage_count(input.distance_m, min_stage, s.stages);
            let ds = input.distance_m / stages as f64;
            let st = stage(&table, &grid, ds, &s);
            let v0 = input.speed_mps.clamp(0.0, limit);
            let first = first_row(&table, &grid, v0, ds, &s);
            let cap = input.arrival_speed_cap_mps.max(grid[1]);
            let terminal = capped_terminal(&grid, |b| dep.value[b], cap);
            let window = (
                input.earliest_s,
                input.latest_s.min(input.earliest_s + s.slack_s),
            );
            let solve_with = |band: Option<&[(usize, usize)]>| {
                timed(
                    &first, &st, stages, ds, &terminal, window.0, window.1, limit, &s, None, band,
                )
            };
            let Some(whole) = solve_with(None) else {
                continue;
            };
            // A tube wider than the speed limit is the whole grid, to the bit.
            let wide = PlanSettings {
                tube_mps: 100.0,
                ..s.clone()
            };
            if let Some(band) =
                tube(&input, &table, &dep, &grid, &wide, stages, ds, window, cap).map(|t| t.band)
            {
                assert!(band.iter().all(|&(lo, hi)| lo == 0 && hi == n));
                let p = solve_with(Some(&band)).unwrap_or_else(|| unreachable!());
                assert_eq!(p.nodes, whole.nodes);
                assert_eq!(p.time.to_bits(), whole.time.to_bits());
            }
            for (k, width) in [1.0, 2.0].into_iter().enumerate() {
                let narrow = PlanSettings {
                    tube_mps: width,
                    ..s.clone()
                };
                let Some(band) = tube(
                    &input, &table, &dep, &grid, &narrow, stages, ds, window, cap,
                )
                .map(|t| t.band) else {
                    continue;
                };
                // ±width m/s on a grid of about 0.25 m/s: at most 8·width + 1 speeds per node.
                let most = (8.0 * width) as usize + 1;
                assert!(
                    band.iter().all(|&(lo, hi)| lo < hi && hi - lo <= most),
                    "{band:?}"
                );
                if let Some(p) = solve_with(Some(&band)) {
                    let (a, b) = (
                        objective(&p, &terminal, window.0, &s),
                        objective(&whole, &terminal, window.0, &s),
                    );
                    gaps[k].push((a - b) / b.abs().max(1.0));
                }
            }
        }
        // The timed DP keeps one label per (node, speed, time bin), so it is not exact and a
        // restriction can come out a little cheaper; on average the tube stays close to the
        // whole grid, and closer the wider it is.
        let mut means = Vec::new();
        for (width, mut g) in [1.0, 2.0].into_iter().zip(gaps) {
            g.sort_by(f64::total_cmp);
            let mean = g.iter().sum::<f64>() / g.len() as f64;
            eprintln!(
                "tube ±{width} m/s: {} windows, objective vs the whole grid: min {:+.2e} median {:+.2e} p90 {:+.2e} max {:+.2e} mean {:+.2e}",
                g.len(), g[0], g[g.len() / 2], g[g.len() * 9 / 10], g[g.len() - 1], mean
            );
            assert!(g.len() > 50, "only {} windows", g.len());
            assert!(
                mean < 0.02 && g[g.len() / 2] < 0.01,
                "tube ±{width}: mean {mean}"
            );
            means.push(mean);
        }
        assert!(means[1] <= means[0], "{means:?}");
        // Whole plans: a tube's plan keeps the window, and its glides cost about what the whole
        // fine grid's do (the better of the coarse glide and the tube's search is kept).
        let fine = PlanSettings {
            speed_step: 0.25,
            ..PlanSettings::default()
        };
        let tables = [table];
        let mut sums = [[0.0; 2]; 2];
        let mut kinds = [[0usize; 3]; 3];
        for input in spread(400) {
            let whole = plan_vehicle(&input, &tables, &fine).unwrap_or_else(|_| unreachable!());
            kinds[2][whole.kind.code() as usize] += 1;
            for (k, width) in [1.0, 2.0].into_iter().enumerate() {
                let s = PlanSettings {
                    tube_mps: width,
                    ..fine.clone()
                };
                let p = plan_vehicle(&input, &tables, &s).unwrap_or_else(|_| unreachable!());
                // A glide crosses inside the window, a stop waits for it.
                if p.kind != PlanKind::Free {
                    assert!(p.arrival_s >= input.earliest_s - 1e-6, "{p:?}");
                }
                if p.kind == PlanKind::Glide {
                    assert!(p.arrival_s <= input.latest_s + 1e-6, "{p:?}");
                }
                kinds[k][p.kind.code() as usize] += 1;
                if p.kind == PlanKind::Glide && whole.kind == PlanKind::Glide {
                    sums[k][0] += p.co2_g;
                    sums[k][1] += whole.co2_g;
                }
            }
        }
        eprintln!("plans (tube ±1, ±2 m/s, whole grid): free/glide/stop {kinds:?}; glide CO2 / whole grid's {:.4} {:.4}", sums[0][0] / sums[0][1], sums[1][0] / sums[1][1]);
        for k in 0..2 {
            assert!(sums[k][0] / sums[k][1] < 1.02, "{sums:?}");
            assert!(kinds[k][2].abs_diff(kinds[2][2]) <= 5, "{kinds:?}");
        }
    }
}
