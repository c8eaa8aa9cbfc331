//! Dictionary column chunks of the scenario table, encoded from level ids and written through
//! the `parquet` crate.
//!
//! Every dictionary column of the scenario table is `table[key]`, with a per-row key that is a
//! level id, a block index or the index of a derived-table entry. Given the values, the crate's
//! Arrow column writers hash every row into their dictionary and take min/max over every row;
//! given the keys, neither is needed: the dictionary of a row group is the table entries it
//! uses (in order of first use, as the crate orders them), the data pages carry the remapped
//! keys, and the statistics are taken over the used entries only. This is the crate's
//! documented `append_column` path (columns "encoded to temporary in-memory buffers"): the
//! crate writes every page header (`SerializedPageWriter`), builds the column-chunk metadata,
//! the chunk statistics and the column and offset indices (its builders), and the footer.
//!
//! What is ours is the body of a page: the PLAIN values of the dictionary page, and in each
//! data page (format v1) the definition levels and the indices in the RLE / bit-packing hybrid
//! of Encodings.md, compressed with zstd as the crate's own codec does (`zstd::bulk`). The
//! crate keeps its hybrid encoder behind its unstable `experimental` feature, which also
//! pulls its variant crates; the encoder here is ~100 lines with a decoding test oracle and a
//! round trip through the crate's reader (`parquet.rs` tests).
//!
//! Pages hold at most [`PAGE_ROWS`] rows (the crate's default row limit), so the column index
//! has per-page min/max for pruning, as in the crate's own files.

use std::sync::Arc;

use ::parquet::basic::{Compression, Encoding, EncodingMask, PageType, Type as PhysicalType};
use ::parquet::column::page::{CompressedPage, Page, PageWriteSpec, PageWriter};
use ::parquet::column::writer::ColumnCloseResult;
use ::parquet::data_type::ByteArray;
use ::parquet::errors::ParquetError;
use ::parquet::file::metadata::{
    ColumnChunkMetaData, ColumnIndexBuilder, OffsetIndexBuilder, PageEncodingStats,
};
use ::parquet::file::statistics::{Statistics, ValueStatistics};
use ::parquet::file::writer::{SerializedPageWriter, TrackedWrite};
use ::parquet::schema::types::ColumnDescPtr;
use bytes::Bytes;

use crate::error::ScenarioError;
use crate::parquet::Dictionary;

/// Rows per data page (the `parquet` crate's default `data_page_row_count_limit`).
pub(crate) const PAGE_ROWS: usize = 20_000;

/// Marks in the remap table: an entry not seen yet, and an entry that is null (a NaN float).
const UNSEEN: u32 = u32::MAX;
const NULL: u32 = u32::MAX - 1;

fn varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

/// Append `values` bit-packed LSB first with `width` bits each (`width` ≤ 32).
fn pack(values: &[u32], width: u32, out: &mut Vec<u8>) {
    let mut accumulator: u64 = 0;
    let mut bits = 0u32;
    for &value in values {
        accumulator |= u64::from(value) << bits;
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

/// Bit-packed groups per bit-packed run at most (a one-byte run header, as most writers do).
const MAX_GROUPS: u64 = 63;

/// Streaming encoder of the RLE / bit-packing hybrid (Encodings.md), fed with runs: a run of
/// ≥ 8 equal values (once any pending bit-packed group is filled) becomes an RLE run, the rest
/// goes into bit-packed groups of 8; only the last group is padded.
pub(crate) struct Hybrid {
    width: u32,
    out: Vec<u8>,
    /// Bytes of the bit-packed run being built, and its number of groups.
    section: Vec<u8>,
    groups: u64,
    pending: [u32; 8],
    filled: usize,
}

impl Hybrid {
    pub(crate) fn new(width: u32) -> Self {
        Self {
            width,
            out: Vec::new(),
            section: Vec::new(),
            groups: 0,
            pending: [0; 8],
            filled: 0,
        }
    }

    fn pack_pending(&mut self) {
        let width = self.width;
        if width <= 16 {
            // 8 values of ≤ 16 bits fit one u128: exactly `width` bytes (a fixed 16-byte copy,
            // then cut, is cheaper than a variable-length one).
            let mut accumulator: u128 = 0;
            for (slot, &value) in self.pending.iter().enumerate() {
                accumulator |= u128::from(value) << (slot as u32 * width);
            }
            let length = self.section.len();
            self.section.extend_from_slice(&accumulator.to_le_bytes());
            self.section.truncate(length + width as usize);
        } else {
            pack(&self.pending, width, &mut self.section);
        }
        self.groups += 1;
        self.filled = 0;
        if self.groups == MAX_GROUPS {
            self.flush_section();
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

    /// Append `values` into bit-packed groups, without looking for runs (for rows whose runs
    /// are short).
    pub(crate) fn push_values(&mut self, mut values: &[u32]) {
        while self.filled > 0 {
            let Some((&value, rest)) = values.split_first() else {
                return;
            };
            self.pending[self.filled] = value;
            self.filled += 1;
            values = rest;
            if self.filled == 8 {
                self.pack_pending();
            }
        }
        let mut groups = values.chunks_exact(8);
        for group in &mut groups {
            self.pending.copy_from_slice(group);
            self.pack_pending();
        }
        let rest = groups.remainder();
        self.pending[..rest.len()].copy_from_slice(rest);
        self.filled = rest.len();
    }

    /// Append `length` copies of `value`.
    pub(crate) fn push_run(&mut self, value: u32, mut length: usize) {
        if self.filled > 0 || length < 8 {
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

    pub(crate) fn finish(mut self) -> Vec<u8> {
        if self.filled > 0 {
            self.pending[self.filled..].fill(0);
            self.pack_pending();
        }
        self.flush_section();
        self.out
    }
}

/// Maximal runs of equal values: `(value, length)`.
pub(crate) fn runs(values: &[u32]) -> impl Iterator<Item = (u32, usize)> + '_ {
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

/// Bits for dictionary indices below `entries` (at least 1).
fn index_width(entries: usize) -> u32 {
    let max = entries.saturating_sub(1) as u64;
    (64 - max.leading_zeros()).max(1)
}

fn parquet_error(error: ParquetError) -> ScenarioError {
    ScenarioError::Data(format!("cannot write the Parquet file: {error}"))
}

/// Buffers reused across the column chunks one thread encodes.
pub(crate) struct Scratch {
    remap: Vec<u32>,
    codes: Vec<u32>,
    stamp: Vec<u32>,
    compressor: zstd::bulk::Compressor<'static>,
}

impl Scratch {
    pub(crate) fn new(level: i32) -> Result<Self, ScenarioError> {
        let compressor = zstd::bulk::Compressor::new(level).map_err(|error| {
            ScenarioError::Config(format!("zstd level `{level}` is not usable: {error}"))
        })?;
        Ok(Self {
            remap: Vec::new(),
            codes: Vec::new(),
            stamp: Vec::new(),
            compressor,
        })
    }
}

impl Dictionary {
    fn is_null(&self, entry: usize) -> bool {
        matches!(self, Dictionary::Float64(values) if values[entry].is_nan())
    }

    /// PLAIN encoding of `entry` (a dictionary-page value).
    fn plain(&self, entry: usize, out: &mut Vec<u8>) {
        match self {
            Dictionary::Utf8(values) => {
                let value = values[entry].as_bytes();
                out.extend_from_slice(&(value.len() as u32).to_le_bytes());
                out.extend_from_slice(value);
            }
            Dictionary::Int64(values) => out.extend_from_slice(&values[entry].to_le_bytes()),
            Dictionary::Float64(values) => out.extend_from_slice(&values[entry].to_le_bytes()),
        }
    }

    /// The smallest and largest of `entries` (not empty; none null), in the column's sort order.
    fn min_max(&self, entries: impl Iterator<Item = u32> + Clone) -> (usize, usize) {
        let pick = |better: &dyn Fn(usize, usize) -> bool| {
            let mut entries = entries.clone().map(|entry| entry as usize);
            let first = entries.next().unwrap_or(0);
            entries.fold(
                first,
                |best, entry| if better(entry, best) { entry } else { best },
            )
        };
        match self {
            Dictionary::Utf8(values) => (
                pick(&|a, b| values[a].as_bytes() < values[b].as_bytes()),
                pick(&|a, b| values[a].as_bytes() > values[b].as_bytes()),
            ),
            Dictionary::Int64(values) => (
                pick(&|a, b| values[a] < values[b]),
                pick(&|a, b| values[a] > values[b]),
            ),
            Dictionary::Float64(values) => (
                pick(&|a, b| values[a].total_cmp(&values[b]).is_lt()),
                pick(&|a, b| values[a].total_cmp(&values[b]).is_gt()),
            ),
        }
    }

    /// Statistics bytes of `entry` (plain encoding without a length prefix). parquet.thrift: a
    /// zero float minimum is written as −0.0 and a zero maximum as +0.0.
    fn stat_bytes(&self, entry: usize, is_max: bool) -> Vec<u8> {
        match self {
            Dictionary::Utf8(values) => values[entry].as_bytes().to_vec(),
            Dictionary::Int64(values) => values[entry].to_le_bytes().to_vec(),
            Dictionary::Float64(values) => {
                float_bound(values[entry], is_max).to_le_bytes().to_vec()
            }
        }
    }

    /// Chunk statistics from the smallest and largest entries used (`None`: every row null).
    fn statistics(&self, range: Option<(usize, usize)>, nulls: u64, signed: bool) -> Statistics {
        let statistics = match self {
            Dictionary::Utf8(values) => {
                let bound = |entry: usize| ByteArray::from(values[entry].as_bytes().to_vec());
                Statistics::from(ValueStatistics::new(
                    range.map(|(min, _)| bound(min)),
                    range.map(|(_, max)| bound(max)),
                    None,
                    Some(nulls),
                    false,
                ))
            }
            Dictionary::Int64(values) => Statistics::from(ValueStatistics::new(
                range.map(|(min, _)| values[min]),
                range.map(|(_, max)| values[max]),
                None,
                Some(nulls),
                false,
            )),
            Dictionary::Float64(values) => Statistics::from(
                ValueStatistics::new(
                    range.map(|(min, _)| float_bound(values[min], false)),
                    range.map(|(_, max)| float_bound(values[max], true)),
                    None,
                    Some(nulls),
                    false,
                )
                .with_nan_count(Some(0)),
            ),
        };
        match statistics {
            Statistics::ByteArray(s) => {
                Statistics::ByteArray(s.with_backwards_compatible_min_max(signed))
            }
            Statistics::Int64(s) => Statistics::Int64(s.with_backwards_compatible_min_max(signed)),
            Statistics::Double(s) => {
                Statistics::Double(s.with_backwards_compatible_min_max(signed))
            }
            other => other,
        }
    }
}

fn float_bound(value: f64, is_max: bool) -> f64 {
    match (value == 0.0, is_max) {
        (true, false) => -0.0,
        (true, true) => 0.0,
        _ => value,
    }
}

/// Compress `body` into the page `page` makes of it and write it (header by the crate).
fn write_page(
    writer: &mut SerializedPageWriter<'_, Vec<u8>>,
    compressor: &mut zstd::bulk::Compressor<'static>,
    name: &str,
    body: &[u8],
    page: impl FnOnce(Bytes) -> Page,
) -> Result<PageWriteSpec, ScenarioError> {
    let buf = compressor
        .compress(body)
        .map(Bytes::from)
        .map_err(|error| ScenarioError::Data(format!("column `{name}`: zstd: {error}")))?;
    writer
        .write_page(CompressedPage::new(page(buf), body.len()))
        .map_err(parquet_error)
}

/// One column chunk of `keys.len()` rows, `table[key]` per row, as the bytes of its pages and
/// the close result that [`parquet::file::writer::SerializedRowGroupWriter::append_column`]
/// takes. An out-of-range key is an error naming `name`.
pub(crate) fn dictionary_chunk(
    name: &str,
    descr: &ColumnDescPtr,
    compression: Compression,
    table: &Dictionary,
    keys: &[u32],
    scratch: &mut Scratch,
) -> Result<(Bytes, ColumnCloseResult), ScenarioError> {
    let rows = keys.len();
    if let Some(&key) = keys.iter().max() {
        if key as usize >= table.len() {
            return Err(ScenarioError::Data(format!(
                "column `{name}`: level id {key} has no dictionary value (the dictionary has {})",
                table.len()
            )));
        }
    }
    // Remap the keys to dictionary indices in order of first use; null entries to NULL.
    let Scratch {
        remap,
        codes,
        stamp,
        compressor,
    } = scratch;
    remap.clear();
    remap.resize(table.len(), UNSEEN);
    codes.clear();
    codes.reserve(rows);
    let mut used: Vec<u32> = Vec::new();
    let mut null_entry = false;
    for &key in keys {
        let slot = &mut remap[key as usize];
        if *slot == UNSEEN {
            *slot = if table.is_null(key as usize) {
                null_entry = true;
                NULL
            } else {
                used.push(key);
                (used.len() - 1) as u32
            };
        }
        codes.push(*slot);
    }
    let nulls = if null_entry {
        codes.iter().filter(|&&code| code == NULL).count()
    } else {
        0
    };
    let mut sink = TrackedWrite::new(Vec::<u8>::new());
    let mut writer = SerializedPageWriter::new(&mut sink);
    let mut dictionary = Vec::new();
    for &entry in &used {
        table.plain(entry as usize, &mut dictionary);
    }
    let dictionary_spec = write_page(&mut writer, compressor, name, &dictionary, |buf| {
        Page::DictionaryPage {
            buf,
            num_values: used.len() as u32,
            encoding: Encoding::PLAIN,
            is_sorted: false,
        }
    })?;
    let (mut compressed, mut uncompressed) = (
        dictionary_spec.compressed_size as i64,
        dictionary_spec.uncompressed_size as i64,
    );

    let width = index_width(used.len());
    let is_float = matches!(table, Dictionary::Float64(_));
    let mut column_index = ColumnIndexBuilder::new(descr.physical_type());
    let mut offset_index = OffsetIndexBuilder::new();
    stamp.clear();
    stamp.resize(used.len(), u32::MAX);
    let mut data_offset = None;
    let mut pages = 0i32;
    let mut body = Vec::new();
    for (page, page_codes) in codes.chunks(PAGE_ROWS).enumerate() {
        // Definition levels: a 4-byte length, then the hybrid (bit width 1) of defined rows.
        let mut levels = Hybrid::new(1);
        let mut values = Hybrid::new(width);
        let mut distinct: Vec<u32> = Vec::new();
        let mut page_nulls = 0usize;
        // The distinct dictionary entries of the page (for its column-index min/max).
        let mut see = |code: u32| {
            if stamp[code as usize] != page as u32 {
                stamp[code as usize] = page as u32;
                distinct.push(code);
            }
        };
        let changes = page_codes
            .windows(2)
            .filter(|pair| pair[0] != pair[1])
            .count();
        if nulls == 0 && changes >= page_codes.len() / 4 {
            // Mostly short runs (fewer than 4 rows on average) and no nulls: bit-pack every row.
            levels.push_run(1, page_codes.len());
            values.push_values(page_codes);
            page_codes.iter().for_each(|&code| see(code));
        } else {
            for (code, length) in runs(page_codes) {
                if code == NULL {
                    levels.push_run(0, length);
                    page_nulls += length;
                    continue;
                }
                levels.push_run(1, length);
                values.push_run(code, length);
                see(code);
            }
        }
        let levels = levels.finish();
        body.clear();
        body.extend_from_slice(&(levels.len() as u32).to_le_bytes());
        body.extend_from_slice(&levels);
        body.push(width as u8);
        body.extend_from_slice(&values.finish());
        let spec = write_page(&mut writer, compressor, name, &body, |buf| Page::DataPage {
            buf,
            num_values: page_codes.len() as u32,
            encoding: Encoding::RLE_DICTIONARY,
            def_level_encoding: Encoding::RLE,
            rep_level_encoding: Encoding::RLE,
            statistics: None,
        })?;
        data_offset.get_or_insert(spec.offset as i64);
        compressed += spec.compressed_size as i64;
        uncompressed += spec.uncompressed_size as i64;
        pages += 1;
        offset_index.append_offset_and_size(spec.offset as i64, spec.compressed_size as i32);
        offset_index.append_row_count(page_codes.len() as i64);
        let nan_count = is_float.then_some(0);
        if distinct.is_empty() {
            column_index.append(true, Vec::new(), Vec::new(), page_nulls as i64, nan_count);
        } else {
            let (min, max) = table.min_max(distinct.iter().map(|&code| used[code as usize]));
            column_index.append(
                false,
                table.stat_bytes(min, false),
                table.stat_bytes(max, true),
                page_nulls as i64,
                nan_count,
            );
        }
    }
    writer.close().map_err(parquet_error)?;
    let buffer = Bytes::from(sink.into_inner().map_err(parquet_error)?);

    let range = (!used.is_empty()).then(|| table.min_max(used.iter().copied()));
    let signed = descr.sort_order().is_signed();
    let metadata = ColumnChunkMetaData::builder(Arc::clone(descr))
        .set_compression(compression)
        .set_encodings_mask(EncodingMask::new_from_encodings(
            [Encoding::PLAIN, Encoding::RLE, Encoding::RLE_DICTIONARY].iter(),
        ))
        .set_page_encoding_stats(vec![
            PageEncodingStats {
                page_type: PageType::DICTIONARY_PAGE,
                encoding: Encoding::PLAIN,
                count: 1,
            },
            PageEncodingStats {
                page_type: PageType::DATA_PAGE,
                encoding: Encoding::RLE_DICTIONARY,
                count: pages,
            },
        ])
        .set_total_compressed_size(compressed)
        .set_total_uncompressed_size(uncompressed)
        .set_num_values(rows as i64)
        .set_data_page_offset(data_offset.unwrap_or(buffer.len() as i64))
        .set_dictionary_page_offset(Some(0))
        .set_statistics(table.statistics(range, nulls as u64, signed))
        .build()
        .map_err(parquet_error)?;
    let close = ColumnCloseResult {
        bytes_written: buffer.len() as u64,
        rows_written: rows as u64,
        metadata,
        bloom_filter: None,
        column_index: Some(column_index.build().map_err(parquet_error)?),
        offset_index: Some(offset_index.build()),
    };
    Ok((buffer, close))
}

/// The physical type a dictionary column is stored as.
pub(crate) fn physical_type(table: &Dictionary) -> PhysicalType {
    match table {
        Dictionary::Utf8(_) => PhysicalType::BYTE_ARRAY,
        Dictionary::Int64(_) => PhysicalType::INT64,
        Dictionary::Float64(_) => PhysicalType::DOUBLE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decode the RLE / bit-packing hybrid (test oracle, written from Encodings.md).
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
                out.extend(std::iter::repeat_n(u32::from_le_bytes(value), run));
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

    fn read_varint(bytes: &mut &[u8]) -> u64 {
        let mut value = 0u64;
        let mut shift = 0;
        loop {
            let byte = bytes[0];
            *bytes = &bytes[1..];
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return value;
            }
            shift += 7;
        }
    }

    proptest::proptest! {
        #[test]
        fn rle_hybrid_round_trips(
            values in proptest::collection::vec(0u32..6, 0..1200),
            runs_of_17 in 0usize..4,
            wide in proptest::bool::ANY,
        ) {
            let (width, scale) = if wide { (20, 150_000) } else { (3, 1) };
            let mut values: Vec<u32> = values.into_iter().map(|value| value * scale).collect();
            for _ in 0..runs_of_17 {
                values.extend(std::iter::repeat_n(3 * scale, 17));
                values.push(scale);
            }
            let mut encoder = Hybrid::new(width);
            for (value, length) in runs(&values) {
                encoder.push_run(value, length);
            }
            let out = encoder.finish();
            proptest::prop_assert_eq!(decode_hybrid(&out, width, values.len()), values.clone());
            // Every row bit-packed (the short-run path), after a run and in two slices.
            let mut encoder = Hybrid::new(width);
            encoder.push_run(scale, 11);
            let (head, tail) = values.split_at(values.len() / 3);
            encoder.push_values(head);
            encoder.push_values(tail);
            let packed = encoder.finish();
            let mut expected = vec![scale; 11];
            expected.extend_from_slice(&values);
            proptest::prop_assert_eq!(decode_hybrid(&packed, width, expected.len()), expected);
        }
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
}
