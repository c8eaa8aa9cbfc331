//! Parallel scoring of trajectory samples under many emission conditions.
//!
//! Rows come as one batch or as consecutive segments (the Arrow chunks of a frame's columns,
//! read in place) and are cut into chunks processed by rayon workers (a call of one chunk runs
//! on the calling thread). Inside a chunk, `exact` mode orders the rows by model (a counting
//! sort) and evaluates each model on contiguous batches, evaluating a row whose inputs repeat
//! the previous row's only once (batches of one or two rows take the one-sample kernel: same
//! bits). `lut` mode makes two passes: a vectorised pass computes every row's grid cell from its
//! speed and acceleration, then runs of rows with one model and the same non-axis inputs (one
//! vehicle on one grade) look their tables up once and gather their cells in a branch-free,
//! prefetching loop (see [`crate::lut`]); the cells a chunk needs that are not cached yet are
//! computed in the chunk, each once, and added to the cache after the call. A row's grams are
//! `max(idle floor, model rate) × dt`; a row whose model index is negative is a zero-emission
//! vehicle (electric: no tailpipe CO2) and gets 0. Models are specialised to a condition (its
//! inputs folded into the first layer) on first use in a call, from a cache kept across calls.

use crate::lut::{Grid, LutCache, TableKey, MAX_CACHED_VALUES, OFF_GRID};
use crate::mlp::{Scratch, Specialised};
use crate::suite::Suite;
use crate::EmissionError;
use rayon::prelude::*;
use std::collections::HashMap;
use std::ops::Range;
use std::sync::OnceLock;

/// Rows per parallel work item.
const CHUNK: usize = 16_384;
/// Rows per model evaluation batch inside a chunk.
const BATCH: usize = 256;

/// How model rates are computed (DESIGN §3 "Scoring modes").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Float32 forward pass on the inputs as given.
    Exact,
    /// Inputs rounded to the suite's bins, served from cached tables; equal to rounding the
    /// inputs and then running `Exact`.
    Lut,
}

impl Mode {
    /// Parse `exact` or `lut`.
    pub fn parse(name: &str) -> Result<Self, EmissionError> {
        match name {
            "exact" => Ok(Self::Exact),
            "lut" => Ok(Self::Lut),
            other => Err(EmissionError::Config(format!(
                "unknown scoring mode `{other}`; allowed: `exact`, `lut`"
            ))),
        }
    }
}

/// The rows to score, columnar.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    /// One column per per-sample feature of the suite, in the suite's order.
    pub columns: &'a [&'a [f64]],
    /// Model of each row; negative for a zero-emission vehicle.
    pub model_index: &'a [i64],
}

/// Options of one scoring call.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    /// Scoring mode.
    pub mode: Mode,
    /// Seconds per sample: grams = rate (g/s) × `dt_s`.
    pub dt_s: f64,
    /// Worker threads (`None`: all CPUs).
    pub threads: Option<usize>,
}

/// Round `value` half-to-even to a multiple of `bin`: the bin index and the rounded value as
/// the model sees it (computed in f64, then rounded once to f32).
#[inline]
pub fn snap(value: f64, bin: f64) -> (i64, f32) {
    let index = round_half_even(value / bin);
    (index as i64, (index * bin) as f32)
}

/// `value.round_ties_even()` without a libm call: adding and removing 1.5 × 2^52 rounds to the
/// nearest integer, ties to even, in the default rounding mode (exact for |value| < 2^51).
#[inline(always)]
fn round_half_even(value: f64) -> f64 {
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    if value.abs() < 2_251_799_813_685_248.0 {
        (value + SHIFT) - SHIFT
    } else {
        value.round_ties_even()
    }
}

/// Per-call state shared by all chunks.
struct Plan<'s> {
    suite: &'s Suite,
    conditions: usize,
    dt_s: f64,
    /// `specialised[model]`: one specialisation per condition, built when a chunk first
    /// evaluates the model (a warm `lut` call evaluates none).
    specialised: Vec<OnceLock<Vec<Specialised<'s>>>>,
    /// The condition values the models see (snapped to the bins in `lut` mode).
    condition_values: Vec<Vec<f32>>,
    /// `lut` mode: the bin indices of each condition.
    condition_bins: Vec<Vec<i64>>,
    grid: Grid,
}

/// Per-worker buffers.
#[derive(Default)]
struct Work {
    counts: Vec<usize>,
    order: Vec<u32>,
    inputs: Vec<Vec<f32>>,
    rates: Vec<f32>,
    scratch: Scratch,
    pending: Vec<u32>,
    cells: Vec<u32>,
}

impl Suite {
    /// Score every row under every condition: grams, row-major `[row][condition]`.
    ///
    /// `conditions` is row-major `[condition][condition feature]` in the suite's units.
    pub fn score(
        &self,
        batch: Batch<'_>,
        conditions: &[f64],
        options: Options,
    ) -> Result<Vec<f64>, EmissionError> {
        self.score_segments(std::slice::from_ref(&batch), conditions, options)
    }

    /// [`Suite::score`] over rows given as consecutive segments (the Arrow chunks of a frame's
    /// columns, read in place): the same grams as one batch of all segments' rows in order.
    pub fn score_segments(
        &self,
        segments: &[Batch<'_>],
        conditions: &[f64],
        options: Options,
    ) -> Result<Vec<f64>, EmissionError> {
        let count = self.validate_segments(segments, conditions, options)?;
        let rows: usize = segments.iter().map(|batch| batch.model_index.len()).sum();
        let mut output = crate::pool::zeroed::<f64>(rows * count);
        let items = work_items(segments, &mut output, count);
        let run = |plan: &Plan<'_>, work: &mut Work, item: Item<'_, '_>| {
            let (batch, range, values) = item;
            plan.chunk(batch, range, values, options.mode, work)
        };
        if rows <= CHUNK {
            // One chunk: run on the calling thread (no pool hand-off: small per-step batches).
            let plan = self.plan(conditions, count, options)?;
            let mut work = Work::default();
            let mut computed = Vec::new();
            for item in items {
                computed.extend(run(&plan, &mut work, item)?);
            }
            self.store_cells(&plan.grid, computed)?;
            return Ok(output);
        }
        let pool = crate::pool::pool(options.threads)?;
        pool.install(|| {
            let plan = self.plan(conditions, count, options)?;
            let computed: Vec<Vec<NewCell>> = items
                .into_par_iter()
                .map_init(Work::default, |work, item| run(&plan, work, item))
                .collect::<Result<_, EmissionError>>()?;
            self.store_cells(&plan.grid, computed.into_iter().flatten().collect())?;
            Ok::<(), EmissionError>(())
        })?;
        Ok(output)
    }

    /// Score and sum per group: `groups[row]` in `0..group_count`; grams row-major
    /// `[group][condition]`, summed in f64 in row order within each chunk and chunk order across.
    pub fn score_grouped(
        &self,
        batch: Batch<'_>,
        conditions: &[f64],
        options: Options,
        groups: &[i64],
        group_count: usize,
    ) -> Result<Vec<f64>, EmissionError> {
        self.score_grouped_segments(
            std::slice::from_ref(&batch),
            conditions,
            options,
            groups,
            group_count,
        )
    }

    /// [`Suite::score_grouped`] over rows given as consecutive segments; `groups` covers all
    /// rows in order.
    pub fn score_grouped_segments(
        &self,
        segments: &[Batch<'_>],
        conditions: &[f64],
        options: Options,
        groups: &[i64],
        group_count: usize,
    ) -> Result<Vec<f64>, EmissionError> {
        let count = self.validate_segments(segments, conditions, options)?;
        let rows: usize = segments.iter().map(|batch| batch.model_index.len()).sum();
        if groups.len() != rows {
            return Err(EmissionError::Data(format!(
                "group column has `{}` rows, the trajectories `{rows}`",
                groups.len()
            )));
        }
        if let Some(row) = groups
            .iter()
            .position(|&group| group < 0 || group as u64 >= group_count as u64)
        {
            return Err(EmissionError::Data(format!(
                "group id `{}` at row {row} is outside `0..{group_count}`",
                groups[row]
            )));
        }
        // Work items: (segment, rows of the segment, first row overall).
        let mut items = Vec::new();
        let mut first = 0;
        for batch in segments {
            let length = batch.model_index.len();
            for start in (0..length).step_by(CHUNK) {
                items.push((*batch, start..(start + CHUNK).min(length), first + start));
            }
            first += length;
        }
        let grouped_chunk = |plan: &Plan<'_>,
                             work: &mut Work,
                             (batch, range, first): (Batch<'_>, Range<usize>, usize)|
         -> Result<(GroupSums, Vec<NewCell>), EmissionError> {
            let mut values = vec![0.0f64; range.len() * count];
            let computed = plan.chunk(batch, range.clone(), &mut values, options.mode, work)?;
            // Consecutive rows of one group (the usual layout) fold into one partial.
            let mut partial: GroupSums = Vec::new();
            for (offset, &group) in groups[first..first + range.len()].iter().enumerate() {
                let group = group as usize;
                let row_values = &values[offset * count..(offset + 1) * count];
                match partial.last_mut() {
                    Some((last, sums)) if *last == group => {
                        sums.iter_mut()
                            .zip(row_values)
                            .for_each(|(sum, value)| *sum += value);
                    }
                    _ => partial.push((group, row_values.to_vec())),
                }
            }
            Ok((partial, computed))
        };
        let merge = |plan: &Plan<'_>,
                     partials: Vec<(GroupSums, Vec<NewCell>)>|
         -> Result<Vec<f64>, EmissionError> {
            let mut totals = vec![0.0f64; group_count * count];
            let mut computed = Vec::new();
            for (partial, cells) in partials {
                computed.extend(cells);
                for (group, sums) in partial {
                    let target = &mut totals[group * count..(group + 1) * count];
                    target
                        .iter_mut()
                        .zip(&sums)
                        .for_each(|(total, value)| *total += value);
                }
            }
            self.store_cells(&plan.grid, computed)?;
            Ok(totals)
        };
        if rows <= CHUNK {
            let plan = self.plan(conditions, count, options)?;
            let mut work = Work::default();
            let partials = items
                .into_iter()
                .map(|item| grouped_chunk(&plan, &mut work, item))
                .collect::<Result<_, EmissionError>>()?;
            return merge(&plan, partials);
        }
        let pool = crate::pool::pool(options.threads)?;
        pool.install(|| {
            let plan = self.plan(conditions, count, options)?;
            let partials: Vec<(GroupSums, Vec<NewCell>)> = items
                .into_par_iter()
                .map_init(Work::default, |work, item| grouped_chunk(&plan, work, item))
                .collect::<Result<_, EmissionError>>()?;
            merge(&plan, partials)
        })
    }

    /// [`Suite::validate`] of every segment (rows numbered across segments); the number of
    /// conditions.
    fn validate_segments(
        &self,
        segments: &[Batch<'_>],
        conditions: &[f64],
        options: Options,
    ) -> Result<usize, EmissionError> {
        let mut first = 0;
        let mut count = None;
        for batch in segments {
            count = Some(self.validate(*batch, conditions, options, first)?);
            first += batch.model_index.len();
        }
        match count {
            Some(count) => Ok(count),
            // No segment: check the options and conditions on an empty batch.
            None => self.validate(
                Batch {
                    columns: &vec![&[][..]; self.layout.sample_features.len()],
                    model_index: &[],
                },
                conditions,
                options,
                0,
            ),
        }
    }

    /// Check shapes and values; returns the number of conditions.
    fn validate(
        &self,
        batch: Batch<'_>,
        conditions: &[f64],
        options: Options,
        first: usize,
    ) -> Result<usize, EmissionError> {
        let layout = &self.layout;
        if !(options.dt_s.is_finite() && options.dt_s > 0.0) {
            return Err(EmissionError::Config(format!(
                "`dt` must be a positive number of seconds, got `{}`",
                options.dt_s
            )));
        }
        if batch.columns.len() != layout.sample_features.len() {
            return Err(EmissionError::Data(format!(
                "`{}` sample columns given, the suite takes `{}` ({})",
                batch.columns.len(),
                layout.sample_features.len(),
                feature_names(&layout.sample_features)
            )));
        }
        let rows = batch.model_index.len();
        for (feature, column) in layout.sample_features.iter().zip(batch.columns) {
            if column.len() != rows {
                return Err(EmissionError::Data(format!(
                    "column `{}` has `{}` rows, the vehicle columns `{rows}`",
                    feature.name,
                    column.len()
                )));
            }
        }
        let width = layout.condition_features.len();
        if width == 0 || !conditions.len().is_multiple_of(width) || conditions.is_empty() {
            return Err(EmissionError::Data(format!(
                "conditions must be a non-empty table of `{width}` columns ({})",
                feature_names(&layout.condition_features)
            )));
        }
        if let Some(position) = conditions.iter().position(|value| !value.is_finite()) {
            return Err(EmissionError::Data(format!(
                "condition column `{}` is `{}` at row {}; values must be finite",
                layout.condition_features[position % width].name,
                conditions[position],
                position / width
            )));
        }
        if options.threads == Some(0) {
            return Err(EmissionError::Config(
                "`threads` must be at least 1 (or unset for all CPUs)".to_string(),
            ));
        }
        let models = self.models.len() as i64;
        let checks = || {
            if let Some(row) = first_row(batch.model_index, |&model| model >= models) {
                return Err(EmissionError::Data(format!(
                    "model index `{}` at row {} is not a model of this suite (`0..{models}`, or negative for zero-emission)",
                    batch.model_index[row],
                    first + row
                )));
            }
            for (feature, column) in layout.sample_features.iter().zip(batch.columns) {
                let nonnegative = feature.nonnegative;
                // `|`, not `||`: no branch per value.
                let bad = first_row(column, |&value| {
                    !value.is_finite() | (nonnegative & (value < 0.0))
                });
                if let Some(row) = bad {
                    let allowed = if nonnegative {
                        "finite and ≥ 0"
                    } else {
                        "finite"
                    };
                    return Err(EmissionError::Data(format!(
                        "column `{}` is `{}` at row {}; values must be {allowed}",
                        feature.name,
                        column[row],
                        first + row
                    )));
                }
            }
            Ok(())
        };
        if rows <= CHUNK {
            checks()?;
        } else {
            crate::pool::pool(options.threads)?.install(checks)?;
        }
        Ok(conditions.len() / width)
    }

    fn plan<'s>(
        &'s self,
        conditions: &[f64],
        count: usize,
        options: Options,
    ) -> Result<Plan<'s>, EmissionError> {
        let layout = &self.layout;
        let width = layout.condition_features.len();
        // The condition values each model sees: as given, or snapped to the bins in `lut` mode.
        let mut condition_bins = Vec::with_capacity(count);
        let mut condition_values = Vec::with_capacity(count);
        for condition in conditions.chunks(width) {
            let mut bins = Vec::with_capacity(width);
            let mut values = Vec::with_capacity(width);
            for (feature, &value) in layout.condition_features.iter().zip(condition) {
                match options.mode {
                    Mode::Exact => {
                        bins.push(0);
                        values.push(value as f32);
                    }
                    Mode::Lut => {
                        let (bin, snapped) = snap(value, feature.bin);
                        bins.push(bin);
                        values.push(snapped);
                    }
                }
            }
            condition_bins.push(bins);
            condition_values.push(values);
        }
        let specialised = (0..self.models.len()).map(|_| OnceLock::new()).collect();
        let grid = Grid::new(layout.sample_features[0].bin, layout.sample_features[1].bin);
        let plan = Plan {
            suite: self,
            conditions: count,
            dt_s: options.dt_s,
            specialised,
            condition_values,
            condition_bins,
            grid,
        };
        if options.mode == Mode::Lut {
            self.bound_cache()?;
        }
        Ok(plan)
    }
}

/// One work item of a scoring call: a segment, a range of its rows and their output.
type Item<'b, 'o> = (Batch<'b>, Range<usize>, &'o mut [f64]);

/// Cut the segments into chunks of at most [`CHUNK`] rows, each with its part of `output`.
fn work_items<'b, 'o>(
    segments: &[Batch<'b>],
    output: &'o mut [f64],
    count: usize,
) -> Vec<Item<'b, 'o>> {
    let mut items = Vec::new();
    let mut rest = output;
    for batch in segments {
        let length = batch.model_index.len();
        for start in (0..length).step_by(CHUNK) {
            let range = start..(start + CHUNK).min(length);
            let (values, tail) = std::mem::take(&mut rest).split_at_mut(range.len() * count);
            items.push((*batch, range, values));
            rest = tail;
        }
    }
    items
}

/// First row where `bad` holds, scanning chunks in parallel (in the current pool) when there
/// is more than one.
fn first_row<T: Sync>(values: &[T], bad: impl Fn(&T) -> bool + Sync) -> Option<usize> {
    // Blocks are tested without early exit (a loop that vectorises); only a block that holds
    // a bad value is searched for its first one.
    const BLOCK: usize = 1024;
    let scan = |part: &[T]| {
        part.chunks(BLOCK).enumerate().find_map(|(block, items)| {
            if items.iter().fold(false, |any, item| any | bad(item)) {
                items
                    .iter()
                    .position(&bad)
                    .map(|offset| block * BLOCK + offset)
            } else {
                None
            }
        })
    };
    if values.len() <= CHUNK {
        return scan(values);
    }
    values
        .par_chunks(CHUNK)
        .enumerate()
        .find_map_first(|(chunk, part)| scan(part).map(|offset| chunk * CHUNK + offset))
}

fn feature_names(features: &[crate::suite::Feature]) -> String {
    features
        .iter()
        .map(|feature| format!("`{}`", feature.name))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Plan<'_> {
    fn chunk(
        &self,
        batch: Batch<'_>,
        range: Range<usize>,
        values: &mut [f64],
        mode: Mode,
        work: &mut Work,
    ) -> Result<Vec<NewCell>, EmissionError> {
        match mode {
            Mode::Exact => {
                self.exact_chunk(batch, range, values, work);
                Ok(Vec::new())
            }
            Mode::Lut => self.lut_chunk(batch, range, values, work),
        }
    }

    /// The specialisations of `model`, one per condition (built on first use).
    fn specialised(&self, model: usize) -> &[Specialised<'_>] {
        self.specialised[model].get_or_init(|| {
            self.condition_values
                .iter()
                .map(|values| self.suite.specialise(model, values))
                .collect()
        })
    }

    /// Grams of one rate.
    #[inline]
    fn grams(&self, model: usize, rate: f32) -> f64 {
        f64::from(rate.max(self.suite.floors[model])) * self.dt_s
    }

    /// Evaluate rows `order` (chunk offsets, grouped by model) with inputs from `input`.
    fn evaluate_ordered(
        &self,
        model: usize,
        order: &[u32],
        input: impl Fn(u32, usize) -> f32,
        values: &mut [f64],
        work: &mut Work,
    ) {
        let features = self.suite.layout.sample_features.len();
        work.inputs.resize_with(features, Vec::new);
        for column in &mut work.inputs {
            column.clear();
        }
        work.rates.resize(BATCH, 0.0);
        // A row whose inputs equal the previous row's (a vehicle idling at a red light, or
        // cruising at a constant speed) reuses that evaluation: the kernel is deterministic, so
        // the grams are the same bits. `slots[i]` is the batch slot that serves row `i`.
        let mut slots: Vec<u32> = Vec::with_capacity(BATCH.min(order.len()));
        let mut begin = 0;
        let mut current = vec![0.0f32; features];
        for (position, &offset) in order.iter().enumerate() {
            let mut same = !work.inputs[0].is_empty();
            for (feature, value) in current.iter_mut().enumerate() {
                let next = input(offset, feature);
                same &= next.to_bits() == value.to_bits();
                *value = next;
            }
            if !same {
                if work.inputs[0].len() == BATCH {
                    self.flush(model, &order[begin..position], &slots, values, work);
                    begin = position;
                    slots.clear();
                    for column in &mut work.inputs {
                        column.clear();
                    }
                }
                for (column, &value) in work.inputs.iter_mut().zip(&current) {
                    column.push(value);
                }
            }
            slots.push(work.inputs[0].len() as u32 - 1);
        }
        if !slots.is_empty() {
            self.flush(model, &order[begin..], &slots, values, work);
        }
    }

    /// Evaluate the gathered batch under every condition and write the grams of `rows`.
    fn flush(
        &self,
        model: usize,
        rows: &[u32],
        slots: &[u32],
        values: &mut [f64],
        work: &mut Work,
    ) {
        let count = work.inputs[0].len();
        let views: Vec<&[f32]> = work.inputs.iter().map(|column| &column[..count]).collect();
        for (condition, specialised) in self.specialised(model).iter().enumerate() {
            specialised.evaluate(&views, count, &mut work.rates, &mut work.scratch);
            for (&offset, &slot) in rows.iter().zip(slots) {
                values[offset as usize * self.conditions + condition] =
                    self.grams(model, work.rates[slot as usize]);
            }
        }
    }

    fn exact_chunk(
        &self,
        batch: Batch<'_>,
        range: Range<usize>,
        values: &mut [f64],
        work: &mut Work,
    ) {
        let models = self.suite.models.len();
        let start = range.start;
        let model_index = &batch.model_index[range];
        // Counting sort of the chunk's rows by model; zero-emission rows stay 0.
        let mut counts = std::mem::take(&mut work.counts);
        counts.clear();
        counts.resize(models + 1, 0);
        for &model in model_index {
            if model >= 0 {
                counts[model as usize + 1] += 1;
            }
        }
        for model in 0..models {
            counts[model + 1] += counts[model];
        }
        let mut order = std::mem::take(&mut work.order);
        order.clear();
        order.resize(counts[models], 0);
        let mut cursor = counts.clone();
        for (offset, &model) in model_index.iter().enumerate() {
            if model >= 0 {
                order[cursor[model as usize]] = offset as u32;
                cursor[model as usize] += 1;
            }
        }
        let columns = batch.columns;
        for model in 0..models {
            let rows = &order[counts[model]..counts[model + 1]];
            if rows.is_empty() {
                continue;
            }
            let input =
                |offset: u32, feature: usize| columns[feature][start + offset as usize] as f32;
            self.evaluate_ordered(model, rows, input, values, work);
        }
        work.counts = counts;
        work.order = order;
    }

    /// Table key of a row (without the condition slots) and its grid cell.
    #[inline]
    fn lut_key(&self, batch: Batch<'_>, row: usize, model: i64) -> (TableKey, Option<u32>) {
        let features = &self.suite.layout.sample_features;
        let mut key: TableKey = [0; crate::suite::KEY_SLOTS];
        key[0] = model;
        for (slot, (feature, column)) in features.iter().zip(batch.columns).skip(2).enumerate() {
            key[1 + slot] = snap(column[row], feature.bin).0;
        }
        let index0 = snap(batch.columns[0][row], features[0].bin).0;
        let index1 = snap(batch.columns[1][row], features[1].bin).0;
        (key, self.grid.cell(index0, index1))
    }

    /// The full key of a table: `key` with condition `condition`'s bins.
    #[inline]
    fn with_condition(&self, mut key: TableKey, condition: usize) -> TableKey {
        let first = self.suite.layout.sample_features.len() - 1;
        for (slot, &bin) in self.condition_bins[condition].iter().enumerate() {
            key[first + slot] = bin;
        }
        key
    }

    /// The rounded value of feature `feature` of `row`, as `lut` mode feeds it to a model.
    #[inline]
    fn snapped(&self, batch: Batch<'_>, row: usize, feature: usize) -> f32 {
        snap(
            batch.columns[feature][row],
            self.suite.layout.sample_features[feature].bin,
        )
        .1
    }

    /// `lut` mode on one chunk. Rows whose cells are cached are served from the tables; the
    /// cells missing are computed once each (by the exact kernel on the cell's rounded inputs)
    /// and returned so the caller caches them; rows off the grid are evaluated directly.
    fn lut_chunk(
        &self,
        batch: Batch<'_>,
        range: Range<usize>,
        values: &mut [f64],
        work: &mut Work,
    ) -> Result<Vec<NewCell>, EmissionError> {
        let cache = self.suite.lut.read().map_err(|_| poisoned())?;
        let start = range.start;
        let features = &self.suite.layout.sample_features;
        // Pass 1 (vectorised): the grid cell of every row.
        let mut cells = std::mem::take(&mut work.cells);
        self.grid.cells(
            &batch.columns[0][range.clone()],
            &batch.columns[1][range.clone()],
            features[0].bin,
            features[1].bin,
            &mut cells,
        );
        let models = &batch.model_index[range.clone()];
        let others = &batch.columns[2..];
        let mut pending = std::mem::take(&mut work.pending);
        pending.clear();
        let mut off_grid: Vec<u32> = Vec::new();
        let mut tables: Vec<Option<&crate::lut::Table>> = Vec::with_capacity(self.conditions);
        let count = self.conditions;
        let dt_s = self.dt_s;
        // Pass 2: runs of rows with one model and the same non-axis inputs (bit for bit) share
        // their tables (one vehicle on one road grade: the usual layout), found once per run.
        let rows = models.len();
        let mut begin = 0;
        while begin < rows {
            let model = models[begin];
            let row = start + begin;
            let mut end = begin + 1;
            while end < rows
                && models[end] == model
                && others
                    .iter()
                    .all(|column| column[start + end].to_bits() == column[row].to_bits())
            {
                end += 1;
            }
            let run = begin..end;
            begin = end;
            if model < 0 {
                continue;
            }
            let (key, _) = self.lut_key(batch, row, model);
            tables.clear();
            tables.extend(
                (0..count).map(|condition| cache.table(&self.with_condition(key, condition))),
            );
            let floor = self.suite.floors[model as usize];
            if let [Some(table)] = tables.as_slice() {
                // One condition (the common case): a tight gather loop; rows it could not
                // serve (NaN) are computed or evaluated below.
                if !table.gather(&cells[run.clone()], floor, dt_s, &mut values[run.clone()]) {
                    for offset in run {
                        if values[offset].is_nan() {
                            if cells[offset] == OFF_GRID {
                                off_grid.push(offset as u32);
                            } else {
                                pending.push(offset as u32);
                            }
                        }
                    }
                }
                continue;
            }
            for (offset, &cell) in run.clone().zip(&cells[run]) {
                if cell == OFF_GRID {
                    off_grid.push(offset as u32);
                    continue;
                }
                let target = &mut values[offset * count..(offset + 1) * count];
                let mut complete = true;
                for (grams, table) in target.iter_mut().zip(&tables) {
                    match table.and_then(|table| table.get(cell)) {
                        Some(rate) => *grams = f64::from(rate.max(floor)) * dt_s,
                        None => complete = false,
                    }
                }
                if !complete {
                    pending.push(offset as u32);
                }
            }
        }
        work.cells = cells;
        drop(cache);
        let computed = self.compute_missing(batch, start, &pending, values, work);
        if !off_grid.is_empty() {
            off_grid.sort_unstable_by_key(|&offset| batch.model_index[start + offset as usize]);
            let mut begin = 0;
            while begin < off_grid.len() {
                let model = batch.model_index[start + off_grid[begin] as usize];
                let end = begin
                    + off_grid[begin..]
                        .iter()
                        .take_while(|&&offset| batch.model_index[start + offset as usize] == model)
                        .count();
                let input = |offset: u32, feature: usize| {
                    self.snapped(batch, start + offset as usize, feature)
                };
                self.evaluate_ordered(model as usize, &off_grid[begin..end], input, values, work);
                begin = end;
            }
        }
        work.pending = pending;
        Ok(computed)
    }

    /// Compute the cells that rows `pending` (chunk offsets) need and the cache lacks, each
    /// distinct cell once, and write the rows' grams.
    fn compute_missing(
        &self,
        batch: Batch<'_>,
        start: usize,
        pending: &[u32],
        values: &mut [f64],
        work: &mut Work,
    ) -> Vec<NewCell> {
        if pending.is_empty() {
            return Vec::new();
        }
        let layout = &self.suite.layout;
        // Tables get chunk-local numbers so that the sort below orders plain integers:
        // `(table << 32 | cell, offset << 32 | condition)` for every pending row and condition.
        let mut tables: Vec<(TableKey, usize)> = Vec::new();
        let mut numbers: HashMap<TableKey, u64> = HashMap::new();
        let mut last: Option<(TableKey, Vec<u64>)> = None;
        let used = layout.sample_features.len() - 1;
        let mut needs: Vec<(u64, u64)> = Vec::with_capacity(pending.len() * self.conditions);
        for &offset in pending {
            let row = start + offset as usize;
            let model = batch.model_index[row];
            let (key, cell) = self.lut_key(batch, row, model);
            let Some(cell) = cell else { continue };
            let same = matches!(&last, Some((previous, _)) if previous.iter().zip(&key).take(used).all(|(a, b)| a == b));
            if !same {
                let ids = (0..self.conditions)
                    .map(|condition| {
                        let full = self.with_condition(key, condition);
                        *numbers.entry(full).or_insert_with(|| {
                            tables.push((full, condition));
                            tables.len() as u64 - 1
                        })
                    })
                    .collect();
                last = Some((key, ids));
            }
            if let Some((_, ids)) = &last {
                for (condition, &id) in ids.iter().enumerate() {
                    needs.push((
                        id << 32 | u64::from(cell),
                        u64::from(offset) << 32 | condition as u64,
                    ));
                }
            }
        }
        needs.sort_unstable();
        let mut computed = Vec::new();
        let mut inputs: Vec<Vec<f32>> = vec![Vec::new(); layout.sample_features.len()];
        let mut rates: Vec<f32> = Vec::new();
        let mut cells: Vec<u32> = Vec::new();
        let mut begin = 0;
        while begin < needs.len() {
            let id = needs[begin].0 >> 32;
            let end = begin
                + needs[begin..]
                    .iter()
                    .take_while(|need| need.0 >> 32 == id)
                    .count();
            let group = &needs[begin..end];
            let (key, condition) = tables[id as usize];
            let model = key[0] as usize;
            // Distinct cells of this table, in order.
            cells.clear();
            cells.extend(group.iter().map(|need| need.0 as u32));
            cells.dedup();
            for column in &mut inputs {
                column.clear();
            }
            for &cell in &cells {
                let (index0, index1) = self.grid.indices(cell);
                inputs[0].push((index0 as f64 * layout.sample_features[0].bin) as f32);
                inputs[1].push((index1 as f64 * layout.sample_features[1].bin) as f32);
                for (feature, column) in inputs.iter_mut().enumerate().skip(2) {
                    column.push(
                        (key[feature - 1] as f64 * layout.sample_features[feature].bin) as f32,
                    );
                }
            }
            rates.clear();
            rates.resize(cells.len(), 0.0);
            let views: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
            // Conditions with equal bins share the table, and their specialisations agree.
            self.specialised(model)[condition].evaluate(
                &views,
                cells.len(),
                &mut rates,
                &mut work.scratch,
            );
            let mut position = 0;
            for &(table_cell, offset_condition) in group {
                while cells[position] != table_cell as u32 {
                    position += 1;
                }
                let offset = (offset_condition >> 32) as usize;
                let row_condition = (offset_condition & 0xffff_ffff) as usize;
                values[offset * self.conditions + row_condition] =
                    self.grams(model, rates[position]);
            }
            computed.extend(
                cells
                    .iter()
                    .zip(&rates)
                    .map(|(&cell, &rate)| (key, cell, rate)),
            );
            begin = end;
        }
        computed
    }
}

/// A lookup-table cell computed during a call, cached after it.
type NewCell = (TableKey, u32, f32);

/// Partial sums of one chunk: `(group, grams per condition)` for each run of a group's rows.
type GroupSums = Vec<(usize, Vec<f64>)>;

impl Suite {
    /// Cache the cells computed by a `lut` call.
    fn store_cells(&self, grid: &Grid, mut cells: Vec<NewCell>) -> Result<(), EmissionError> {
        if cells.is_empty() {
            return Ok(());
        }
        cells.sort_unstable_by_key(|cell| (cell.0, cell.1));
        cells.dedup_by(|left, right| left.0 == right.0 && left.1 == right.1);
        let mut cache = self.lut.write().map_err(|_| poisoned())?;
        let mut begin = 0;
        while begin < cells.len() {
            let key = cells[begin].0;
            let end = begin
                + cells[begin..]
                    .iter()
                    .take_while(|cell| cell.0 == key)
                    .count();
            let numbers: Vec<u32> = cells[begin..end].iter().map(|cell| cell.1).collect();
            let rates: Vec<f32> = cells[begin..end].iter().map(|cell| cell.2).collect();
            cache.store(grid, key, &numbers, &rates);
            begin = end;
        }
        Ok(())
    }

    /// Empty the cache when it grew past its bound.
    fn bound_cache(&self) -> Result<(), EmissionError> {
        let mut cache = self.lut.write().map_err(|_| poisoned())?;
        if cache.cached_values() > MAX_CACHED_VALUES {
            *cache = LutCache::default();
        }
        Ok(())
    }
}

fn poisoned() -> EmissionError {
    EmissionError::Config("the lookup-table cache was poisoned by an earlier panic".to_string())
}
