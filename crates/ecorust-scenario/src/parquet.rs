//! The Parquet writer of scenario chunks, on the `parquet` crate of the Apache Arrow Rust
//! project.
//!
//! Every column of the scenario table is a function of a few level ids: the block, a factor
//! level (season, hour, intersection…) or a derived-value table indexed by levels (temperature
//! by season × weather, inflow by intersection × hour). Those columns are dictionary-encoded
//! from their keys (the level id, block index or derived-table index of each row) by
//! [`crate::pages`]: the dictionary page holds the table entries the row group uses, in order
//! of first use, and the data pages their indices, RLE/bit-packed; no row value is hashed and
//! statistics are taken over the used entries. The crate writes the page headers, the column
//! metadata and statistics, the column and offset indices and the footer
//! (`SerializedRowGroupWriter::append_column`). `scenario_id` and `simulation_key` go through
//! the crate's own Arrow column writers with `DELTA_BINARY_PACKED`. One row group per chunk,
//! written as soon as it is encoded (memory is bounded by one chunk); the columns of a row
//! group are encoded on up to `threads` threads. Pages are format v1 of at most
//! [`crate::pages::PAGE_ROWS`] rows, zstd-compressed; statistics (min, max, null count) per
//! column chunk and per page (the column and offset indices).
//!
//! Columns are `OPTIONAL`; a NaN in a float table is written as null. The library's own Arrow
//! schema is not stored: the caller passes the key-value metadata (e.g. the `ARROW:schema` that
//! Polars writes for the frame, so that Polars restores its `Enum` dtypes); without it, readers
//! see strings, `Int64`, `Float64`, `UInt64` (`scenario_id`) and `UInt32` (`simulation_key`).

use std::io::Write;
use std::sync::{Arc, Mutex};

use ::parquet::arrow::arrow_writer::{
    compute_leaves, ArrowColumnChunk, ArrowColumnWriter, ArrowRowGroupWriterFactory,
};
use ::parquet::arrow::ArrowSchemaConverter;
use ::parquet::basic::{Compression, Encoding, ZstdLevel};
use ::parquet::column::writer::ColumnCloseResult;
use ::parquet::errors::ParquetError;
use ::parquet::file::metadata::KeyValue;
use ::parquet::file::properties::WriterProperties;
use ::parquet::file::writer::SerializedFileWriter;
use ::parquet::schema::types::{ColumnDescPtr, ColumnPath};
use arrow_array::{ArrayRef, UInt32Array, UInt64Array};
use arrow_buffer::ScalarBuffer;
use arrow_schema::{DataType, Field, Schema};
use bytes::Bytes;

use crate::error::{config, ScenarioError};
use crate::pages::{dictionary_chunk, physical_type, Scratch};
use crate::tree::{Chunk, TreeSpec};

/// Values of a dictionary column, indexed by level id (or block index).
#[derive(Clone, Debug, PartialEq)]
pub enum Dictionary {
    /// UTF-8 strings (`BYTE_ARRAY`, logical type `STRING`).
    Utf8(Vec<String>),
    /// Signed 64-bit integers (`INT64`).
    Int64(Vec<i64>),
    /// 64-bit floats (`DOUBLE`); NaN is written as null.
    Float64(Vec<f64>),
}

impl Dictionary {
    pub(crate) fn len(&self) -> usize {
        match self {
            Dictionary::Utf8(values) => values.len(),
            Dictionary::Int64(values) => values.len(),
            Dictionary::Float64(values) => values.len(),
        }
    }
}

/// Where an output column takes its values from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// [`Chunk::scenario_id`] (`INT64`, unsigned 64-bit).
    ScenarioId,
    /// [`Chunk::key`] (`INT32`, unsigned 32-bit).
    Key,
    /// [`Chunk::block`] looked up in a dictionary with one entry per block.
    Block(Dictionary),
    /// The level of a dimension looked up in a dictionary with one entry per level.
    Level {
        /// Index of the dimension in [`TreeSpec::dimensions`].
        dimension: usize,
        /// One value per level id.
        values: Dictionary,
    },
    /// A derived column of the spec (`DOUBLE`; NaN is null), looked up in its table from the
    /// levels of its dimensions ([`Chunk::derived`] is not read).
    Derived(usize),
}

/// One column of the file, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputColumn {
    /// Column name.
    pub name: String,
    /// Where its values come from.
    pub source: Source,
}

/// Where a column's values come from, with its table compiled.
enum Kind {
    ScenarioId,
    Key,
    Block(Dictionary),
    Level(usize, Dictionary),
    /// A derived table: its dimensions with their row-major strides.
    Derived(Vec<(usize, u32)>, Dictionary),
}

/// The columns of one chunk (moved from the chunk, not copied).
struct ChunkBuffers {
    rows: usize,
    scenario_id: ScalarBuffer<u64>,
    key: ScalarBuffer<u32>,
    block: Vec<u32>,
    levels: Vec<Vec<u32>>,
}

fn parquet_error(error: ParquetError) -> ScenarioError {
    ScenarioError::Data(format!("cannot write the Parquet file: {error}"))
}

impl Kind {
    /// The Arrow type the column's Parquet type is derived from.
    fn data_type(&self) -> DataType {
        match self {
            Kind::ScenarioId => DataType::UInt64,
            Kind::Key => DataType::UInt32,
            Kind::Block(table) | Kind::Level(_, table) | Kind::Derived(_, table) => match table {
                Dictionary::Utf8(_) => DataType::Utf8,
                Dictionary::Int64(_) => DataType::Int64,
                Dictionary::Float64(_) => DataType::Float64,
            },
        }
    }
}

/// An encoded column chunk, ready to be appended to its row group.
enum Encoded {
    /// From the crate's Arrow column writer.
    Arrow(ArrowColumnChunk),
    /// From [`dictionary_chunk`]: the pages and their close result.
    Pages(Bytes, ColumnCloseResult),
}

/// A column encoded by a thread: its index and the result.
type Done = (usize, Result<Encoded, ScenarioError>);

/// A compiled output column.
struct Column {
    name: String,
    kind: Kind,
    field: Field,
    descr: ColumnDescPtr,
}

impl Column {
    /// Encode the column of `chunk`: with `writer` for `scenario_id` and `simulation_key`,
    /// from its keys otherwise.
    fn encode(
        &self,
        writer: ArrowColumnWriter,
        chunk: &ChunkBuffers,
        compression: Compression,
        scratch: &mut Scratch,
    ) -> Result<Encoded, ScenarioError> {
        let pages = |table: &Dictionary, keys: &[u32], scratch: &mut Scratch| {
            dictionary_chunk(&self.name, &self.descr, compression, table, keys, scratch)
                .map(|(bytes, close)| Encoded::Pages(bytes, close))
        };
        let array: ArrayRef = match &self.kind {
            Kind::ScenarioId => Arc::new(UInt64Array::new(chunk.scenario_id.clone(), None)),
            Kind::Key => Arc::new(UInt32Array::new(chunk.key.clone(), None)),
            Kind::Block(table) => return pages(table, &chunk.block, scratch),
            Kind::Level(dimension, table) => {
                return pages(table, &chunk.levels[*dimension], scratch)
            }
            Kind::Derived(strides, table) => {
                let mut index = vec![0u32; chunk.rows];
                for &(dimension, stride) in strides {
                    for (slot, &level) in index.iter_mut().zip(&chunk.levels[dimension]) {
                        *slot += level * stride;
                    }
                }
                return pages(table, &index, scratch);
            }
        };
        let mut writer = writer;
        for leaf in compute_leaves(&self.field, &array).map_err(parquet_error)? {
            writer.write(&leaf).map_err(parquet_error)?;
        }
        writer.close().map(Encoded::Arrow).map_err(parquet_error)
    }
}

/// Writes scenario chunks to a Parquet file, one row group per chunk.
pub struct ParquetWriter<W: Write + Send> {
    file: SerializedFileWriter<W>,
    factory: ArrowRowGroupWriterFactory,
    columns: Vec<Column>,
    compression: Compression,
    level: i32,
    threads: usize,
    rows: u64,
    row_groups: usize,
}

impl<W: Write + Send> ParquetWriter<W> {
    /// Start a file for the chunks of `spec` with `columns`, `metadata` key-value pairs, zstd
    /// `level` (1–22, or < 0 for zstd's fast levels) and `threads` encoding the columns of a
    /// row group (0: up to 2, as the machine allows).
    pub fn new(
        sink: W,
        spec: &TreeSpec,
        columns: Vec<OutputColumn>,
        metadata: Vec<(String, String)>,
        level: i32,
        threads: usize,
    ) -> Result<Self, ScenarioError> {
        if columns.is_empty() {
            return Err(config("a Parquet file needs at least one column"));
        }
        let zstd_level = ZstdLevel::try_new(level)
            .map_err(|error| config(format!("zstd level `{level}` is not usable: {error}")))?;
        let compression = Compression::ZSTD(zstd_level);
        let mut properties = WriterProperties::builder()
            .set_compression(compression)
            .set_max_row_group_row_count(None)
            .set_key_value_metadata((!metadata.is_empty()).then(|| {
                metadata
                    .into_iter()
                    .map(|(key, value)| KeyValue::new(key, value))
                    .collect()
            }));
        let mut compiled = Vec::with_capacity(columns.len());
        for column in columns {
            let table = |values: Dictionary, needed: usize, what: &str| {
                if values.len() != needed {
                    return Err(config(format!(
                        "column `{}` has {} dictionary values; the tree has {needed} {what}",
                        column.name,
                        values.len()
                    )));
                }
                Ok(values)
            };
            let kind = match column.source.clone() {
                Source::ScenarioId => Kind::ScenarioId,
                Source::Key => Kind::Key,
                Source::Block(values) => Kind::Block(table(values, spec.blocks.len(), "blocks")?),
                Source::Level { dimension, values } => {
                    let count = spec.dimensions.get(dimension).ok_or_else(|| {
                        config(format!(
                            "column `{}` names dimension index `{dimension}`; the tree has {}",
                            column.name,
                            spec.dimensions.len()
                        ))
                    })?;
                    Kind::Level(
                        dimension,
                        table(values, count.level_count as usize, "levels")?,
                    )
                }
                Source::Derived(index) => {
                    let derived = spec.derived.get(index).ok_or_else(|| {
                        config(format!(
                            "column `{}` names derived column `{index}`; the tree has {}",
                            column.name,
                            spec.derived.len()
                        ))
                    })?;
                    // Keys are u32 (below the remap marks of `pages`).
                    if derived.values.len() >= (u32::MAX - 1) as usize {
                        return Err(config(format!(
                            "column `{}`: derived table of {} values is too large",
                            column.name,
                            derived.values.len()
                        )));
                    }
                    let strides = derived
                        .dimensions
                        .iter()
                        .zip(spec.derived_strides(derived))
                        .map(|(&dimension, stride)| (dimension, stride as u32))
                        .collect();
                    Kind::Derived(strides, Dictionary::Float64(derived.values.clone()))
                }
            };
            if matches!(kind, Kind::ScenarioId | Kind::Key) {
                let path = ColumnPath::from(column.name.as_str());
                properties = properties
                    .set_column_dictionary_enabled(path.clone(), false)
                    .set_column_encoding(path, Encoding::DELTA_BINARY_PACKED);
            }
            let field = Field::new(column.name.as_str(), kind.data_type(), true);
            compiled.push((column.name, kind, field));
        }
        let properties = Arc::new(properties.build());
        let schema = Arc::new(Schema::new(
            compiled
                .iter()
                .map(|(_, _, field)| field.clone())
                .collect::<Vec<_>>(),
        ));
        let parquet_schema = ArrowSchemaConverter::new()
            .with_coerce_types(properties.coerce_types())
            .convert(&schema)
            .map_err(|error| config(format!("cannot map the columns to Parquet: {error}")))?;
        let file = SerializedFileWriter::new(sink, parquet_schema.root_schema_ptr(), properties)
            .map_err(parquet_error)?;
        let factory = ArrowRowGroupWriterFactory::try_new(&file, schema).map_err(parquet_error)?;
        let descriptors = file.schema_descr().columns().to_vec();
        if descriptors.len() != compiled.len() {
            return Err(config(format!(
                "the Parquet schema has {} leaf columns for {} columns",
                descriptors.len(),
                compiled.len()
            )));
        }
        let mut columns = Vec::with_capacity(compiled.len());
        for ((name, kind, field), descr) in compiled.into_iter().zip(descriptors) {
            if let Kind::Block(table) | Kind::Level(_, table) | Kind::Derived(_, table) = &kind {
                if descr.physical_type() != physical_type(table) {
                    return Err(config(format!(
                        "column `{name}`: the Parquet schema stores it as {:?}",
                        descr.physical_type()
                    )));
                }
            }
            columns.push(Column {
                name,
                kind,
                field,
                descr,
            });
        }
        // By default columns are encoded on up to 2 threads (the scenario table has ~15
        // columns of unequal cost; more threads gain little on the machines this runs on).
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |threads| threads.get().min(2))
        } else {
            threads
        }
        .min(columns.len());
        Ok(Self {
            file,
            factory,
            columns,
            compression,
            level,
            threads,
            rows: 0,
            row_groups: 0,
        })
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The zstd level of the pages.
    pub fn level(&self) -> i32 {
        self.level
    }

    /// Check that `chunk` has every column the file needs, with one value per row.
    fn buffers(&self, chunk: Chunk) -> Result<ChunkBuffers, ScenarioError> {
        let rows = chunk.len();
        let check = |name: &str, what: String, length: usize| {
            if length == rows {
                Ok(())
            } else {
                Err(ScenarioError::Data(format!(
                    "column `{name}`: the chunk has {length} {what} for {rows} rows"
                )))
            }
        };
        let level = |name: &str, dimension: usize| {
            check(
                name,
                format!("level ids of dimension {dimension}"),
                chunk.levels.get(dimension).map_or(0, Vec::len),
            )
        };
        for column in &self.columns {
            let name = column.name.as_str();
            match &column.kind {
                Kind::ScenarioId => {}
                Kind::Key => check(name, "keys".into(), chunk.key.len())?,
                Kind::Block(_) => check(name, "blocks".into(), chunk.block.len())?,
                Kind::Level(dimension, _) => level(name, *dimension)?,
                Kind::Derived(strides, _) => {
                    for &(dimension, _) in strides {
                        level(name, dimension)?;
                    }
                }
            }
        }
        Ok(ChunkBuffers {
            rows,
            scenario_id: chunk.scenario_id.into(),
            key: chunk.key.into(),
            block: chunk.block,
            levels: chunk.levels,
        })
    }

    /// Write `chunk` (from [`crate::Enumerator::next_chunk`]) as one row group; nothing for an
    /// empty chunk.
    pub fn write_chunk(&mut self, chunk: Chunk) -> Result<(), ScenarioError> {
        if chunk.is_empty() {
            return Ok(());
        }
        let chunk = self.buffers(chunk)?;
        let writers = self
            .factory
            .create_column_writers(self.row_groups)
            .map_err(parquet_error)?;
        if writers.len() != self.columns.len() {
            return Err(ScenarioError::Data(format!(
                "the Parquet schema has {} leaf columns for {} columns",
                writers.len(),
                self.columns.len()
            )));
        }
        let encoded = self.encode(writers, &chunk)?;
        let mut group = self.file.next_row_group().map_err(parquet_error)?;
        for column in encoded {
            match column {
                Encoded::Arrow(column) => column.append_to_row_group(&mut group),
                Encoded::Pages(bytes, close) => group.append_column(&bytes, close),
            }
            .map_err(parquet_error)?;
        }
        group.close().map_err(parquet_error)?;
        self.rows += chunk.rows as u64;
        self.row_groups += 1;
        Ok(())
    }

    /// Encode the columns of `chunk`, each thread taking the next column not yet taken.
    fn encode(
        &self,
        writers: Vec<ArrowColumnWriter>,
        chunk: &ChunkBuffers,
    ) -> Result<Vec<Encoded>, ScenarioError> {
        let columns = &self.columns;
        let (compression, level) = (self.compression, self.level);
        if self.threads <= 1 {
            let mut scratch = Scratch::new(level)?;
            return columns
                .iter()
                .zip(writers)
                .map(|(column, writer)| column.encode(writer, chunk, compression, &mut scratch))
                .collect();
        }
        let queue = Mutex::new(writers.into_iter().enumerate());
        let next = || -> Option<(usize, ArrowColumnWriter)> {
            queue.lock().ok().and_then(|mut queue| queue.next())
        };
        let done = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..self.threads)
                .map(|_| {
                    scope.spawn(|| -> Result<Vec<Done>, ScenarioError> {
                        let mut scratch = Scratch::new(level)?;
                        let mut done = Vec::new();
                        while let Some((index, writer)) = next() {
                            done.push((
                                index,
                                columns[index].encode(writer, chunk, compression, &mut scratch),
                            ));
                        }
                        Ok(done)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|handle| handle.join())
                .collect::<Vec<_>>()
        });
        let mut encoded: Vec<Option<Encoded>> = (0..columns.len()).map(|_| None).collect();
        for thread in done {
            let thread = thread.map_err(|_| {
                ScenarioError::Data("a Parquet encoding thread panicked".to_string())
            })??;
            for (index, column) in thread {
                encoded[index] = Some(column?);
            }
        }
        encoded
            .into_iter()
            .map(|column| {
                column.ok_or_else(|| {
                    ScenarioError::Data("a Parquet column was not encoded".to_string())
                })
            })
            .collect()
    }

    /// Write the footer and return the sink (flushed).
    pub fn finish(self) -> Result<W, ScenarioError> {
        let mut sink = self.file.into_inner().map_err(parquet_error)?;
        sink.flush().map_err(|error| {
            ScenarioError::Data(format!("cannot write the Parquet file: {error}"))
        })?;
        Ok(sink)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tree::{Block, Derived, Dimension, Enumerator};
    use ::parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use ::parquet::file::reader::{FileReader, SerializedFileReader};
    use ::parquet::file::statistics::Statistics;
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float64Type, Int64Type, UInt32Type as U32, UInt64Type};
    use arrow_array::Array;

    fn spec() -> TreeSpec {
        TreeSpec {
            dimensions: vec![
                Dimension {
                    name: "intersection".into(),
                    level_count: 5,
                    dynamic: true,
                },
                Dimension {
                    name: "season".into(),
                    level_count: 4,
                    dynamic: false,
                },
            ],
            blocks: vec![Block {
                name: "a".into(),
                levels: vec![vec![0, 1, 2, 3, 4], vec![0, 1, 2, 3]],
            }],
            rules: vec![],
            derived: vec![Derived {
                name: "value".into(),
                dimensions: vec![0, 1],
                values: (0..20)
                    .map(|v| if v == 7 { f64::NAN } else { f64::from(v) })
                    .collect(),
            }],
            seed: 1,
        }
    }

    fn columns() -> Vec<OutputColumn> {
        vec![
            OutputColumn {
                name: "scenario_id".into(),
                source: Source::ScenarioId,
            },
            OutputColumn {
                name: "key".into(),
                source: Source::Key,
            },
            OutputColumn {
                name: "block".into(),
                source: Source::Block(Dictionary::Utf8(vec!["a".into()])),
            },
            OutputColumn {
                name: "intersection".into(),
                source: Source::Level {
                    dimension: 0,
                    values: Dictionary::Int64(vec![10, 11, 12, 13, 14]),
                },
            },
            OutputColumn {
                name: "season".into(),
                source: Source::Level {
                    dimension: 1,
                    values: Dictionary::Utf8(
                        ["winter", "spring", "summer", "autumn"]
                            .map(String::from)
                            .to_vec(),
                    ),
                },
            },
            OutputColumn {
                name: "value".into(),
                source: Source::Derived(0),
            },
        ]
    }

    fn write(threads: usize, chunk_rows: usize) -> Result<(Vec<u8>, Vec<Chunk>), ScenarioError> {
        write_with(threads, chunk_rows, true)
    }

    /// Write the test tree; `derived`: whether the chunks carry their derived values.
    fn write_with(
        threads: usize,
        chunk_rows: usize,
        derived: bool,
    ) -> Result<(Vec<u8>, Vec<Chunk>), ScenarioError> {
        let spec = spec();
        let mut enumerator = Enumerator::new(spec.clone())?;
        let metadata = vec![("origin".to_string(), "test".to_string())];
        let mut writer = ParquetWriter::new(Vec::new(), &spec, columns(), metadata, 1, threads)?;
        let mut chunks = Vec::new();
        loop {
            let chunk = enumerator.next_chunk_with(chunk_rows, derived)?;
            if chunk.is_empty() {
                break;
            }
            chunks.push(chunk.clone());
            writer.write_chunk(chunk)?;
        }
        assert_eq!(writer.rows(), 20);
        Ok((writer.finish()?, chunks))
    }

    /// The file read back with the crate's Arrow reader holds the enumerated rows: level names
    /// and ids looked up in their dictionaries, NaN as null, one row group per chunk; the same
    /// bytes with 1 and 2 threads, and from chunks without their derived values.
    #[test]
    fn writer_round_trips_and_is_thread_independent() -> Result<(), Box<dyn std::error::Error>> {
        let (bytes, chunks) = write(1, 6)?;
        assert_eq!(write(2, 6)?.0, bytes);
        // The writer looks the derived values up itself: chunks without them, same file.
        let (without, bare) = write_with(1, 6, false)?;
        assert!(bare
            .iter()
            .all(|chunk| chunk.derived.iter().all(Vec::is_empty)));
        assert_eq!(without, bytes);
        let bytes = ::bytes::Bytes::from(bytes);
        let reader = SerializedFileReader::new(bytes.clone())?;
        let metadata = reader.metadata();
        assert_eq!(metadata.num_row_groups(), chunks.len());
        let kv = metadata
            .file_metadata()
            .key_value_metadata()
            .cloned()
            .unwrap_or_default();
        assert_eq!(kv, vec![KeyValue::new("origin".into(), "test".to_string())]);
        let group = metadata.row_group(0);
        assert!(group
            .column(0)
            .encodings()
            .any(|e| e == Encoding::DELTA_BINARY_PACKED));
        assert!(group
            .column(4)
            .encodings()
            .any(|e| e == Encoding::RLE_DICTIONARY));
        // Float statistics over the row group's values (the first chunk holds no NaN row).
        let first = &chunks[0].derived[0];
        let Some(Statistics::Double(stats)) = group.column(5).statistics() else {
            return Err("no float statistics".into());
        };
        let min = first.iter().copied().fold(f64::INFINITY, f64::min);
        let max = first.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!((stats.min_opt(), stats.max_opt()), (Some(&min), Some(&max)));
        assert_eq!(stats.null_count_opt(), Some(0));
        let batches = ParquetRecordBatchReaderBuilder::try_new(bytes)?
            .build()?
            .collect::<Result<Vec<_>, _>>()?;
        let seasons = ["winter", "spring", "summer", "autumn"];
        let all = |take: fn(&Chunk) -> &[u32]| -> Vec<u32> {
            chunks
                .iter()
                .flat_map(|chunk| take(chunk).to_vec())
                .collect()
        };
        let (intersections, season_levels) = (all(|c| &c.levels[0]), all(|c| &c.levels[1]));
        let values: Vec<f64> = chunks.iter().flat_map(|c| c.derived[0].clone()).collect();
        let mut row = 0;
        for batch in &batches {
            let ids = batch.column(0).as_primitive::<UInt64Type>();
            let keys = batch.column(1).as_primitive::<U32>();
            let block = batch.column(2).as_string::<i32>();
            let intersection = batch.column(3).as_primitive::<Int64Type>();
            let season = batch.column(4).as_string::<i32>();
            let value = batch.column(5).as_primitive::<Float64Type>();
            for slot in 0..batch.num_rows() {
                let chunk = &chunks[row / 6];
                assert_eq!(ids.value(slot), chunk.scenario_id[row % 6]);
                assert_eq!(keys.value(slot), chunk.key[row % 6]);
                assert_eq!(block.value(slot), "a");
                assert_eq!(intersection.value(slot), 10 + i64::from(intersections[row]));
                assert_eq!(season.value(slot), seasons[season_levels[row] as usize]);
                if values[row].is_nan() {
                    assert!(value.is_null(slot));
                } else {
                    assert_eq!(value.value(slot), values[row]);
                }
                row += 1;
            }
        }
        assert_eq!(
            batches.iter().map(|batch| batch.num_rows()).sum::<usize>(),
            20
        );
        Ok(())
    }

    /// A row group of more than [`crate::pages::PAGE_ROWS`] rows is split into pages; the
    /// crate's reader reads every value back, and the page index (column and offset index)
    /// holds each page's min/max and first row, as the crate's own writer would.
    #[test]
    fn long_row_groups_have_pages_and_a_page_index() -> Result<(), Box<dyn std::error::Error>> {
        use ::parquet::arrow::arrow_reader::ArrowReaderOptions;
        use ::parquet::file::metadata::PageIndexPolicy;
        use ::parquet::file::page_index::column_index::ColumnIndexMetaData;
        let count = 25_000u32;
        let spec = TreeSpec {
            dimensions: vec![
                Dimension {
                    name: "intersection".into(),
                    level_count: count,
                    dynamic: true,
                },
                Dimension {
                    name: "hour".into(),
                    level_count: 2,
                    dynamic: true,
                },
            ],
            blocks: vec![Block {
                name: "a".into(),
                levels: vec![(0..count).collect(), vec![0, 1]],
            }],
            rules: vec![],
            derived: vec![Derived {
                name: "inflow".into(),
                dimensions: vec![0, 1],
                values: (0..2 * count).map(|v| f64::from(v) * 0.5).collect(),
            }],
            seed: 3,
        };
        let columns = vec![
            OutputColumn {
                name: "intersection".into(),
                source: Source::Level {
                    dimension: 0,
                    values: Dictionary::Int64((0..i64::from(count)).map(|v| 1000 + v).collect()),
                },
            },
            OutputColumn {
                name: "hour".into(),
                source: Source::Level {
                    dimension: 1,
                    values: Dictionary::Utf8(vec!["peak".into(), "off_peak".into()]),
                },
            },
            OutputColumn {
                name: "inflow".into(),
                source: Source::Derived(0),
            },
        ];
        let mut enumerator = Enumerator::new(spec.clone())?;
        let mut writer = ParquetWriter::new(Vec::new(), &spec, columns, vec![], 1, 2)?;
        let chunk = enumerator.next_chunk(1_000_000)?;
        let rows = chunk.len();
        assert_eq!(rows, 50_000);
        writer.write_chunk(chunk.clone())?;
        let bytes = ::bytes::Bytes::from(writer.finish()?);
        let options = ArrowReaderOptions::new().with_page_index_policy(PageIndexPolicy::Required);
        let builder = ParquetRecordBatchReaderBuilder::try_new_with_options(bytes, options)?;
        let metadata = builder.metadata().clone();
        let index = metadata.page_index_for_row_group(0);
        for column in 0..3 {
            let pages = index.page_locations(column).ok_or("no offset index")?;
            assert_eq!(pages.len(), 3);
            let firsts: Vec<i64> = pages.iter().map(|page| page.first_row_index).collect();
            assert_eq!(firsts, vec![0, 20_000, 40_000]);
        }
        // Rows are intersection-major: page p holds intersections 10,000 p .. 10,000 (p + 1).
        let Some(ColumnIndexMetaData::INT64(index)) = index.column_index(0) else {
            return Err("the intersection column index is not INT64".into());
        };
        for page in 0..3 {
            let low = 1000 + 10_000 * page as i64;
            let high = (low + 9_999).min(1000 + i64::from(count) - 1);
            assert_eq!(index.min_value(page), Some(&low));
            assert_eq!(index.max_value(page), Some(&high));
        }
        let Some(Statistics::Double(stats)) = metadata.row_group(0).column(2).statistics() else {
            return Err("no float statistics".into());
        };
        assert_eq!(stats.min_opt(), Some(&-0.0));
        assert_eq!(stats.max_opt(), Some(&(f64::from(2 * count - 1) * 0.5)));
        let mut row = 0;
        for batch in builder.build()? {
            let batch = batch?;
            let intersection = batch.column(0).as_primitive::<Int64Type>();
            let hour = batch.column(1).as_string::<i32>();
            let inflow = batch.column(2).as_primitive::<Float64Type>();
            for slot in 0..batch.num_rows() {
                let (i, h) = (chunk.levels[0][row], chunk.levels[1][row]);
                assert_eq!(intersection.value(slot), 1000 + i64::from(i));
                assert_eq!(hour.value(slot), ["peak", "off_peak"][h as usize]);
                assert_eq!(inflow.value(slot), f64::from(2 * i + h) * 0.5);
                row += 1;
            }
        }
        assert_eq!(row, rows);
        Ok(())
    }

    #[test]
    fn bad_columns_and_chunks_are_rejected() -> Result<(), ScenarioError> {
        let spec = spec();
        let mut bad = columns();
        bad[3].source = Source::Level {
            dimension: 0,
            values: Dictionary::Int64(vec![1]),
        };
        assert!(matches!(
            ParquetWriter::new(Vec::new(), &spec, bad, vec![], 1, 1),
            Err(ScenarioError::Config(message)) if message.contains("dictionary values")
        ));
        let mut bad = columns();
        bad[5].source = Source::Derived(3);
        assert!(matches!(
            ParquetWriter::new(Vec::new(), &spec, bad, vec![], 1, 1),
            Err(ScenarioError::Config(message)) if message.contains("derived column")
        ));
        assert!(matches!(
            ParquetWriter::new(Vec::new(), &spec, columns(), vec![], 99, 1),
            Err(ScenarioError::Config(message)) if message.contains("zstd level")
        ));
        let mut writer = ParquetWriter::new(Vec::new(), &spec, columns(), vec![], 1, 1)?;
        let mut chunk = Enumerator::new(spec)?.next_chunk(4)?;
        chunk.levels[1].clear();
        assert!(matches!(
            writer.write_chunk(chunk),
            Err(ScenarioError::Data(message)) if message.contains("level ids of dimension 1")
        ));
        Ok(())
    }
}
