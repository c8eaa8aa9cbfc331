//! Bindings of `ecorust-scenario`: the streaming scenario enumerator, partitions and the
//! training grid. Inputs are plain tuples and numpy arrays; outputs are numpy arrays handed
//! over without copies (`IntoPyArray`), from which `ecorust.scenarios` builds Polars frames.

use std::fs::File;
use std::path::PathBuf;

use ecorust_scenario as core;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::{detach, CoreError, Kind};

/// `(name, level_count, dynamic)`.
type DimensionTuple = (String, u32, bool);
/// `(name, levels per dimension)`.
type BlockTuple = (String, Vec<Vec<u32>>);
/// `(name, [(dimension index, level ids)])`.
type RuleTuple = (String, Vec<(usize, Vec<u32>)>);
/// `(name, combinations, dropped per rule, kept)` of one block.
type BlockPlanTuple = (String, u64, Vec<u64>, u64);
/// `(name, dimension indices, row-major value table)`.
type DerivedTuple<'py> = (String, Vec<usize>, PyReadonlyArray1<'py, f64>);
/// `(name, source, index, dictionary dtype, dictionary values)` of a Parquet column: source is
/// `scenario_id`, `key`, `block`, `level` (index = dimension) or `derived` (index = derived
/// column); dtype is `utf8`, `int64`, `float64` or empty (no dictionary).
type ColumnTuple<'py> = (String, String, usize, String, Bound<'py, PyAny>);

fn dictionary(name: &str, dtype: &str, values: &Bound<'_, PyAny>) -> PyResult<core::Dictionary> {
    Ok(match dtype {
        "utf8" => core::Dictionary::Utf8(values.extract()?),
        "int64" => core::Dictionary::Int64(values.extract()?),
        "float64" => core::Dictionary::Float64(values.extract()?),
        other => {
            return Err(CoreError::new(
                Kind::Config,
                format!("column `{name}`: dictionary dtype `{other}` is unknown; allowed: utf8, int64, float64"),
            )
            .into())
        }
    })
}

fn output_column(column: ColumnTuple<'_>) -> PyResult<core::OutputColumn> {
    let (name, source, index, dtype, values) = column;
    let source = match source.as_str() {
        "scenario_id" => core::Source::ScenarioId,
        "key" => core::Source::Key,
        "block" => core::Source::Block(dictionary(&name, &dtype, &values)?),
        "level" => core::Source::Level {
            dimension: index,
            values: dictionary(&name, &dtype, &values)?,
        },
        "derived" => core::Source::Derived(index),
        other => {
            return Err(CoreError::new(
                Kind::Config,
                format!(
                    "column `{name}`: source `{other}` is unknown; allowed: scenario_id, key, block, level, derived"
                ),
            )
            .into())
        }
    };
    Ok(core::OutputColumn { name, source })
}

fn chunk_dict<'py>(py: Python<'py>, chunk: core::Chunk) -> PyResult<Bound<'py, PyDict>> {
    let result = PyDict::new(py);
    result.set_item("scenario_id", chunk.scenario_id.into_pyarray(py))?;
    result.set_item("block", chunk.block.into_pyarray(py))?;
    result.set_item("key", chunk.key.into_pyarray(py))?;
    let levels = PyList::empty(py);
    for column in chunk.levels {
        levels.append(column.into_pyarray(py))?;
    }
    result.set_item("levels", levels)?;
    let derived = PyList::empty(py);
    for column in chunk.derived {
        derived.append(column.into_pyarray(py))?;
    }
    result.set_item("derived", derived)?;
    Ok(result)
}

/// Writes the chunks of a [`ScenarioEnumerator`] to a Parquet file, one row group per chunk
/// (see `ecorust_scenario::parquet`).
#[pyclass(name = "ScenarioParquetWriter", module = "ecorust._core")]
pub struct ScenarioParquetWriter {
    inner: Option<core::ParquetWriter<File>>,
    path: PathBuf,
}

#[pymethods]
impl ScenarioParquetWriter {
    #[new]
    #[pyo3(signature = (enumerator, path, columns, metadata, level, threads=0))]
    fn new(
        enumerator: PyRef<'_, ScenarioEnumerator>,
        path: PathBuf,
        columns: Vec<ColumnTuple<'_>>,
        metadata: Vec<(String, String)>,
        level: i32,
        threads: usize,
    ) -> PyResult<Self> {
        let columns = columns
            .into_iter()
            .map(output_column)
            .collect::<PyResult<Vec<_>>>()?;
        let file = File::create(&path).map_err(|error| {
            CoreError::new(
                Kind::Data,
                format!("cannot create `{}`: {error}", path.display()),
            )
        })?;
        let inner = core::ParquetWriter::new(
            file,
            enumerator.inner.spec(),
            columns,
            metadata,
            level,
            threads,
        )
        .map_err(CoreError::from)?;
        Ok(Self {
            inner: Some(inner),
            path,
        })
    }

    /// Rows written so far.
    #[getter]
    fn rows(&self) -> u64 {
        self.inner.as_ref().map_or(0, |inner| inner.rows())
    }

    /// Write the footer and close the file.
    fn finish(&mut self, py: Python<'_>) -> PyResult<()> {
        let inner = self.inner.take().ok_or_else(|| {
            CoreError::new(
                Kind::Config,
                format!("`{}` is already finished", self.path.display()),
            )
        })?;
        let path = self.path.display().to_string();
        detach(py, move || {
            inner
                .finish()
                .map(|_| ())
                .map_err(|error| CoreError::new(Kind::Data, format!("`{path}`: {error}")))
        })
    }
}

fn slice_of<'a, T: numpy::Element>(
    array: &'a PyReadonlyArray1<'_, T>,
    what: &str,
) -> PyResult<&'a [T]> {
    array.as_slice().map_err(|_| {
        CoreError::new(
            Kind::Data,
            format!("`{what}` must be a contiguous 1-d array"),
        )
        .into()
    })
}

/// Streams a scenario tree as columnar chunks (see `ecorust_scenario::tree`).
#[pyclass(name = "ScenarioEnumerator", module = "ecorust._core")]
pub struct ScenarioEnumerator {
    inner: core::Enumerator,
}

#[pymethods]
impl ScenarioEnumerator {
    #[new]
    #[pyo3(signature = (dimensions, blocks, rules, derived, seed))]
    fn new(
        py: Python<'_>,
        dimensions: Vec<DimensionTuple>,
        blocks: Vec<BlockTuple>,
        rules: Vec<RuleTuple>,
        derived: Vec<DerivedTuple<'_>>,
        seed: u64,
    ) -> PyResult<Self> {
        let mut derived_columns = Vec::with_capacity(derived.len());
        for (name, dimensions, values) in &derived {
            derived_columns.push(core::Derived {
                name: name.clone(),
                dimensions: dimensions.clone(),
                values: slice_of(values, name)?.to_vec(),
            });
        }
        let spec = core::TreeSpec {
            dimensions: dimensions
                .into_iter()
                .map(|(name, level_count, dynamic)| core::Dimension {
                    name,
                    level_count,
                    dynamic,
                })
                .collect(),
            blocks: blocks
                .into_iter()
                .map(|(name, levels)| core::Block { name, levels })
                .collect(),
            rules: rules
                .into_iter()
                .map(|(name, clauses)| core::Rule {
                    name,
                    clauses: clauses
                        .into_iter()
                        .map(|(dimension, levels)| core::Clause { dimension, levels })
                        .collect(),
                })
                .collect(),
            derived: derived_columns,
            seed,
        };
        let inner = detach(py, move || core::Enumerator::new(spec))?;
        Ok(Self { inner })
    }

    /// Per block: `(name, combinations, dropped per rule, kept)`, computed without enumerating.
    fn plan(&self, py: Python<'_>) -> PyResult<Vec<BlockPlanTuple>> {
        let spec = self.inner.spec();
        let plans = detach(py, || spec.plan())?;
        Ok(plans
            .into_iter()
            .map(|plan| (plan.name, plan.combinations, plan.dropped, plan.kept))
            .collect())
    }

    /// The next chunk as a dict of numpy arrays, or `None` when the tree is exhausted.
    fn next_chunk<'py>(
        mut slf: PyRefMut<'py, Self>,
        py: Python<'py>,
        max_rows: usize,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let inner = &mut slf.inner;
        let chunk = detach(py, || inner.next_chunk(max_rows))?;
        if chunk.is_empty() {
            return Ok(None);
        }
        Ok(Some(chunk_dict(py, chunk)?))
    }

    /// Enumerate the next chunk and write it to `writer` as one row group. Returns `None`
    /// when the tree is exhausted, else `(rows, chunk)` where `chunk` is the dict of
    /// [`ScenarioEnumerator::next_chunk`] if `collect`, else `None`.
    #[pyo3(signature = (writer, max_rows, collect=false))]
    fn write_chunk<'py>(
        mut slf: PyRefMut<'py, Self>,
        py: Python<'py>,
        mut writer: PyRefMut<'py, ScenarioParquetWriter>,
        max_rows: usize,
        collect: bool,
    ) -> PyResult<Option<(usize, Option<Bound<'py, PyDict>>)>> {
        let path = writer.path.display().to_string();
        let sink = writer
            .inner
            .as_mut()
            .ok_or_else(|| CoreError::new(Kind::Config, format!("`{path}` is already finished")))?;
        let inner = &mut slf.inner;
        let (rows, kept) = detach(py, || {
            // The writer looks derived values up from the levels; the frame needs them.
            let chunk = inner.next_chunk_with(max_rows, collect)?;
            let rows = chunk.len();
            let kept = collect.then(|| chunk.clone());
            sink.write_chunk(chunk)
                .map_err(|error| CoreError::new(Kind::Data, format!("`{path}`: {error}")))?;
            Ok::<_, CoreError>((rows, kept))
        })?;
        if rows == 0 {
            return Ok(None);
        }
        Ok(Some((
            rows,
            kept.map(|chunk| chunk_dict(py, chunk)).transpose()?,
        )))
    }

    /// The keys met so far as a dict of numpy arrays (`dimensions`, `levels`,
    /// `derived_columns`, `derived`, `seed`, `scenario_count`).
    fn keys<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let inner = &self.inner;
        let keys = detach(py, || Ok::<_, CoreError>(inner.keys()))?;
        let result = PyDict::new(py);
        result.set_item("dimensions", keys.dimensions)?;
        let levels = PyList::empty(py);
        for column in keys.levels {
            levels.append(column.into_pyarray(py))?;
        }
        result.set_item("levels", levels)?;
        result.set_item("derived_columns", keys.derived_columns)?;
        let derived = PyList::empty(py);
        for column in keys.derived {
            derived.append(column.into_pyarray(py))?;
        }
        result.set_item("derived", derived)?;
        result.set_item("seed", keys.seed.into_pyarray(py))?;
        result.set_item("scenario_count", keys.scenario_count.into_pyarray(py))?;
        Ok(result)
    }

    /// Drops counted so far, per block and rule.
    fn dropped(&self) -> Vec<Vec<u64>> {
        self.inner.dropped().to_vec()
    }

    /// Whether every block has been enumerated.
    #[getter]
    fn done(&self) -> bool {
        self.inner.is_done()
    }

    /// Number of distinct simulation keys met so far.
    #[getter]
    fn key_count(&self) -> usize {
        self.inner.key_count()
    }
}

/// Partition id per approach (−1 where there is none), vectorised over numpy arrays.
#[pyfunction]
fn scenario_partition_of<'py>(
    py: Python<'py>,
    num_lane: PyReadonlyArray1<'py, i64>,
    phase_count: PyReadonlyArray1<'py, i64>,
    penetration: PyReadonlyArray1<'py, f64>,
    adoption_levels: Vec<f64>,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let lanes = slice_of(&num_lane, "num_lane")?;
    let phases = slice_of(&phase_count, "phase_count")?;
    let penetrations = slice_of(&penetration, "penetration")?;
    if lanes.len() != phases.len() || lanes.len() != penetrations.len() {
        return Err(CoreError::new(
            Kind::Data,
            format!(
                "`num_lane`, `phase_count` and `penetration` have lengths {}, {} and {}; they must be equal",
                lanes.len(),
                phases.len(),
                penetrations.len()
            ),
        )
        .into());
    }
    let partitions = detach(py, || {
        Ok::<_, CoreError>(
            lanes
                .iter()
                .zip(phases)
                .zip(penetrations)
                .map(|((&lanes, &phases), &penetration)| {
                    core::partition_of(lanes, phases, penetration, &adoption_levels)
                        .map_or(-1, i64::from)
                })
                .collect::<Vec<i64>>(),
        )
    })?;
    Ok(partitions.into_pyarray(py))
}

/// The seven lane/phase classes:
/// `(name, min_lanes, max_lanes, min_phases, max_phases, representative_lanes, representative_phases)`.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn scenario_lane_phase_classes() -> Vec<(&'static str, u32, Option<u32>, u32, Option<u32>, u32, u32)>
{
    core::LANE_PHASE_CLASSES
        .iter()
        .map(|class| {
            (
                class.name,
                class.min_lanes,
                class.max_lanes,
                class.min_phases,
                class.max_phases,
                class.representative_lanes,
                class.representative_phases,
            )
        })
        .collect()
}

/// The full product of `(name, start, stop, count)` axes, one numpy array per axis.
#[pyfunction]
fn scenario_training_grid<'py>(
    py: Python<'py>,
    axes: Vec<(String, f64, f64, u32)>,
) -> PyResult<Bound<'py, PyList>> {
    let axes: Vec<core::Axis> = axes
        .into_iter()
        .map(|(name, start, stop, count)| core::Axis {
            name,
            start,
            stop,
            count,
        })
        .collect();
    let columns = detach(py, || core::training_grid(&axes))?;
    let result = PyList::empty(py);
    for column in columns {
        result.append(column.into_pyarray(py))?;
    }
    Ok(result)
}

/// Add this area's functions and classes to `ecorust._core`.
pub fn register(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_class::<ScenarioEnumerator>()?;
    module.add_class::<ScenarioParquetWriter>()?;
    module.add_function(wrap_pyfunction!(scenario_partition_of, module)?)?;
    module.add_function(wrap_pyfunction!(scenario_lane_phase_classes, module)?)?;
    module.add_function(wrap_pyfunction!(scenario_training_grid, module)?)?;
    Ok(())
}
