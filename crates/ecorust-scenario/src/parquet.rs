//! A Parquet writer specialised for scenario chunks.
//!
//! Every column of the scenario table is a function of a few level ids: the block, a factor
//! level (season, hour, intersection…) or a derived-value table indexed by levels (temperature
//! by season × weather, inflow by intersection × hour). The writer therefore never hashes row
//! values: each such column is written dictionary-encoded straight from its table index (the
//! dictionary page holds the table entries the row group uses, in order of first use; the data
//! page holds their indices, RLE/bit-packed). The dense `scenario_id` and the `simulation_key`
//! column use `DELTA_BINARY_PACKED`. One row group per chunk, one dictionary page and one data
//! page (format v1) per column chunk, pages compressed with zstd, statistics (min, max, null
//! count) per column chunk, and the type-defined column order.
//!
//! The output is plain Parquet (format version 1, readable by Polars, pyarrow and any reader
//! that supports `RLE_DICTIONARY` and `DELTA_BINARY_PACKED`). Columns are `OPTIONAL`; a NaN in a
//! `Float64` table is written as null. Arbitrary key-value metadata can be attached (e.g. the
//! Arrow schema of the frame, so that Polars restores its `Enum` dtypes).
//!
//! Format reference: <https://github.com/apache/parquet-format> (`parquet.thrift`,
//! `Encodings.md`); metadata is serialised with Thrift's compact protocol.

use std::io::Write;

use crate::error::{config, ScenarioError};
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
    fn len(&self) -> usize {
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
    /// A derived column of the spec (`DOUBLE`; NaN is null).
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

// Parquet enums (parquet.thrift).
const TYPE_INT32: i32 = 1;
const TYPE_INT64: i32 = 2;
const TYPE_DOUBLE: i32 = 5;
const TYPE_BYTE_ARRAY: i32 = 6;
const CONVERTED_UTF8: i32 = 0;
const CONVERTED_UINT_32: i32 = 13;
const CONVERTED_UINT_64: i32 = 14;
const REPETITION_OPTIONAL: i32 = 1;
const ENCODING_PLAIN: i32 = 0;
const ENCODING_RLE: i32 = 3;
const ENCODING_DELTA_BINARY_PACKED: i32 = 5;
const ENCODING_RLE_DICTIONARY: i32 = 8;
const CODEC_ZSTD: i32 = 6;
const PAGE_DATA: i32 = 0;
const PAGE_DICTIONARY: i32 = 2;

/// Thrift compact protocol, the subset Parquet metadata needs.
struct Thrift {
    out: Vec<u8>,
    last: i16,
    stack: Vec<i16>,
}

const T_TRUE: u8 = 1;
const T_FALSE: u8 = 2;
const T_BYTE: u8 = 3;
const T_I32: u8 = 5;
const T_I64: u8 = 6;
const T_BINARY: u8 = 8;
const T_LIST: u8 = 9;
const T_STRUCT: u8 = 12;

fn varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn zigzag(value: i64) -> u64 {
    ((value << 1) ^ (value >> 63)) as u64
}

impl Thrift {
    fn new() -> Self {
        Self {
            out: Vec::new(),
            last: 0,
            stack: Vec::new(),
        }
    }

    fn header(&mut self, id: i16, kind: u8) {
        let delta = id - self.last;
        if (1..=15).contains(&delta) {
            self.out.push(((delta as u8) << 4) | kind);
        } else {
            self.out.push(kind);
            varint(&mut self.out, zigzag(i64::from(id)));
        }
        self.last = id;
    }

    fn i32(&mut self, id: i16, value: i32) {
        self.header(id, T_I32);
        varint(&mut self.out, zigzag(i64::from(value)));
    }

    fn i64(&mut self, id: i16, value: i64) {
        self.header(id, T_I64);
        varint(&mut self.out, zigzag(value));
    }

    fn byte(&mut self, id: i16, value: i8) {
        self.header(id, T_BYTE);
        self.out.push(value as u8);
    }

    fn bool(&mut self, id: i16, value: bool) {
        self.header(id, if value { T_TRUE } else { T_FALSE });
    }

    fn binary(&mut self, id: i16, value: &[u8]) {
        self.header(id, T_BINARY);
        varint(&mut self.out, value.len() as u64);
        self.out.extend_from_slice(value);
    }

    fn begin_struct(&mut self, id: i16) {
        self.header(id, T_STRUCT);
        self.element_struct();
    }

    /// A struct that is a list element (no field header).
    fn element_struct(&mut self) {
        self.stack.push(self.last);
        self.last = 0;
    }

    fn end_struct(&mut self) {
        self.out.push(0);
        self.last = self.stack.pop().unwrap_or(0);
    }

    fn begin_list(&mut self, id: i16, element: u8, len: usize) {
        self.header(id, T_LIST);
        if len < 15 {
            self.out.push(((len as u8) << 4) | element);
        } else {
            self.out.push(0xF0 | element);
            varint(&mut self.out, len as u64);
        }
    }

    fn element_i32(&mut self, value: i32) {
        varint(&mut self.out, zigzag(i64::from(value)));
    }

    fn element_binary(&mut self, value: &[u8]) {
        varint(&mut self.out, value.len() as u64);
        self.out.extend_from_slice(value);
    }

    /// Finish a top-level struct and return its bytes.
    fn finish(mut self) -> Vec<u8> {
        self.out.push(0);
        self.out
    }
}

/// Append `values` bit-packed LSB first with `width` bits each (`width` ≤ 64).
fn pack(values: impl Iterator<Item = u64>, width: u32, out: &mut Vec<u8>) {
    if width == 0 {
        return;
    }
    let mut accumulator: u128 = 0;
    let mut bits = 0u32;
    for value in values {
        accumulator |= u128::from(value) << bits;
        bits += width;
        while bits >= 8 {
            out.push(accumulator as u8);
            accumulator >>= 8;
            bits -= 8;
        }
    }
    if bits > 0 {
        out.push(accumulator as u8);
    }
}

/// Streaming encoder of the RLE / bit-packing hybrid (Encodings.md), fed with runs: a run of
/// ≥ 8 equal values (once any pending bit-packed group is filled) becomes an RLE run, the rest
/// goes into bit-packed groups of 8; only the last group is padded.
/// Groups of 8 per bit-packed run at most (a one-byte run header, as most writers do).
const MAX_GROUPS: u64 = 63;

struct Hybrid {
    width: u32,
    out: Vec<u8>,
    /// Bytes of the bit-packed section being built, and its number of groups.
    section: Vec<u8>,
    groups: u64,
    pending: [u32; 8],
    filled: usize,
}

impl Hybrid {
    fn new(width: u32) -> Self {
        Self {
            width,
            out: Vec::new(),
            section: Vec::new(),
            groups: 0,
            pending: [0; 8],
            filled: 0,
        }
    }

    #[inline]
    fn pack_pending(&mut self) {
        let width = self.width;
        if width <= 16 {
            // 8 values of ≤ 16 bits fit one u128: exactly `width` bytes.
            let mut accumulator: u128 = 0;
            for (slot, &value) in self.pending.iter().enumerate() {
                accumulator |= u128::from(value) << (slot as u32 * width);
            }
            // A fixed 16-byte copy, then cut to `width` bytes (cheaper than a variable copy).
            let length = self.section.len();
            self.section.extend_from_slice(&accumulator.to_le_bytes());
            self.section.truncate(length + width as usize);
        } else {
            pack(
                self.pending.iter().map(|&value| u64::from(value)),
                width,
                &mut self.section,
            );
        }
        self.groups += 1;
        self.filled = 0;
        if self.groups == MAX_GROUPS {
            self.flush_section();
        }
    }

    /// Push values one by one into bit-packed groups (no run detection).
    #[inline]
    fn push_values(&mut self, values: impl Iterator<Item = u32>) {
        for value in values {
            self.pending[self.filled] = value;
            self.filled += 1;
            if self.filled == 8 {
                self.pack_pending();
            }
        }
    }

    fn flush_section(&mut self) {
        if self.groups > 0 {
            varint(&mut self.out, (self.groups << 1) | 1);
            self.out.extend_from_slice(&self.section);
            self.section.clear();
            self.groups = 0;
        }
    }

    #[inline]
    fn push_run(&mut self, value: u32, mut length: usize) {
        if length == 1 {
            self.pending[self.filled] = value;
            self.filled += 1;
            if self.filled == 8 {
                self.pack_pending();
            }
            return;
        }
        if self.filled > 0 {
            let take = (8 - self.filled).min(length);
            self.pending[self.filled..self.filled + take].fill(value);
            self.filled += take;
            length -= take;
            if self.filled == 8 {
                self.pack_pending();
            }
        }
        if length >= 8 {
            self.flush_section();
            varint(&mut self.out, (length as u64) << 1);
            let value_bytes = self.width.div_ceil(8) as usize;
            self.out
                .extend_from_slice(&value.to_le_bytes()[..value_bytes]);
        } else if length > 0 {
            self.pending[..length].fill(value);
            self.filled = length;
        }
    }

    fn finish(mut self) -> Vec<u8> {
        if self.filled > 0 {
            self.pending[self.filled..].fill(0);
            self.pack_pending();
        }
        self.flush_section();
        self.out
    }
}

/// The RLE / bit-packing hybrid of `values` with `width` bits per value.
#[cfg(test)]
fn rle_hybrid(values: &[u32], width: u32, out: &mut Vec<u8>) {
    let mut encoder = Hybrid::new(width);
    for (value, length) in runs(values) {
        encoder.push_run(value, length);
    }
    out.extend_from_slice(&encoder.finish());
}

/// Maximal runs of equal values: `(value, length)`.
fn runs(values: &[u32]) -> impl Iterator<Item = (u32, usize)> + '_ {
    let mut position = 0;
    std::iter::from_fn(move || {
        let first = *values.get(position)?;
        let length = values[position..]
            .iter()
            .position(|&value| value != first)
            .unwrap_or(values.len() - position);
        position += length;
        Some((first, length))
    })
}

/// Definition levels of a page (format v1): a 4-byte length, then the RLE hybrid (bit width 1)
/// of the runs of defined (1) and null (0) rows; `None`: every row is defined.
fn definition_levels(runs: Option<&[(u32, usize)]>, rows: usize, out: &mut Vec<u8>) {
    let mut encoder = Hybrid::new(1);
    match runs {
        Some(runs) => {
            for &(defined, length) in runs {
                encoder.push_run(defined, length);
            }
        }
        None if rows > 0 => encoder.push_run(1, rows),
        None => {}
    }
    let encoded = encoder.finish();
    out.extend_from_slice(&(encoded.len() as u32).to_le_bytes());
    out.extend_from_slice(&encoded);
}

/// `DELTA_BINARY_PACKED` (blocks of 128 values, 4 miniblocks of 32) of `count` values read
/// through `value`. `int32` selects 32-bit wrapping arithmetic, as a reader of an `INT32`
/// column uses.
fn delta_binary_packed(value: impl Fn(usize) -> i64, count: usize, int32: bool, out: &mut Vec<u8>) {
    const BLOCK: usize = 128;
    const MINIBLOCK: usize = 32;
    varint(out, BLOCK as u64);
    varint(out, (BLOCK / MINIBLOCK) as u64);
    varint(out, count as u64);
    let first = if count > 0 { value(0) } else { 0 };
    varint(out, zigzag(first));
    let delta = |previous: i64, next: i64| -> i64 {
        if int32 {
            i64::from((next as i32).wrapping_sub(previous as i32))
        } else {
            next.wrapping_sub(previous)
        }
    };
    let offset = |delta: i64, min: i64| -> u64 {
        if int32 {
            u64::from((delta as i32).wrapping_sub(min as i32) as u32)
        } else {
            delta.wrapping_sub(min) as u64
        }
    };
    let mut deltas = [0i64; BLOCK];
    let mut previous = first;
    let mut position = 1;
    while position < count {
        let length = (count - position).min(BLOCK);
        for (slot, delta_slot) in deltas[..length].iter_mut().enumerate() {
            let next = value(position + slot);
            *delta_slot = delta(previous, next);
            previous = next;
        }
        position += length;
        let block = &deltas[..length];
        let min = block.iter().copied().min().unwrap_or(0);
        varint(out, zigzag(min));
        let mut widths = [0u32; BLOCK / MINIBLOCK];
        for (width, miniblock) in widths.iter_mut().zip(block.chunks(MINIBLOCK)) {
            let max = miniblock
                .iter()
                .map(|&value| offset(value, min))
                .max()
                .unwrap_or(0);
            *width = 64 - max.leading_zeros();
        }
        out.extend(widths.iter().map(|&width| width as u8));
        for (&width, miniblock) in widths.iter().zip(block.chunks(MINIBLOCK)) {
            let padded = miniblock
                .iter()
                .map(|&value| offset(value, min))
                .chain(std::iter::repeat(0).take(MINIBLOCK - miniblock.len()));
            pack(padded, width, out);
        }
    }
}

/// Bits needed for dictionary indices below `entries` (at least 1).
fn index_width(entries: usize) -> u32 {
    let max = entries.saturating_sub(1) as u64;
    (64 - max.leading_zeros()).max(1)
}

/// Statistics of one column chunk, as Parquet's plain encoding of min and max.
struct Statistics {
    null_count: i64,
    min_max: Option<(Vec<u8>, Vec<u8>)>,
}

/// An encoded column chunk: its pages, ready to be written, and its metadata.
struct EncodedColumn {
    bytes: Vec<u8>,
    /// Offset of the data page within `bytes` (0 when there is no dictionary page).
    data_page: usize,
    has_dictionary: bool,
    uncompressed: usize,
    encodings: Vec<i32>,
    statistics: Statistics,
}

/// Metadata of a written column chunk.
struct ColumnMeta {
    start: u64,
    data_page: u64,
    dictionary_page: Option<u64>,
    compressed: u64,
    uncompressed: u64,
    encodings: Vec<i32>,
    statistics: Statistics,
}

struct RowGroupMeta {
    rows: u64,
    columns: Vec<ColumnMeta>,
}

struct CompiledDerived {
    dimensions: Vec<usize>,
    strides: Vec<usize>,
    /// Always [`Dictionary::Float64`].
    values: Dictionary,
}

/// Per-thread encoding state: a zstd context and scratch buffers.
struct ColumnEncoder {
    compressor: zstd::bulk::Compressor<'static>,
    indices: Vec<u32>,
    remap: Vec<u32>,
}

/// Writes scenario chunks to a Parquet file, one row group per chunk.
pub struct ParquetWriter<W: Write> {
    sink: W,
    offset: u64,
    columns: Vec<OutputColumn>,
    derived: Vec<CompiledDerived>,
    metadata: Vec<(String, String)>,
    level: i32,
    row_groups: Vec<RowGroupMeta>,
    encoders: Vec<ColumnEncoder>,
}

impl ColumnEncoder {
    fn compress(&mut self, body: &[u8]) -> Result<Vec<u8>, ScenarioError> {
        self.compressor
            .compress(body)
            .map_err(|error| ScenarioError::Data(format!("zstd compression failed: {error}")))
    }

    /// Append a page (header + compressed body) to `bytes`; returns the uncompressed size
    /// including the header.
    fn page(
        &mut self,
        bytes: &mut Vec<u8>,
        body: &[u8],
        header: impl FnOnce(&mut Thrift),
        kind: i32,
    ) -> Result<usize, ScenarioError> {
        let compressed = self.compress(body)?;
        let mut thrift = Thrift::new();
        thrift.i32(1, kind);
        thrift.i32(2, body.len() as i32);
        thrift.i32(3, compressed.len() as i32);
        header(&mut thrift);
        let header = thrift.finish();
        bytes.extend_from_slice(&header);
        bytes.extend_from_slice(&compressed);
        Ok(header.len() + body.len())
    }

    /// Append a data page (v1) of `rows` values in `encoding`, definition and repetition levels
    /// RLE; returns the uncompressed size including the header.
    fn data_page(
        &mut self,
        bytes: &mut Vec<u8>,
        body: &[u8],
        rows: usize,
        encoding: i32,
    ) -> Result<usize, ScenarioError> {
        self.page(
            bytes,
            body,
            |thrift| {
                thrift.begin_struct(5);
                thrift.i32(1, rows as i32);
                thrift.i32(2, encoding);
                thrift.i32(3, ENCODING_RLE);
                thrift.i32(4, ENCODING_RLE);
                thrift.end_struct();
            },
            PAGE_DATA,
        )
    }

    fn delta_column(
        &mut self,
        value: impl Fn(usize) -> i64,
        rows: usize,
        int32: bool,
        min_max: Option<(Vec<u8>, Vec<u8>)>,
    ) -> Result<EncodedColumn, ScenarioError> {
        let mut body = Vec::new();
        definition_levels(None, rows, &mut body);
        delta_binary_packed(value, rows, int32, &mut body);
        let mut bytes = Vec::new();
        let uncompressed = self.data_page(&mut bytes, &body, rows, ENCODING_DELTA_BINARY_PACKED)?;
        Ok(EncodedColumn {
            bytes,
            data_page: 0,
            has_dictionary: false,
            uncompressed,
            encodings: vec![ENCODING_RLE, ENCODING_DELTA_BINARY_PACKED],
            statistics: Statistics {
                null_count: 0,
                min_max,
            },
        })
    }

    /// A dictionary column from per-row `indices` into `table`.
    fn dictionary_column(
        &mut self,
        table: &Dictionary,
        indices: &[u32],
    ) -> Result<EncodedColumn, ScenarioError> {
        let rows = indices.len();
        let nulls: Option<&[f64]> = match table {
            Dictionary::Float64(values) if values.iter().any(|v| v.is_nan()) => Some(values),
            _ => None,
        };
        // Mostly short runs (fewer than 4 rows on average, no nulls): skip run detection and
        // bit-pack every row; the dictionary holds the used entries in table order.
        let changes: usize = indices
            .windows(2)
            .map(|pair| usize::from(pair[0] != pair[1]))
            .sum();
        let short_runs = nulls.is_none() && changes >= rows / 4;
        // Otherwise compact the table to the entries this row group uses, in order of first
        // use, and turn the rows into runs of (code, length) and of (defined, length).
        let mut remap = std::mem::take(&mut self.remap);
        remap.clear();
        remap.resize(table.len(), u32::MAX);
        let mut used: Vec<u32> = Vec::new();
        let mut code_runs: Vec<(u32, usize)> = Vec::new();
        let mut defined_runs: Vec<(u32, usize)> = Vec::new();
        let mut null_count = 0usize;
        if short_runs {
            for &index in indices {
                remap[index as usize] = 0;
            }
            for (entry, slot) in remap.iter_mut().enumerate() {
                if *slot == 0 {
                    *slot = used.len() as u32;
                    used.push(entry as u32);
                }
            }
        }
        for (index, length) in runs(indices).filter(|_| !short_runs) {
            if let Some(values) = nulls {
                let defined = u32::from(!values[index as usize].is_nan());
                match defined_runs.last_mut() {
                    Some((last, run)) if *last == defined => *run += length,
                    _ => defined_runs.push((defined, length)),
                }
                if defined == 0 {
                    null_count += length;
                    continue;
                }
            }
            let slot = &mut remap[index as usize];
            if *slot == u32::MAX {
                *slot = used.len() as u32;
                used.push(index);
            }
            code_runs.push((*slot, length));
        }
        let null_count = null_count as i64;

        // Dictionary page: the used entries, plain-encoded; statistics over them.
        let mut dictionary = Vec::new();
        let min_max = match table {
            Dictionary::Utf8(values) => {
                for &index in &used {
                    let value = values[index as usize].as_bytes();
                    dictionary.extend_from_slice(&(value.len() as u32).to_le_bytes());
                    dictionary.extend_from_slice(value);
                }
                let min = used.iter().map(|&i| values[i as usize].as_bytes()).min();
                let max = used.iter().map(|&i| values[i as usize].as_bytes()).max();
                min.zip(max).map(|(min, max)| (min.to_vec(), max.to_vec()))
            }
            Dictionary::Int64(values) => {
                for &index in &used {
                    dictionary.extend_from_slice(&values[index as usize].to_le_bytes());
                }
                let min = used.iter().map(|&i| values[i as usize]).min();
                let max = used.iter().map(|&i| values[i as usize]).max();
                min.zip(max)
                    .map(|(min, max)| (min.to_le_bytes().to_vec(), max.to_le_bytes().to_vec()))
            }
            Dictionary::Float64(values) => {
                for &index in &used {
                    dictionary.extend_from_slice(&values[index as usize].to_le_bytes());
                }
                let mut range: Option<(f64, f64)> = None;
                for &index in &used {
                    let value = values[index as usize];
                    range = Some(match range {
                        None => (value, value),
                        Some((min, max)) => (min.min(value), max.max(value)),
                    });
                }
                // parquet.thrift: a zero min is written as -0.0, a zero max as +0.0.
                range.map(|(min, max)| {
                    let min = if min == 0.0 { -0.0f64 } else { min };
                    let max = if max == 0.0 { 0.0f64 } else { max };
                    (min.to_le_bytes().to_vec(), max.to_le_bytes().to_vec())
                })
            }
        };
        let mut bytes = Vec::new();
        let entries = used.len();
        let mut uncompressed = self.page(
            &mut bytes,
            &dictionary,
            |thrift| {
                thrift.begin_struct(7);
                thrift.i32(1, entries as i32);
                thrift.i32(2, ENCODING_PLAIN);
                thrift.end_struct();
            },
            PAGE_DICTIONARY,
        )?;
        let data_page = bytes.len();

        let mut body = Vec::new();
        definition_levels(nulls.map(|_| defined_runs.as_slice()), rows, &mut body);
        let width = index_width(entries);
        body.push(width as u8);
        let mut encoder = Hybrid::new(width);
        if short_runs {
            encoder.push_values(indices.iter().map(|&index| remap[index as usize]));
        } else {
            for (code, length) in code_runs {
                encoder.push_run(code, length);
            }
        }
        body.extend_from_slice(&encoder.finish());
        self.remap = remap;
        uncompressed += self.data_page(&mut bytes, &body, rows, ENCODING_RLE_DICTIONARY)?;
        Ok(EncodedColumn {
            bytes,
            data_page,
            has_dictionary: true,
            uncompressed,
            encodings: vec![ENCODING_PLAIN, ENCODING_RLE, ENCODING_RLE_DICTIONARY],
            statistics: Statistics {
                null_count,
                min_max,
            },
        })
    }

    fn encode(
        &mut self,
        column: &OutputColumn,
        chunk: &Chunk,
        derived: &[CompiledDerived],
    ) -> Result<EncodedColumn, ScenarioError> {
        let rows = chunk.len();
        match &column.source {
            Source::ScenarioId => {
                let ids = &chunk.scenario_id;
                let min_max = ids
                    .iter()
                    .min()
                    .zip(ids.iter().max())
                    .map(|(min, max)| (min.to_le_bytes().to_vec(), max.to_le_bytes().to_vec()));
                self.delta_column(|row| ids[row] as i64, rows, false, min_max)
            }
            Source::Key => {
                let keys = &chunk.key;
                let min_max = keys
                    .iter()
                    .min()
                    .zip(keys.iter().max())
                    .map(|(min, max)| (min.to_le_bytes().to_vec(), max.to_le_bytes().to_vec()));
                self.delta_column(|row| i64::from(keys[row] as i32), rows, true, min_max)
            }
            Source::Block(table) => self.dictionary_column(table, &chunk.block),
            Source::Level { dimension, values } => {
                self.dictionary_column(values, &chunk.levels[*dimension])
            }
            Source::Derived(index) => {
                let derived = &derived[*index];
                if let ([dimension], [1]) =
                    (derived.dimensions.as_slice(), derived.strides.as_slice())
                {
                    return self.dictionary_column(&derived.values, &chunk.levels[*dimension]);
                }
                let mut indices = std::mem::take(&mut self.indices);
                indices.clear();
                indices.resize(rows, 0);
                for (&dimension, &stride) in derived.dimensions.iter().zip(&derived.strides) {
                    let stride = stride as u32;
                    for (slot, &level) in indices.iter_mut().zip(&chunk.levels[dimension]) {
                        *slot += level * stride;
                    }
                }
                let encoded = self.dictionary_column(&derived.values, &indices);
                self.indices = indices;
                encoded
            }
        }
    }
}

fn io_error(error: std::io::Error) -> ScenarioError {
    ScenarioError::Data(format!("cannot write the Parquet file: {error}"))
}

impl<W: Write> ParquetWriter<W> {
    /// Start a file for the chunks of `spec` with `columns`, `metadata` key-value pairs, zstd
    /// `level` (1–22, or ≤ 0 for zstd's fast levels) and `threads` encoding the columns of a
    /// row group (0: up to 2, as the machine allows).
    pub fn new(
        mut sink: W,
        spec: &TreeSpec,
        columns: Vec<OutputColumn>,
        metadata: Vec<(String, String)>,
        level: i32,
        threads: usize,
    ) -> Result<Self, ScenarioError> {
        if columns.is_empty() {
            return Err(config("a Parquet file needs at least one column"));
        }
        for column in &columns {
            let expected = match &column.source {
                Source::ScenarioId | Source::Key => None,
                Source::Block(values) => Some((values.len(), spec.blocks.len(), "blocks")),
                Source::Level { dimension, values } => {
                    let dimension = spec.dimensions.get(*dimension).ok_or_else(|| {
                        config(format!(
                            "column `{}` names dimension index `{dimension}`; the tree has {}",
                            column.name,
                            spec.dimensions.len()
                        ))
                    })?;
                    Some((values.len(), dimension.level_count as usize, "levels"))
                }
                Source::Derived(index) => {
                    if *index >= spec.derived.len() {
                        return Err(config(format!(
                            "column `{}` names derived column `{index}`; the tree has {}",
                            column.name,
                            spec.derived.len()
                        )));
                    }
                    None
                }
            };
            if let Some((given, needed, what)) = expected {
                if given != needed {
                    return Err(config(format!(
                        "column `{}` has {given} dictionary values; the tree has {needed} {what}",
                        column.name
                    )));
                }
            }
        }
        let derived = spec
            .derived
            .iter()
            .map(|derived| CompiledDerived {
                dimensions: derived.dimensions.clone(),
                strides: spec.derived_strides(derived),
                values: Dictionary::Float64(derived.values.clone()),
            })
            .collect();
        // By default columns are encoded on up to 2 threads (the scenario table has ~15
        // columns of unequal cost; more threads gain little and cost a zstd context each).
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |threads| threads.get().min(2))
        } else {
            threads
        }
        .min(columns.len());
        let mut encoders = Vec::with_capacity(threads);
        for _ in 0..threads {
            encoders.push(ColumnEncoder {
                compressor: zstd::bulk::Compressor::new(level).map_err(|error| {
                    config(format!("zstd level `{level}` is not usable: {error}"))
                })?,
                indices: Vec::new(),
                remap: Vec::new(),
            });
        }
        sink.write_all(b"PAR1").map_err(io_error)?;
        Ok(Self {
            sink,
            offset: 4,
            columns,
            derived,
            metadata,
            level,
            row_groups: Vec::new(),
            encoders,
        })
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.row_groups.iter().map(|group| group.rows).sum()
    }

    /// The zstd level of the pages.
    pub fn level(&self) -> i32 {
        self.level
    }

    /// Write `chunk` as one row group (nothing for an empty chunk).
    pub fn write_chunk(&mut self, chunk: &Chunk) -> Result<(), ScenarioError> {
        let rows = chunk.len();
        if rows == 0 {
            return Ok(());
        }
        if rows > i32::MAX as usize {
            return Err(config(format!(
                "a chunk of {rows} rows is too large for one Parquet page; use fewer rows per chunk"
            )));
        }
        let columns = &self.columns;
        let derived = &self.derived;
        let mut encoded: Vec<Option<Result<EncodedColumn, ScenarioError>>> =
            (0..columns.len()).map(|_| None).collect();
        if let [encoder] = self.encoders.as_mut_slice() {
            for (slot, column) in encoded.iter_mut().zip(columns) {
                *slot = Some(encoder.encode(column, chunk, derived));
            }
        } else {
            // Each thread takes the next column not yet taken.
            let next = std::sync::atomic::AtomicUsize::new(0);
            let results = std::thread::scope(|scope| {
                let handles: Vec<_> = self
                    .encoders
                    .iter_mut()
                    .map(|encoder| {
                        let next = &next;
                        scope.spawn(move || {
                            let mut done = Vec::new();
                            loop {
                                let index = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                                let Some(column) = columns.get(index) else {
                                    return done;
                                };
                                done.push((index, encoder.encode(column, chunk, derived)));
                            }
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .map(|handle| handle.join())
                    .collect::<Vec<_>>()
            });
            for result in results {
                let done = result.map_err(|_| {
                    ScenarioError::Data("a Parquet encoding thread panicked".to_string())
                })?;
                for (index, column) in done {
                    encoded[index] = Some(column);
                }
            }
        }
        let mut metas = Vec::with_capacity(encoded.len());
        for column in encoded {
            let column = column.ok_or_else(|| {
                ScenarioError::Data("a Parquet column was not encoded".to_string())
            })??;
            metas.push(self.append(column)?);
        }
        self.row_groups.push(RowGroupMeta {
            rows: rows as u64,
            columns: metas,
        });
        Ok(())
    }

    fn append(&mut self, encoded: EncodedColumn) -> Result<ColumnMeta, ScenarioError> {
        let start = self.offset;
        self.sink.write_all(&encoded.bytes).map_err(io_error)?;
        self.offset += encoded.bytes.len() as u64;
        Ok(ColumnMeta {
            start,
            data_page: start + encoded.data_page as u64,
            dictionary_page: encoded.has_dictionary.then_some(start),
            compressed: encoded.bytes.len() as u64,
            uncompressed: encoded.uncompressed as u64,
            encodings: encoded.encodings,
            statistics: encoded.statistics,
        })
    }

    fn schema_element(thrift: &mut Thrift, column: &OutputColumn) {
        thrift.element_struct();
        let (physical, converted, logical): (i32, Option<i32>, Option<(u8, bool)>) =
            match &column.source {
                Source::ScenarioId => (TYPE_INT64, Some(CONVERTED_UINT_64), Some((64, false))),
                Source::Key => (TYPE_INT32, Some(CONVERTED_UINT_32), Some((32, false))),
                Source::Block(values) | Source::Level { values, .. } => match values {
                    Dictionary::Utf8(_) => (TYPE_BYTE_ARRAY, Some(CONVERTED_UTF8), None),
                    Dictionary::Int64(_) => (TYPE_INT64, None, None),
                    Dictionary::Float64(_) => (TYPE_DOUBLE, None, None),
                },
                Source::Derived(_) => (TYPE_DOUBLE, None, None),
            };
        thrift.i32(1, physical);
        thrift.i32(3, REPETITION_OPTIONAL);
        thrift.binary(4, column.name.as_bytes());
        if let Some(converted) = converted {
            thrift.i32(6, converted);
        }
        if physical == TYPE_BYTE_ARRAY {
            thrift.begin_struct(10);
            thrift.begin_struct(1); // STRING
            thrift.end_struct();
            thrift.end_struct();
        } else if let Some((width, signed)) = logical {
            thrift.begin_struct(10);
            thrift.begin_struct(10); // INTEGER
            thrift.byte(1, width as i8);
            thrift.bool(2, signed);
            thrift.end_struct();
            thrift.end_struct();
        }
        thrift.end_struct();
    }

    fn physical_type(column: &OutputColumn) -> i32 {
        match &column.source {
            Source::ScenarioId => TYPE_INT64,
            Source::Key => TYPE_INT32,
            Source::Block(values) | Source::Level { values, .. } => match values {
                Dictionary::Utf8(_) => TYPE_BYTE_ARRAY,
                Dictionary::Int64(_) => TYPE_INT64,
                Dictionary::Float64(_) => TYPE_DOUBLE,
            },
            Source::Derived(_) => TYPE_DOUBLE,
        }
    }

    /// Write the footer and return the sink (flushed).
    pub fn finish(mut self) -> Result<W, ScenarioError> {
        let mut thrift = Thrift::new();
        thrift.i32(1, 1);
        thrift.begin_list(2, T_STRUCT, self.columns.len() + 1);
        thrift.element_struct();
        thrift.binary(4, b"schema");
        thrift.i32(5, self.columns.len() as i32);
        thrift.end_struct();
        for column in &self.columns {
            Self::schema_element(&mut thrift, column);
        }
        thrift.i64(3, self.rows() as i64);
        thrift.begin_list(4, T_STRUCT, self.row_groups.len());
        for (ordinal, group) in self.row_groups.iter().enumerate() {
            thrift.element_struct();
            thrift.begin_list(1, T_STRUCT, group.columns.len());
            for (column, meta) in self.columns.iter().zip(&group.columns) {
                thrift.element_struct();
                thrift.i64(2, meta.start as i64);
                thrift.begin_struct(3);
                thrift.i32(1, Self::physical_type(column));
                thrift.begin_list(2, T_I32, meta.encodings.len());
                for &encoding in &meta.encodings {
                    thrift.element_i32(encoding);
                }
                thrift.begin_list(3, T_BINARY, 1);
                thrift.element_binary(column.name.as_bytes());
                thrift.i32(4, CODEC_ZSTD);
                thrift.i64(5, group.rows as i64);
                thrift.i64(6, meta.uncompressed as i64);
                thrift.i64(7, meta.compressed as i64);
                thrift.i64(9, meta.data_page as i64);
                if let Some(offset) = meta.dictionary_page {
                    thrift.i64(11, offset as i64);
                }
                thrift.begin_struct(12);
                thrift.i64(3, meta.statistics.null_count);
                if let Some((min, max)) = &meta.statistics.min_max {
                    thrift.binary(5, max);
                    thrift.binary(6, min);
                }
                thrift.end_struct();
                thrift.end_struct();
                thrift.end_struct();
            }
            let uncompressed: u64 = group.columns.iter().map(|meta| meta.uncompressed).sum();
            let compressed: u64 = group.columns.iter().map(|meta| meta.compressed).sum();
            thrift.i64(2, uncompressed as i64);
            thrift.i64(3, group.rows as i64);
            if let Some(first) = group.columns.first() {
                thrift.i64(5, first.start as i64);
            }
            thrift.i64(6, compressed as i64);
            thrift.header(7, 4); // i16 ordinal
            varint(
                &mut thrift.out,
                zigzag(ordinal.min(i16::MAX as usize) as i64),
            );
            thrift.end_struct();
        }
        if !self.metadata.is_empty() {
            thrift.begin_list(5, T_STRUCT, self.metadata.len());
            for (key, value) in &self.metadata {
                thrift.element_struct();
                thrift.binary(1, key.as_bytes());
                thrift.binary(2, value.as_bytes());
                thrift.end_struct();
            }
        }
        thrift.binary(
            6,
            concat!("ecorust-scenario version ", env!("CARGO_PKG_VERSION")).as_bytes(),
        );
        thrift.begin_list(7, T_STRUCT, self.columns.len());
        for _ in &self.columns {
            thrift.element_struct();
            thrift.begin_struct(1); // TYPE_ORDER
            thrift.end_struct();
            thrift.end_struct();
        }
        let footer = thrift.finish();
        self.sink.write_all(&footer).map_err(io_error)?;
        self.sink
            .write_all(&(footer.len() as u32).to_le_bytes())
            .map_err(io_error)?;
        self.sink.write_all(b"PAR1").map_err(io_error)?;
        self.sink.flush().map_err(io_error)?;
        Ok(self.sink)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decode the RLE / bit-packing hybrid (test oracle).
    fn decode_hybrid(mut bytes: &[u8], width: u32, count: usize) -> Vec<u32> {
        let mut out = Vec::new();
        while out.len() < count {
            let header = read_varint(&mut bytes);
            if header & 1 == 0 {
                let run = (header >> 1) as usize;
                let value_bytes = width.div_ceil(8) as usize;
                let mut value = [0u8; 4];
                value[..value_bytes].copy_from_slice(&bytes[..value_bytes]);
                bytes = &bytes[value_bytes..];
                out.extend(std::iter::repeat(u32::from_le_bytes(value)).take(run));
            } else {
                let values = (header >> 1) as usize * 8;
                let mut bit = 0usize;
                for _ in 0..values {
                    let mut value = 0u32;
                    for k in 0..width as usize {
                        let position = bit + k;
                        if bytes[position / 8] >> (position % 8) & 1 == 1 {
                            value |= 1 << k;
                        }
                    }
                    bit += width as usize;
                    out.push(value);
                }
                bytes = &bytes[(values * width as usize).div_ceil(8)..];
            }
        }
        out.truncate(count);
        out
    }

    proptest::proptest! {
        #[test]
        fn rle_hybrid_round_trips(
            values in proptest::collection::vec(0u32..6, 0..1200),
            runs in 0usize..4,
            wide in proptest::bool::ANY,
        ) {
            // Width 3 takes the 8-values-in-a-u128 path, width 20 the general packer.
            let (width, scale) = if wide { (20, 150_000) } else { (3, 1) };
            let mut values: Vec<u32> = values.into_iter().map(|value| value * scale).collect();
            for _ in 0..runs {
                values.extend(std::iter::repeat(3 * scale).take(17));
                values.push(scale);
            }
            let mut out = Vec::new();
            rle_hybrid(&values, width, &mut out);
            proptest::prop_assert_eq!(decode_hybrid(&out, width, values.len()), values.clone());
            // All rows bit-packed (the short-run path), in runs of at most 63 groups.
            let mut encoder = Hybrid::new(width);
            encoder.push_values(values.iter().copied());
            let packed = encoder.finish();
            proptest::prop_assert_eq!(decode_hybrid(&packed, width, values.len()), values);
        }
    }

    fn read_varint(bytes: &mut &[u8]) -> u64 {
        let mut value = 0u64;
        let mut shift = 0;
        loop {
            let byte = bytes[0];
            *bytes = &bytes[1..];
            value |= u64::from(byte & 0x7F) << shift;
            if byte < 0x80 {
                return value;
            }
            shift += 7;
        }
    }

    /// Decode `DELTA_BINARY_PACKED` (test oracle, 64-bit arithmetic unless `int32`).
    fn decode_delta(mut bytes: &[u8], int32: bool) -> Vec<i64> {
        let unzigzag = |value: u64| ((value >> 1) as i64) ^ -((value & 1) as i64);
        let block = read_varint(&mut bytes) as usize;
        let miniblocks = read_varint(&mut bytes) as usize;
        let count = read_varint(&mut bytes) as usize;
        let mut current = unzigzag(read_varint(&mut bytes));
        let mut out = vec![current];
        while out.len() < count {
            let min = unzigzag(read_varint(&mut bytes));
            let widths: Vec<usize> = bytes[..miniblocks].iter().map(|&w| w as usize).collect();
            bytes = &bytes[miniblocks..];
            for width in widths {
                if out.len() >= count {
                    break;
                }
                let per = block / miniblocks;
                for slot in 0..per {
                    let mut offset = 0u64;
                    for bit in 0..width {
                        let position = slot * width + bit;
                        if bytes[position / 8] >> (position % 8) & 1 == 1 {
                            offset |= 1 << bit;
                        }
                    }
                    if out.len() < count {
                        current = if int32 {
                            i64::from(
                                (current as i32)
                                    .wrapping_add(min as i32)
                                    .wrapping_add(offset as i32),
                            )
                        } else {
                            current.wrapping_add(min).wrapping_add(offset as i64)
                        };
                        out.push(current);
                    }
                }
                bytes = &bytes[per * width / 8..];
            }
        }
        out
    }

    proptest::proptest! {
        #[test]
        fn delta_binary_packed_round_trips(
            values in proptest::collection::vec(proptest::num::i64::ANY, 1..400),
            small in proptest::collection::vec(-5i64..5, 1..400),
        ) {
            let mut out = Vec::new();
            delta_binary_packed(|row| values[row], values.len(), false, &mut out);
            proptest::prop_assert_eq!(decode_delta(&out, false), values.clone());
            let steps: Vec<i64> = small.iter().scan(0i64, |sum, &step| { *sum += step; Some(*sum) }).collect();
            let mut out = Vec::new();
            delta_binary_packed(|row| steps[row], steps.len(), false, &mut out);
            proptest::prop_assert_eq!(decode_delta(&out, false), steps);
            let wide: Vec<i64> = values.iter().map(|&value| i64::from(value as i32)).collect();
            let mut out = Vec::new();
            delta_binary_packed(|row| wide[row], wide.len(), true, &mut out);
            proptest::prop_assert_eq!(decode_delta(&out, true), wide);
        }
    }

    /// A small tree written with 1 and 2 threads: same bytes, framed by `PAR1`, footer length
    /// consistent, and bad column specs rejected.
    #[test]
    fn writer_frames_a_file_and_is_thread_independent() -> Result<(), ScenarioError> {
        use crate::tree::{Block, Derived, Dimension, Enumerator};
        let spec = TreeSpec {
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
        };
        let columns = vec![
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
                name: "value".into(),
                source: Source::Derived(0),
            },
        ];
        let mut files = Vec::new();
        for threads in [1, 2] {
            let mut enumerator = Enumerator::new(spec.clone())?;
            let mut writer =
                ParquetWriter::new(Vec::new(), &spec, columns.clone(), vec![], 1, threads)?;
            loop {
                let chunk = enumerator.next_chunk_levels(6)?;
                if chunk.is_empty() {
                    break;
                }
                writer.write_chunk(&chunk)?;
            }
            assert_eq!(writer.rows(), 20);
            let bytes = writer.finish()?;
            assert_eq!(&bytes[..4], b"PAR1");
            assert_eq!(&bytes[bytes.len() - 4..], b"PAR1");
            let footer = u32::from_le_bytes([
                bytes[bytes.len() - 8],
                bytes[bytes.len() - 7],
                bytes[bytes.len() - 6],
                bytes[bytes.len() - 5],
            ]) as usize;
            assert!(footer > 0 && footer + 12 < bytes.len());
            files.push(bytes);
        }
        assert_eq!(files[0], files[1]);
        let mut bad = columns.clone();
        bad[3].source = Source::Level {
            dimension: 0,
            values: Dictionary::Int64(vec![1]),
        };
        assert!(matches!(
            ParquetWriter::new(Vec::new(), &spec, bad, vec![], 1, 1),
            Err(ScenarioError::Config(message)) if message.contains("dictionary values")
        ));
        Ok(())
    }

    #[test]
    fn index_width_covers_the_dictionary() {
        assert_eq!(index_width(0), 1);
        assert_eq!(index_width(1), 1);
        assert_eq!(index_width(2), 1);
        assert_eq!(index_width(3), 2);
        assert_eq!(index_width(256), 8);
        assert_eq!(index_width(257), 9);
    }

    #[test]
    fn thrift_compact_field_headers() {
        let mut thrift = Thrift::new();
        thrift.i32(1, -1);
        thrift.i64(20, 300);
        let bytes = thrift.finish();
        // field 1 i32 (delta 1, type 5), zigzag(-1) = 1; field 20 by long form; stop.
        assert_eq!(bytes, vec![0x15, 0x01, 0x06, 0x28, 0xD8, 0x04, 0x00]);
    }
}
