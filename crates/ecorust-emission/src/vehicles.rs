//! Vehicle → model resolution: the model index of each trajectory row from its vehicle class,
//! fuel and model year, read straight from the columns' Arrow buffers (no per-row Python or
//! string hashing).
//!
//! Trajectory rows come grouped by vehicle, so a row whose class, fuel bytes and year equal the
//! previous row's reuses its result: the common row costs two integer compares and a 16-byte
//! compare. A fuel string is decoded only when it differs from the previous row's.

/// Model index of a zero-emission vehicle (0 g of tailpipe CO2).
pub const ZERO_EMISSION: i64 = -1;
/// Table entry of a (class, fuel, year) without a model.
pub const NO_MODEL: i64 = -2;

/// A string column in one of Arrow's layouts (one chunk, no nulls).
#[derive(Clone, Copy, Debug)]
pub enum Text<'a> {
    /// `string_view` / `utf8_view`: 16-byte views (length `u32` little-endian, then the bytes
    /// inline when at most 12, else a 4-byte prefix, buffer number and offset) and the data
    /// buffers the long views point into.
    Views {
        /// `16 × rows` bytes.
        views: &'a [u8],
        /// The variadic data buffers.
        buffers: &'a [&'a [u8]],
    },
    /// `string` / `large_string`: `rows + 1` offsets into `data`.
    Offsets {
        /// Start of row `i` at `offsets[i]`, end at `offsets[i + 1]`.
        offsets: &'a [i64],
        /// The concatenated bytes.
        data: &'a [u8],
    },
}

impl<'a> Text<'a> {
    /// Number of rows.
    pub fn len(&self) -> usize {
        match self {
            Self::Views { views, .. } => views.len() / 16,
            Self::Offsets { offsets, .. } => offsets.len().saturating_sub(1),
        }
    }

    /// Whether the column has no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows `range` (clamped to the column).
    pub fn slice(&self, range: std::ops::Range<usize>) -> Self {
        let end = range.end.min(self.len());
        let start = range.start.min(end);
        match *self {
            Self::Views { views, buffers } => Self::Views {
                views: &views[start * 16..end * 16],
                buffers,
            },
            Self::Offsets { offsets, data } => Self::Offsets {
                offsets: if offsets.is_empty() {
                    offsets
                } else {
                    &offsets[start..=end]
                },
                data,
            },
        }
    }

    /// The bytes of row `row`; `None` when the buffers are malformed.
    pub fn get(&self, row: usize) -> Option<&'a [u8]> {
        match *self {
            Self::Views { views, buffers } => {
                let view = views.get(row * 16..row * 16 + 16)?;
                let word = |at: usize| {
                    view.get(at..at + 4)
                        .and_then(|bytes| bytes.try_into().ok())
                        .map(u32::from_le_bytes)
                };
                let length = word(0)? as usize;
                if length <= 12 {
                    view.get(4..4 + length)
                } else {
                    let buffer = buffers.get(word(8)? as usize)?;
                    let offset = word(12)? as usize;
                    buffer.get(offset..offset.checked_add(length)?)
                }
            }
            Self::Offsets { offsets, data } => {
                let start = usize::try_from(*offsets.get(row)?).ok()?;
                let end = usize::try_from(*offsets.get(row + 1)?).ok()?;
                data.get(start..end)
            }
        }
    }
}

/// Why a row could not be resolved (the first offending row; a fuel problem anywhere is
/// reported before a missing model, as the Python path does).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unresolved {
    /// The fuel at this row is not one of the table's fuel names (or its bytes are malformed).
    Fuel(usize),
    /// No model for the class, fuel and year at this row.
    Vehicle(usize),
    /// The columns differ in length.
    Lengths,
}

/// The (vehicle class, fuel, model year) → model index table of a suite.
#[derive(Clone, Debug)]
pub struct ModelTable {
    classes: Vec<i64>,
    fuels: Vec<Vec<u8>>,
    zero_emission: Vec<bool>,
    first_year: i64,
    years: usize,
    /// `[class][fuel][year]` → model index or [`NO_MODEL`].
    table: Vec<i64>,
}

impl ModelTable {
    /// `classes` (distinct class ids), `fuels` (accepted fuel names, in code order; a fuel in
    /// `zero_emission` resolves to [`ZERO_EMISSION`] whatever its class and year), years
    /// `first_year..first_year + years`, and `table[(class × fuels + fuel) × years + year]`.
    pub fn new(
        classes: Vec<i64>,
        fuels: Vec<String>,
        zero_emission: Vec<bool>,
        first_year: i64,
        years: usize,
        table: Vec<i64>,
    ) -> Result<Self, crate::EmissionError> {
        if table.len() != classes.len() * fuels.len() * years || zero_emission.len() != fuels.len()
        {
            return Err(crate::EmissionError::Config(format!(
                "model table of `{}` entries for `{}` classes × `{}` fuels × `{years}` years",
                table.len(),
                classes.len(),
                fuels.len()
            )));
        }
        Ok(Self {
            classes,
            fuels: fuels.into_iter().map(String::into_bytes).collect(),
            zero_emission,
            first_year,
            years,
            table,
        })
    }

    /// The model of one (class, fuel code, year).
    fn lookup(&self, class: i64, fuel: usize, year: i64) -> i64 {
        if self.zero_emission[fuel] {
            return ZERO_EMISSION;
        }
        let Some(position) = self.classes.iter().position(|&known| known == class) else {
            return NO_MODEL;
        };
        let offset = year.wrapping_sub(self.first_year);
        if !(0..self.years as i64).contains(&offset) {
            return NO_MODEL;
        }
        self.table[(position * self.fuels.len() + fuel) * self.years + offset as usize]
    }

    /// Model index of every row into `output` (negative: zero-emission).
    pub fn resolve(
        &self,
        classes: &[i64],
        fuel: Text<'_>,
        years: &[i64],
        output: &mut [i64],
    ) -> Result<(), Unresolved> {
        let rows = output.len();
        if classes.len() != rows || years.len() != rows || fuel.len() != rows {
            return Err(Unresolved::Lengths);
        }
        let mut first_missing = None;
        let mut resolve_row = |row: usize| -> Result<i64, Unresolved> {
            let bytes = fuel.get(row).ok_or(Unresolved::Fuel(row))?;
            let code = self
                .fuels
                .iter()
                .position(|name| name == bytes)
                .ok_or(Unresolved::Fuel(row))?;
            let model = self.lookup(classes[row], code, years[row]);
            if model == NO_MODEL && first_missing.is_none() {
                first_missing = Some(row);
            }
            Ok(model)
        };
        match fuel {
            Text::Views { views, .. } => {
                // The previous row's (view, class, year) and model: equal views are equal
                // strings, so a repeat costs three compares.
                let mut last: Option<(u128, i64, i64, i64)> = None;
                for (row, ((view, (&class, &year)), slot)) in views
                    .chunks_exact(16)
                    .zip(classes.iter().zip(years))
                    .zip(output.iter_mut())
                    .enumerate()
                {
                    let view = view.try_into().map_or(0, u128::from_le_bytes);
                    *slot = match last {
                        Some((last_view, last_class, last_year, model))
                            if last_view == view && last_class == class && last_year == year =>
                        {
                            model
                        }
                        _ => {
                            let model = resolve_row(row)?;
                            last = Some((view, class, year, model));
                            model
                        }
                    };
                }
            }
            Text::Offsets { .. } => {
                let mut last: Option<(&[u8], i64, i64, i64)> = None;
                for (row, slot) in output.iter_mut().enumerate() {
                    let bytes = fuel.get(row).ok_or(Unresolved::Fuel(row))?;
                    let (class, year) = (classes[row], years[row]);
                    *slot = match last {
                        Some((last_bytes, last_class, last_year, model))
                            if last_bytes == bytes && last_class == class && last_year == year =>
                        {
                            model
                        }
                        _ => {
                            let model = resolve_row(row)?;
                            last = Some((bytes, class, year, model));
                            model
                        }
                    };
                }
            }
        }
        first_missing.map_or(Ok(()), |row| Err(Unresolved::Vehicle(row)))
    }
}

impl ModelTable {
    /// Model index of every row of columns given as Arrow chunks (each column's chunks in
    /// order, read in place), resolved in parallel blocks on the pool of `threads`. Returns
    /// the indices and the first problem: the first unknown fuel if any, else the first row
    /// without a model (as [`ModelTable::resolve`] reports within one column).
    pub fn resolve_chunks(
        &self,
        classes: &[&[i64]],
        fuel: &[Text<'_>],
        years: &[&[i64]],
        threads: Option<usize>,
    ) -> Result<(Vec<i64>, Option<Unresolved>), crate::EmissionError> {
        use crate::segments::{boundaries, cut};
        use rayon::prelude::*;
        const BLOCK: usize = 1 << 16;
        let lengths = |chunks: &[&[i64]]| chunks.iter().map(|chunk| chunk.len()).collect();
        let segments = boundaries(&[
            lengths(classes),
            fuel.iter().map(Text::len).collect(),
            lengths(years),
        ])
        .map_err(|totals| {
            crate::EmissionError::Data(format!(
                "columns `vehicle_class`, `fuel`, `model_year` have {}, {}, {} rows",
                totals[0], totals[1], totals[2]
            ))
        })?;
        let rows = segments.last().map_or(0, |last| last.end);
        let class_slices = cut(classes, &segments);
        let year_slices = cut(years, &segments);
        let mut output = crate::pool::zeroed::<i64>(rows);
        // Work items: (first row, classes, fuel, years, output), at most BLOCK rows each.
        let mut items = Vec::new();
        let mut rest = output.as_mut_slice();
        let mut fuel_chunk = 0;
        let mut fuel_start = 0;
        for ((segment, class_slice), year_slice) in
            segments.iter().zip(class_slices).zip(year_slices)
        {
            while fuel_chunk < fuel.len() && fuel_start + fuel[fuel_chunk].len() <= segment.start {
                fuel_start += fuel[fuel_chunk].len();
                fuel_chunk += 1;
            }
            let Some(text) = fuel.get(fuel_chunk) else {
                break;
            };
            for offset in (0..segment.len()).step_by(BLOCK) {
                let length = BLOCK.min(segment.len() - offset);
                let (piece, tail) = std::mem::take(&mut rest).split_at_mut(length);
                let local = segment.start - fuel_start + offset;
                items.push((
                    segment.start + offset,
                    &class_slice[offset..offset + length],
                    text.slice(local..local + length),
                    &year_slice[offset..offset + length],
                    piece,
                ));
                rest = tail;
            }
        }
        let work = |(start, classes, text, years, piece): Item<'_, '_>| {
            let outcome = self.resolve(classes, text, years, piece);
            match outcome {
                Ok(()) => None,
                Err(Unresolved::Fuel(row)) => Some(Unresolved::Fuel(start + row)),
                Err(Unresolved::Vehicle(row)) => Some(Unresolved::Vehicle(start + row)),
                Err(Unresolved::Lengths) => Some(Unresolved::Lengths),
            }
        };
        let problems: Vec<Unresolved> = if rows <= BLOCK {
            items.into_iter().filter_map(work).collect()
        } else {
            crate::pool::pool(threads)?.install(|| items.into_par_iter().filter_map(work).collect())
        };
        if problems.contains(&Unresolved::Lengths) {
            return Err(crate::EmissionError::Data(
                "a `fuel` chunk's buffers do not match its length".to_string(),
            ));
        }
        // Blocks are in row order: the first fuel problem, else the first missing model.
        let problem = problems
            .iter()
            .find(|problem| matches!(problem, Unresolved::Fuel(_)))
            .or(problems.first())
            .copied();
        Ok((output, problem))
    }
}

/// One block of [`ModelTable::resolve_chunks`]: first row, classes, fuel, years, output.
type Item<'a, 'o> = (usize, &'a [i64], Text<'a>, &'a [i64], &'o mut [i64]);

#[cfg(test)]
mod tests {
    use super::*;

    type TestResult = Result<(), Box<dyn std::error::Error>>;

    fn table() -> Result<ModelTable, crate::EmissionError> {
        // Classes 21, 31; fuels gas, diesel, electric; years 2018–2019.
        let mut entries = vec![NO_MODEL; 2 * 3 * 2];
        entries[0] = 0; // 21 gas 2018
        entries[1] = 1; // 21 gas 2019
        entries[(3 + 1) * 2 + 1] = 2; // 31 diesel 2019
        ModelTable::new(
            vec![21, 31],
            vec!["gas".into(), "diesel".into(), "electric".into()],
            vec![false, false, true],
            2018,
            2,
            entries,
        )
    }

    fn views(names: &[&str], long: &[u8]) -> Result<Vec<u8>, &'static str> {
        let mut bytes = Vec::new();
        for name in names {
            let mut view = [0u8; 16];
            view[..4].copy_from_slice(&(name.len() as u32).to_le_bytes());
            if name.len() <= 12 {
                view[4..4 + name.len()].copy_from_slice(name.as_bytes());
            } else {
                let offset = long
                    .windows(name.len())
                    .position(|window| window == name.as_bytes())
                    .ok_or("long string not in buffer")?;
                view[4..8].copy_from_slice(&name.as_bytes()[..4]);
                view[12..16].copy_from_slice(&(offset as u32).to_le_bytes());
            }
            bytes.extend_from_slice(&view);
        }
        Ok(bytes)
    }

    #[test]
    fn resolves_views_and_offsets_alike() -> TestResult {
        let table = table()?;
        let names = ["gas", "gas", "diesel", "electric", "electric", "gas"];
        let classes = [21, 21, 31, 99, 99, 21];
        let years = [2018, 2019, 2019, 1990, 1990, 2019];
        let expected = [0, 1, 2, ZERO_EMISSION, ZERO_EMISSION, 1];
        let view_bytes = views(&names, b"")?;
        let mut output = [0i64; 6];
        let text = Text::Views {
            views: &view_bytes,
            buffers: &[],
        };
        assert_eq!(table.resolve(&classes, text, &years, &mut output), Ok(()));
        assert_eq!(output, expected);
        let data: Vec<u8> = names.concat().into_bytes();
        let mut offsets = vec![0i64];
        for name in names {
            offsets.push(offsets[offsets.len() - 1] + name.len() as i64);
        }
        let mut output = [0i64; 6];
        let text = Text::Offsets {
            offsets: &offsets,
            data: &data,
        };
        assert_eq!(table.resolve(&classes, text, &years, &mut output), Ok(()));
        assert_eq!(output, expected);
        Ok(())
    }

    #[test]
    fn reports_the_first_bad_fuel_before_missing_models() -> TestResult {
        let table = table()?;
        let long = b"not-a-fuel-name-at-all";
        let names = ["gas", "gas", "not-a-fuel-name-at-all"];
        let view_bytes = views(&names, long)?;
        let buffers: [&[u8]; 1] = [long];
        let text = Text::Views {
            views: &view_bytes,
            buffers: &buffers,
        };
        let mut output = [0i64; 3];
        // Row 0 has no model (2017), row 2 an unknown fuel: the fuel is reported.
        let result = table.resolve(&[21, 21, 21], text, &[2017, 2019, 2019], &mut output);
        assert_eq!(result, Err(Unresolved::Fuel(2)));
        let text = Text::Views {
            views: &view_bytes[..32],
            buffers: &buffers,
        };
        let result = table.resolve(&[21, 31], text, &[2019, 2019], &mut output[..2]);
        assert_eq!(result, Err(Unresolved::Vehicle(1)));
        assert_eq!(
            table.resolve(&[21], text, &[2019, 2019], &mut output[..2]),
            Err(Unresolved::Lengths)
        );
        Ok(())
    }
}
