//! Scenario-tree enumeration: the Cartesian product of factor levels, block by block, with
//! validity rules, derived-value lookups and the simulation-key mapping (DESIGN §1).
//!
//! A [`TreeSpec`] is generic: it knows *dimensions* (a factor with `level_count` levels, either
//! dynamic — it needs a simulation — or emission-only), *blocks* (a sub-product: for every
//! dimension the list of level ids it takes; the study's breakdown is three blocks), *rules*
//! (a scenario whose levels fall inside every clause of a rule is dropped and counted under that
//! rule) and *derived* columns (a value looked up from a table indexed by the levels of a few
//! dimensions, e.g. temperature by season × weather, or hourly inflow by intersection × hour).
//! The meaning of levels (which season, which intersection) lives on the Python side; this
//! module only produces columnar buffers, chunk by chunk, in bounded memory.
//!
//! Enumeration order: blocks in order, then row-major over the block's dimensions (the first
//! dimension varies slowest). Putting the dynamic dimensions first makes runs of scenarios share
//! a key, which the key lookup exploits.

use std::collections::HashMap;

use crate::error::{config, ScenarioError};

/// One factor of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Dimension {
    /// Factor name, unique within the spec (e.g. `season`).
    pub name: String,
    /// Number of levels; level ids are `0..level_count`.
    pub level_count: u32,
    /// Whether the factor needs its own simulation (part of the simulation key).
    pub dynamic: bool,
}

/// A sub-product of the tree: for every dimension (in spec order) the level ids it takes.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    /// Block name (e.g. `a`), reported in the breakdown.
    pub name: String,
    /// One non-empty list of distinct level ids per dimension.
    pub levels: Vec<Vec<u32>>,
}

/// One condition of a [`Rule`]: the scenario's level of `dimension` is one of `levels`.
#[derive(Clone, Debug, PartialEq)]
pub struct Clause {
    /// Index of the dimension in [`TreeSpec::dimensions`].
    pub dimension: usize,
    /// Level ids that satisfy the clause.
    pub levels: Vec<u32>,
}

/// A validity rule: a scenario satisfying every clause is dropped and counted under the rule.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    /// Rule name, reported with its drop count.
    pub name: String,
    /// Conditions that must all hold for the drop (at least one).
    pub clauses: Vec<Clause>,
}

/// A derived column: `values[Σ level(dimensions[i]) · stride_i]`, row-major over `dimensions`
/// with their full level counts. NaN marks a missing value.
#[derive(Clone, Debug, PartialEq)]
pub struct Derived {
    /// Column name.
    pub name: String,
    /// Dimensions indexing the table (at least one).
    pub dimensions: Vec<usize>,
    /// The table, of length Π level_count(dimensions).
    pub values: Vec<f64>,
}

/// A complete description of a scenario tree.
#[derive(Clone, Debug, PartialEq)]
pub struct TreeSpec {
    /// Factors, in enumeration order (first varies slowest).
    pub dimensions: Vec<Dimension>,
    /// Sub-products enumerated one after another.
    pub blocks: Vec<Block>,
    /// Validity rules, checked in order; a dropped scenario counts under the first matching rule.
    pub rules: Vec<Rule>,
    /// Derived columns.
    pub derived: Vec<Derived>,
    /// Seed from which every simulation key's seed is derived.
    pub seed: u64,
}

/// Counts of one block, computed without enumerating it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BlockPlan {
    /// Block name.
    pub name: String,
    /// Size of the block's product before the rules.
    pub combinations: u64,
    /// Scenarios dropped, per rule (same order as [`TreeSpec::rules`]).
    pub dropped: Vec<u64>,
    /// Scenarios kept.
    pub kept: u64,
}

/// A chunk of scenario rows as columns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Chunk {
    /// Dense scenario id, `0..` over kept scenarios in enumeration order.
    pub scenario_id: Vec<u64>,
    /// Index of the block the row belongs to.
    pub block: Vec<u32>,
    /// Level id per dimension (outer index = dimension).
    pub levels: Vec<Vec<u32>>,
    /// Dense simulation-key id of the row.
    pub key: Vec<u32>,
    /// Derived values (outer index = derived column).
    pub derived: Vec<Vec<f64>>,
}

impl Chunk {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.scenario_id.len()
    }

    /// Whether the chunk has no rows.
    pub fn is_empty(&self) -> bool {
        self.scenario_id.is_empty()
    }
}

/// The distinct simulation keys met so far, in order of first appearance.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KeyTable {
    /// Indices of the dynamic dimensions, in spec order.
    pub dimensions: Vec<usize>,
    /// Level id per dynamic dimension (outer index follows `dimensions`).
    pub levels: Vec<Vec<u32>>,
    /// Indices of the derived columns that depend on dynamic dimensions only.
    pub derived_columns: Vec<usize>,
    /// Their values per key (outer index follows `derived_columns`).
    pub derived: Vec<Vec<f64>>,
    /// Seed of each key's simulations (31 bits, so it fits any signed 32-bit seed option).
    pub seed: Vec<u32>,
    /// Number of scenarios mapped to each key.
    pub scenario_count: Vec<u64>,
}

struct CompiledRule {
    clauses: Vec<(usize, Vec<bool>)>,
}

impl CompiledRule {
    fn matches(&self, current: &[u32]) -> bool {
        self.clauses
            .iter()
            .all(|(dimension, mask)| mask[current[*dimension] as usize])
    }
}

struct CompiledDerived {
    dimensions: Vec<usize>,
    strides: Vec<usize>,
    values: Vec<f64>,
}

impl CompiledDerived {
    fn value(&self, current: &[u32]) -> f64 {
        let index: usize = self
            .dimensions
            .iter()
            .zip(&self.strides)
            .map(|(dimension, stride)| current[*dimension] as usize * stride)
            .sum();
        self.values[index]
    }
}

/// Dense key id per key code: a flat table when the key space is small enough (codes of
/// neighbouring scenarios are close, so lookups stay in cache), a hash map otherwise.
enum KeyIndex {
    Dense(Vec<u32>),
    Sparse(HashMap<u64, u32>),
}

/// Largest key space served by the flat table (64 MiB of `u32`).
const DENSE_KEY_SPACE: u64 = 1 << 24;

impl KeyIndex {
    fn new(key_space: u64) -> Self {
        if key_space <= DENSE_KEY_SPACE {
            KeyIndex::Dense(vec![u32::MAX; key_space as usize])
        } else {
            KeyIndex::Sparse(HashMap::new())
        }
    }

    fn get(&self, code: u64) -> Option<u32> {
        match self {
            KeyIndex::Dense(table) => table
                .get(code as usize)
                .copied()
                .filter(|&id| id != u32::MAX),
            KeyIndex::Sparse(map) => map.get(&code).copied(),
        }
    }

    fn insert(&mut self, code: u64, id: u32) {
        match self {
            KeyIndex::Dense(table) => {
                if let Some(slot) = table.get_mut(code as usize) {
                    *slot = id;
                }
            }
            KeyIndex::Sparse(map) => {
                map.insert(code, id);
            }
        }
    }
}

/// SplitMix64 finaliser: a fixed, well-mixed function of the key (Steele et al. 2014).
fn splitmix64(mut state: u64) -> u64 {
    state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    state = (state ^ (state >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    state = (state ^ (state >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    state ^ (state >> 31)
}

impl TreeSpec {
    /// Check the spec; every message names the offending dimension, block, rule or column.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.dimensions.is_empty() {
            return Err(config("a scenario tree needs at least one dimension"));
        }
        for (index, dimension) in self.dimensions.iter().enumerate() {
            if dimension.level_count == 0 {
                return Err(config(format!(
                    "dimension `{}` has no levels; give at least one",
                    dimension.name
                )));
            }
            if self.dimensions[..index]
                .iter()
                .any(|other| other.name == dimension.name)
            {
                return Err(config(format!(
                    "dimension `{}` appears twice",
                    dimension.name
                )));
            }
        }
        self.key_strides()?;
        if self.blocks.is_empty() {
            return Err(config("a scenario tree needs at least one block"));
        }
        for block in &self.blocks {
            if block.levels.len() != self.dimensions.len() {
                return Err(config(format!(
                    "block `{}` gives levels for {} dimensions; the tree has {}",
                    block.name,
                    block.levels.len(),
                    self.dimensions.len()
                )));
            }
            for (dimension, levels) in self.dimensions.iter().zip(&block.levels) {
                if levels.is_empty() {
                    return Err(config(format!(
                        "block `{}` takes no level of `{}`; give at least one",
                        block.name, dimension.name
                    )));
                }
                let mut seen = vec![false; dimension.level_count as usize];
                for &level in levels {
                    if level >= dimension.level_count {
                        return Err(config(format!(
                            "block `{}`: level id `{level}` of `{}` is out of range 0..{}",
                            block.name, dimension.name, dimension.level_count
                        )));
                    }
                    if std::mem::replace(&mut seen[level as usize], true) {
                        return Err(config(format!(
                            "block `{}`: level id `{level}` of `{}` appears twice",
                            block.name, dimension.name
                        )));
                    }
                }
            }
            self.block_combinations(block)?;
        }
        for rule in &self.rules {
            if rule.clauses.is_empty() {
                return Err(config(format!("rule `{}` has no clause", rule.name)));
            }
            for clause in &rule.clauses {
                let dimension = self.dimensions.get(clause.dimension).ok_or_else(|| {
                    config(format!(
                        "rule `{}` names dimension index `{}`; the tree has {}",
                        rule.name,
                        clause.dimension,
                        self.dimensions.len()
                    ))
                })?;
                if let Some(level) = clause
                    .levels
                    .iter()
                    .find(|&&level| level >= dimension.level_count)
                {
                    return Err(config(format!(
                        "rule `{}`: level id `{level}` of `{}` is out of range 0..{}",
                        rule.name, dimension.name, dimension.level_count
                    )));
                }
            }
        }
        for derived in &self.derived {
            if derived.dimensions.is_empty() {
                return Err(config(format!(
                    "derived column `{}` is indexed by no dimension",
                    derived.name
                )));
            }
            let mut size: usize = 1;
            for &index in &derived.dimensions {
                let dimension = self.dimensions.get(index).ok_or_else(|| {
                    config(format!(
                        "derived column `{}` names dimension index `{index}`; the tree has {}",
                        derived.name,
                        self.dimensions.len()
                    ))
                })?;
                size = size
                    .checked_mul(dimension.level_count as usize)
                    .ok_or_else(|| {
                        config(format!("derived column `{}` is too large", derived.name))
                    })?;
            }
            if derived.values.len() != size {
                return Err(ScenarioError::Data(format!(
                    "derived column `{}` has {} values; its dimensions need {size}",
                    derived.name,
                    derived.values.len()
                )));
            }
        }
        Ok(())
    }

    fn block_combinations(&self, block: &Block) -> Result<u64, ScenarioError> {
        block.levels.iter().try_fold(1u64, |product, levels| {
            product.checked_mul(levels.len() as u64).ok_or_else(|| {
                config(format!(
                    "block `{}` has more than 2^64 combinations",
                    block.name
                ))
            })
        })
    }

    /// Row-major strides of a derived table over its dimensions' level counts.
    pub(crate) fn derived_strides(&self, derived: &Derived) -> Vec<usize> {
        let mut strides = vec![0usize; derived.dimensions.len()];
        let mut stride = 1usize;
        for (slot, &dimension) in derived.dimensions.iter().enumerate().rev() {
            strides[slot] = stride;
            stride *= self.dimensions[dimension].level_count as usize;
        }
        strides
    }

    /// Strides of the key code: row-major over the dynamic dimensions' full level counts.
    fn key_strides(&self) -> Result<Vec<(usize, u64)>, ScenarioError> {
        let mut strides: Vec<(usize, u64)> = Vec::new();
        let mut stride: u64 = 1;
        for (index, dimension) in self.dimensions.iter().enumerate().rev() {
            if dimension.dynamic {
                strides.push((index, stride));
                stride = stride
                    .checked_mul(u64::from(dimension.level_count))
                    .ok_or_else(|| {
                        config("the dynamic dimensions have more than 2^64 combinations")
                    })?;
            }
        }
        strides.reverse();
        Ok(strides)
    }

    fn compiled_rules(&self) -> Vec<CompiledRule> {
        self.rules
            .iter()
            .map(|rule| CompiledRule {
                clauses: rule
                    .clauses
                    .iter()
                    .map(|clause| {
                        let mut mask =
                            vec![false; self.dimensions[clause.dimension].level_count as usize];
                        for &level in &clause.levels {
                            mask[level as usize] = true;
                        }
                        (clause.dimension, mask)
                    })
                    .collect(),
            })
            .collect()
    }

    /// Indices of the rules that can fire in `block` (every clause meets the block's levels).
    fn applicable_rules(&self, block: &Block, rules: &[CompiledRule]) -> Vec<usize> {
        rules
            .iter()
            .enumerate()
            .filter(|(_, rule)| {
                rule.clauses.iter().all(|(dimension, mask)| {
                    block.levels[*dimension]
                        .iter()
                        .any(|&level| mask[level as usize])
                })
            })
            .map(|(index, _)| index)
            .collect()
    }

    /// Counts per block (product, drops per rule, kept) without enumerating the rows: only the
    /// dimensions that appear in an applicable rule are iterated.
    pub fn plan(&self) -> Result<Vec<BlockPlan>, ScenarioError> {
        self.validate()?;
        let rules = self.compiled_rules();
        let mut plans = Vec::with_capacity(self.blocks.len());
        for block in &self.blocks {
            let combinations = self.block_combinations(block)?;
            let applicable = self.applicable_rules(block, &rules);
            let mut involved: Vec<usize> = applicable
                .iter()
                .flat_map(|&rule| rules[rule].clauses.iter().map(|(dimension, _)| *dimension))
                .collect();
            involved.sort_unstable();
            involved.dedup();
            let rest: u64 = (0..self.dimensions.len())
                .filter(|dimension| !involved.contains(dimension))
                .map(|dimension| block.levels[dimension].len() as u64)
                .product();
            let mut dropped = vec![0u64; self.rules.len()];
            let mut kept = 0u64;
            let mut current = vec![0u32; self.dimensions.len()];
            let mut digits = vec![0usize; involved.len()];
            'combinations: loop {
                for (slot, &dimension) in involved.iter().enumerate() {
                    current[dimension] = block.levels[dimension][digits[slot]];
                }
                match applicable
                    .iter()
                    .find(|&&rule| rules[rule].matches(&current))
                {
                    Some(&rule) => dropped[rule] += rest,
                    None => kept += rest,
                }
                for slot in (0..involved.len()).rev() {
                    digits[slot] += 1;
                    if digits[slot] < block.levels[involved[slot]].len() {
                        continue 'combinations;
                    }
                    digits[slot] = 0;
                }
                break;
            }
            plans.push(BlockPlan {
                name: block.name.clone(),
                combinations,
                dropped,
                kept,
            });
        }
        let mut total: u64 = 0;
        for plan in &plans {
            total = total
                .checked_add(plan.kept)
                .ok_or_else(|| config("the tree has more than 2^64 scenarios"))?;
        }
        Ok(plans)
    }
}

/// Streams the scenario rows of a [`TreeSpec`] chunk by chunk and collects the key table.
pub struct Enumerator {
    spec: TreeSpec,
    rules: Vec<CompiledRule>,
    block_rules: Vec<Vec<usize>>,
    derived: Vec<CompiledDerived>,
    key_strides: Vec<(usize, u64)>,
    block_index: usize,
    position: u64,
    next_scenario_id: u64,
    key_ids: KeyIndex,
    key_codes: Vec<u64>,
    key_counts: Vec<u64>,
    dropped: Vec<Vec<u64>>,
}

impl Enumerator {
    /// Validate and compile `spec`.
    pub fn new(spec: TreeSpec) -> Result<Self, ScenarioError> {
        spec.validate()?;
        let rules = spec.compiled_rules();
        let block_rules = spec
            .blocks
            .iter()
            .map(|block| spec.applicable_rules(block, &rules))
            .collect();
        let derived = spec
            .derived
            .iter()
            .map(|derived| CompiledDerived {
                dimensions: derived.dimensions.clone(),
                strides: spec.derived_strides(derived),
                values: derived.values.clone(),
            })
            .collect();
        let key_strides = spec.key_strides()?;
        let key_space: u64 = spec
            .dimensions
            .iter()
            .filter(|dimension| dimension.dynamic)
            .map(|dimension| u64::from(dimension.level_count))
            .product();
        let dropped = vec![vec![0u64; spec.rules.len()]; spec.blocks.len()];
        Ok(Self {
            spec,
            rules,
            block_rules,
            derived,
            key_strides,
            block_index: 0,
            position: 0,
            next_scenario_id: 0,
            key_ids: KeyIndex::new(key_space),
            key_codes: Vec::new(),
            key_counts: Vec::new(),
            dropped,
        })
    }

    /// The spec being enumerated.
    pub fn spec(&self) -> &TreeSpec {
        &self.spec
    }

    /// Whether every block has been enumerated.
    pub fn is_done(&self) -> bool {
        self.block_index >= self.spec.blocks.len()
    }

    /// Drops counted so far, per block and rule (equal to [`TreeSpec::plan`] once done).
    pub fn dropped(&self) -> &[Vec<u64>] {
        &self.dropped
    }

    /// Number of distinct simulation keys met so far.
    pub fn key_count(&self) -> usize {
        self.key_codes.len()
    }

    fn key_id(&mut self, code: u64, last: &mut Option<(u64, u32)>) -> Result<u32, ScenarioError> {
        if let Some((last_code, last_id)) = *last {
            if last_code == code {
                return Ok(last_id);
            }
        }
        let next = self.key_codes.len();
        let id = match self.key_ids.get(code) {
            Some(id) => id,
            None => {
                let id = u32::try_from(next)
                    .ok()
                    .filter(|&id| id != u32::MAX)
                    .ok_or_else(|| {
                        config("more than 2^32 - 1 simulation keys; enumerate fewer intersections at once")
                    })?;
                self.key_ids.insert(code, id);
                self.key_codes.push(code);
                self.key_counts.push(0);
                id
            }
        };
        *last = Some((code, id));
        Ok(id)
    }

    /// Produce up to `max_rows` kept scenarios; an empty chunk means the tree is exhausted.
    ///
    /// Columns are filled segment by segment, column-wise: within a block, the level of a
    /// dimension is constant over runs of `repeat` consecutive rows (`repeat` = product of the
    /// sizes of the faster dimensions), so each column is a sequence of runs rather than a
    /// per-row digit computation. Rules, keys and derived values are then evaluated over whole
    /// columns.
    pub fn next_chunk(&mut self, max_rows: usize) -> Result<Chunk, ScenarioError> {
        self.next_chunk_with(max_rows, true)
    }

    /// [`Self::next_chunk`], with the derived values only if `derived` (else
    /// [`Chunk::derived`] holds empty columns: the Parquet writer looks derived values up from
    /// the levels itself).
    pub fn next_chunk_with(
        &mut self,
        max_rows: usize,
        derived: bool,
    ) -> Result<Chunk, ScenarioError> {
        if max_rows == 0 {
            return Err(config("`chunk_rows` must be at least 1"));
        }
        let dimension_count = self.spec.dimensions.len();
        let mut chunk = Chunk {
            levels: vec![Vec::new(); dimension_count],
            derived: vec![Vec::new(); self.derived.len()],
            ..Chunk::default()
        };
        while chunk.len() < max_rows && self.block_index < self.spec.blocks.len() {
            let block_index = self.block_index;
            let combinations = self
                .spec
                .block_combinations(&self.spec.blocks[block_index])?;
            if self.position >= combinations {
                self.block_index += 1;
                self.position = 0;
                continue;
            }
            let take = (combinations - self.position).min((max_rows - chunk.len()) as u64) as usize;
            let mut segment = self.segment_levels(block_index, take);
            self.position += take as u64;
            let kept = self.apply_rules(block_index, &mut segment);
            if kept == 0 {
                continue;
            }
            self.append_segment(block_index, segment, kept, derived, &mut chunk)?;
        }
        Ok(chunk)
    }

    /// Level columns of the next `take` rows of block `block_index` from `self.position`.
    fn segment_levels(&self, block_index: usize, take: usize) -> Vec<Vec<u32>> {
        let block = &self.spec.blocks[block_index];
        let mut repeat: u64 = 1;
        let mut columns = vec![Vec::new(); block.levels.len()];
        for (dimension, levels) in block.levels.iter().enumerate().rev() {
            let size = levels.len() as u64;
            let mut digit = ((self.position / repeat) % size) as usize;
            let mut run_left = (repeat - self.position % repeat) as usize;
            if size == 1 {
                // A fixed level: one constant run.
                columns[dimension] = vec![levels[0]; take];
                continue;
            }
            let mut column = Vec::with_capacity(take);
            if repeat == 1 {
                // The fastest varying dimension: its levels cycle row by row; copy whole cycles.
                let cycles = 256usize.div_ceil(levels.len());
                let pattern: Vec<u32> = levels.repeat(cycles);
                while column.len() < take {
                    let count = (pattern.len() - digit).min(take - column.len());
                    column.extend_from_slice(&pattern[digit..digit + count]);
                    digit = 0;
                }
            }
            while column.len() < take {
                let run = run_left.min(take - column.len());
                column.extend(std::iter::repeat_n(levels[digit], run));
                digit = if digit + 1 == levels.len() {
                    0
                } else {
                    digit + 1
                };
                run_left = repeat as usize;
            }
            columns[dimension] = column;
            repeat = repeat.saturating_mul(size);
        }
        columns
    }

    /// Drop the rows that a rule matches (counting them) and return how many remain.
    fn apply_rules(&mut self, block_index: usize, segment: &mut [Vec<u32>]) -> usize {
        let rows = segment.first().map_or(0, Vec::len);
        let applicable = &self.block_rules[block_index];
        if applicable.is_empty() {
            return rows;
        }
        let mut keep = vec![true; rows];
        for &rule in applicable {
            let mut matched = vec![true; rows];
            for (dimension, mask) in &self.rules[rule].clauses {
                for (flag, &level) in matched.iter_mut().zip(&segment[*dimension]) {
                    *flag &= mask[level as usize];
                }
            }
            let mut count = 0u64;
            for (kept, &hit) in keep.iter_mut().zip(&matched) {
                let drop = *kept && hit;
                count += u64::from(drop);
                *kept &= !drop;
            }
            self.dropped[block_index][rule] += count;
        }
        let kept = keep.iter().filter(|&&flag| flag).count();
        if kept < rows {
            for column in segment.iter_mut() {
                let mut flags = keep.iter();
                column.retain(|_| flags.next().copied().unwrap_or(false));
            }
        }
        kept
    }

    /// Append a segment of kept rows (level columns) to the chunk, with keys and derived values.
    fn append_segment(
        &mut self,
        block_index: usize,
        segment: Vec<Vec<u32>>,
        rows: usize,
        derived_values: bool,
        chunk: &mut Chunk,
    ) -> Result<(), ScenarioError> {
        chunk.key.reserve(rows);
        // Key codes column-wise, then one key lookup per run of equal codes.
        let mut codes = vec![0u64; rows];
        for &(dimension, stride) in &self.key_strides {
            for (code, &level) in codes.iter_mut().zip(&segment[dimension]) {
                *code += u64::from(level) * stride;
            }
        }
        let mut last: Option<(u64, u32)> = None;
        let mut position = 0;
        while position < rows {
            let code = codes[position];
            let run = codes[position..]
                .iter()
                .position(|&other| other != code)
                .unwrap_or(rows - position);
            let key = self.key_id(code, &mut last)?;
            self.key_counts[key as usize] += run as u64;
            chunk.key.extend(std::iter::repeat_n(key, run));
            position += run;
        }
        let first_id = self.next_scenario_id;
        chunk.scenario_id.extend(first_id..first_id + rows as u64);
        self.next_scenario_id += rows as u64;
        chunk
            .block
            .extend(std::iter::repeat_n(block_index as u32, rows));
        let derived_columns = if derived_values {
            chunk.derived.len()
        } else {
            0
        };
        for (column, derived) in chunk
            .derived
            .iter_mut()
            .zip(&self.derived)
            .take(derived_columns)
        {
            column.reserve(rows);
            match (derived.dimensions.as_slice(), derived.strides.as_slice()) {
                ([first], [_]) => column.extend(
                    segment[*first]
                        .iter()
                        .map(|&level| derived.values[level as usize]),
                ),
                ([first, second], [first_stride, _]) => column.extend(
                    segment[*first]
                        .iter()
                        .zip(&segment[*second])
                        .map(|(&a, &b)| derived.values[a as usize * first_stride + b as usize]),
                ),
                _ => {
                    let mut index = vec![0usize; rows];
                    for (&dimension, &stride) in derived.dimensions.iter().zip(&derived.strides) {
                        for (slot, &level) in index.iter_mut().zip(&segment[dimension]) {
                            *slot += level as usize * stride;
                        }
                    }
                    column.extend(index.iter().map(|&slot| derived.values[slot]));
                }
            }
        }
        for (column, levels) in chunk.levels.iter_mut().zip(segment) {
            if column.is_empty() {
                *column = levels;
            } else {
                column.extend(levels);
            }
        }
        Ok(())
    }

    /// The key table of every key met so far (all keys once [`Enumerator::is_done`]).
    pub fn keys(&self) -> KeyTable {
        let dimensions: Vec<usize> = self
            .key_strides
            .iter()
            .map(|&(dimension, _)| dimension)
            .collect();
        let mut levels = vec![Vec::with_capacity(self.key_codes.len()); dimensions.len()];
        let derived_columns: Vec<usize> = self
            .derived
            .iter()
            .enumerate()
            .filter(|(_, derived)| {
                derived
                    .dimensions
                    .iter()
                    .all(|dimension| self.spec.dimensions[*dimension].dynamic)
            })
            .map(|(index, _)| index)
            .collect();
        let mut derived = vec![Vec::with_capacity(self.key_codes.len()); derived_columns.len()];
        let mut seed = Vec::with_capacity(self.key_codes.len());
        let mut current = vec![0u32; self.spec.dimensions.len()];
        for &code in &self.key_codes {
            for (slot, &(dimension, stride)) in self.key_strides.iter().enumerate() {
                let level = ((code / stride)
                    % u64::from(self.spec.dimensions[dimension].level_count))
                    as u32;
                current[dimension] = level;
                levels[slot].push(level);
            }
            for (slot, &column) in derived_columns.iter().enumerate() {
                derived[slot].push(self.derived[column].value(&current));
            }
            seed.push((splitmix64(self.spec.seed ^ splitmix64(code)) >> 33) as u32);
        }
        KeyTable {
            dimensions,
            levels,
            derived_columns,
            derived,
            seed,
            scenario_count: self.key_counts.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dimension(name: &str, level_count: u32, dynamic: bool) -> Dimension {
        Dimension {
            name: name.to_string(),
            level_count,
            dynamic,
        }
    }

    /// intersection(3, dynamic) × hour(2, dynamic) × season(4) × weather(3: clear, rain, snow).
    fn small_spec() -> TreeSpec {
        TreeSpec {
            dimensions: vec![
                dimension("intersection", 3, true),
                dimension("hour", 2, true),
                dimension("season", 4, false),
                dimension("weather", 3, false),
            ],
            blocks: vec![
                Block {
                    name: "a".into(),
                    levels: vec![vec![0, 1, 2], vec![0, 1], vec![0, 1, 2, 3], vec![0]],
                },
                Block {
                    name: "b".into(),
                    levels: vec![vec![0, 1, 2], vec![0, 1], vec![0, 1, 2, 3], vec![1, 2]],
                },
            ],
            rules: vec![Rule {
                name: "snow outside winter".into(),
                clauses: vec![
                    Clause {
                        dimension: 2,
                        levels: vec![1, 2, 3],
                    },
                    Clause {
                        dimension: 3,
                        levels: vec![2],
                    },
                ],
            }],
            derived: vec![Derived {
                name: "temperature".into(),
                dimensions: vec![2, 3],
                values: (0..12).map(f64::from).collect(),
            }],
            seed: 7,
        }
    }

    #[test]
    fn plan_counts_blocks_and_drops() -> Result<(), ScenarioError> {
        let plans = small_spec().plan()?;
        assert_eq!(plans[0].combinations, 24);
        assert_eq!(plans[0].kept, 24);
        assert_eq!(plans[1].combinations, 48);
        assert_eq!(plans[1].dropped, vec![18]);
        assert_eq!(plans[1].kept, 30);
        Ok(())
    }

    #[test]
    fn chunks_match_plan_and_keys() -> Result<(), ScenarioError> {
        let spec = small_spec();
        let plans = spec.plan()?;
        let mut enumerator = Enumerator::new(spec)?;
        let mut rows = 0;
        let mut keys_seen = Vec::new();
        loop {
            let chunk = enumerator.next_chunk(7)?;
            if chunk.is_empty() {
                break;
            }
            for row in 0..chunk.len() {
                assert_eq!(chunk.scenario_id[row], rows as u64);
                let season = chunk.levels[2][row];
                let weather = chunk.levels[3][row];
                assert!(!(season > 0 && weather == 2), "a dropped row was emitted");
                assert_eq!(chunk.derived[0][row], f64::from(season * 3 + weather));
                keys_seen.push((chunk.key[row], chunk.levels[0][row], chunk.levels[1][row]));
                rows += 1;
            }
        }
        assert_eq!(rows as u64, plans.iter().map(|plan| plan.kept).sum::<u64>());
        assert_eq!(enumerator.dropped()[1], plans[1].dropped);
        let keys = enumerator.keys();
        assert_eq!(keys.seed.len(), 6);
        for (key, intersection, hour) in keys_seen {
            assert_eq!(keys.levels[0][key as usize], intersection);
            assert_eq!(keys.levels[1][key as usize], hour);
        }
        assert_eq!(keys.scenario_count.iter().sum::<u64>(), rows as u64);
        assert!(keys.derived.is_empty());
        Ok(())
    }

    #[test]
    fn bad_specs_are_config_errors() {
        let mut spec = small_spec();
        spec.blocks[0].levels[1] = vec![];
        assert!(
            matches!(spec.validate(), Err(ScenarioError::Config(message)) if message.contains("`hour`"))
        );
        let mut spec = small_spec();
        spec.blocks[0].levels[2] = vec![0, 9];
        assert!(matches!(spec.validate(), Err(ScenarioError::Config(_))));
        let mut spec = small_spec();
        spec.derived[0].values.pop();
        assert!(matches!(spec.validate(), Err(ScenarioError::Data(_))));
        let mut spec = small_spec();
        spec.dimensions[1].name = "intersection".into();
        assert!(matches!(spec.validate(), Err(ScenarioError::Config(_))));
    }

    /// A random tree: 1–4 dimensions, 1–3 blocks of random level subsets, 0–2 rules.
    fn random_spec() -> impl proptest::strategy::Strategy<Value = TreeSpec> {
        use proptest::prelude::*;
        let dimensions = prop::collection::vec((1u32..5, any::<bool>()), 1..5);
        (dimensions, any::<u64>())
            .prop_flat_map(|(dimensions, seed)| {
                let counts: Vec<u32> = dimensions.iter().map(|(count, _)| *count).collect();
                let subset = |count: u32| {
                    prop::collection::btree_set(0..count, 1..=count as usize)
                        .prop_map(|set| set.into_iter().collect::<Vec<u32>>())
                };
                let block = counts
                    .iter()
                    .map(|&count| subset(count))
                    .collect::<Vec<_>>();
                let blocks = prop::collection::vec(block, 1..4);
                let clause = {
                    let counts = counts.clone();
                    (0..counts.len()).prop_flat_map(move |dimension| {
                        prop::collection::btree_set(
                            0..counts[dimension],
                            1..=counts[dimension] as usize,
                        )
                        .prop_map(move |set| Clause {
                            dimension,
                            levels: set.into_iter().collect(),
                        })
                    })
                };
                let rules = prop::collection::vec(prop::collection::vec(clause, 1..3), 0..3);
                (Just(dimensions), blocks, rules, Just(seed))
            })
            .prop_map(|(dimensions, blocks, rules, seed)| TreeSpec {
                dimensions: dimensions
                    .iter()
                    .enumerate()
                    .map(|(index, &(level_count, dynamic))| Dimension {
                        name: format!("d{index}"),
                        level_count,
                        dynamic,
                    })
                    .collect(),
                blocks: blocks
                    .into_iter()
                    .enumerate()
                    .map(|(index, levels)| Block {
                        name: format!("b{index}"),
                        levels,
                    })
                    .collect(),
                rules: rules
                    .into_iter()
                    .enumerate()
                    .map(|(index, clauses)| Rule {
                        name: format!("r{index}"),
                        clauses,
                    })
                    .collect(),
                derived: vec![Derived {
                    name: "first".into(),
                    dimensions: vec![0],
                    values: (0..dimensions[0].0).map(f64::from).collect(),
                }],
                seed,
            })
    }

    proptest::proptest! {
        /// Chunked enumeration keeps exactly what the plan counts, drops what no rule allows,
        /// and maps every row to the one key with its dynamic levels.
        #[test]
        fn enumeration_matches_plan_and_keys(spec in random_spec(), chunk_rows in 1usize..40) {
            let plans = spec.plan().map_err(|error| proptest::test_runner::TestCaseError::fail(error.to_string()))?;
            let mut enumerator = Enumerator::new(spec.clone())
                .map_err(|error| proptest::test_runner::TestCaseError::fail(error.to_string()))?;
            let mut rows = Vec::new();
            loop {
                let chunk = enumerator.next_chunk(chunk_rows)
                    .map_err(|error| proptest::test_runner::TestCaseError::fail(error.to_string()))?;
                if chunk.is_empty() {
                    break;
                }
                proptest::prop_assert!(chunk.len() <= chunk_rows);
                for row in 0..chunk.len() {
                    let levels: Vec<u32> = chunk.levels.iter().map(|column| column[row]).collect();
                    proptest::prop_assert_eq!(chunk.derived[0][row], f64::from(levels[0]));
                    rows.push((chunk.scenario_id[row], chunk.block[row], chunk.key[row], levels));
                }
            }
            let kept: u64 = plans.iter().map(|plan| plan.kept).sum();
            proptest::prop_assert_eq!(rows.len() as u64, kept);
            for (block, plan) in plans.iter().enumerate() {
                proptest::prop_assert_eq!(&enumerator.dropped()[block], &plan.dropped);
                proptest::prop_assert_eq!(plan.kept + plan.dropped.iter().sum::<u64>(), plan.combinations);
            }
            let keys = enumerator.keys();
            let mut per_key = vec![0u64; keys.seed.len()];
            for (position, (id, block, key, levels)) in rows.iter().enumerate() {
                proptest::prop_assert_eq!(*id, position as u64);
                for rule in &spec.rules {
                    let hit = rule.clauses.iter().all(|clause| clause.levels.contains(&levels[clause.dimension]));
                    proptest::prop_assert!(!hit, "a row a rule drops was emitted");
                }
                for (dimension, level) in levels.iter().enumerate() {
                    proptest::prop_assert!(spec.blocks[*block as usize].levels[dimension].contains(level));
                }
                for (slot, &dimension) in keys.dimensions.iter().enumerate() {
                    proptest::prop_assert_eq!(keys.levels[slot][*key as usize], levels[dimension]);
                }
                per_key[*key as usize] += 1;
            }
            proptest::prop_assert_eq!(per_key, keys.scenario_count.clone());
            let mut distinct: Vec<Vec<u32>> = (0..keys.seed.len())
                .map(|key| keys.levels.iter().map(|column| column[key]).collect())
                .collect();
            let count = distinct.len();
            distinct.sort();
            distinct.dedup();
            proptest::prop_assert_eq!(distinct.len(), count, "two keys share their dynamic levels");
        }
    }
}
