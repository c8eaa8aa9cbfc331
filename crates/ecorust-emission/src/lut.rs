//! The lookup-table cache of `lut` mode.
//!
//! `lut` mode is defined as "round the inputs to the suite's bins, then evaluate exactly"
//! (DESIGN §3). Tables realise it without changing a bit: a table belongs to one (model, binned
//! non-axis features such as grade, binned condition) key and covers the speed × acceleration
//! grid; each cell holds the exact model output at the cell's rounded inputs, computed by the
//! same kernel the first time a trajectory needs it and kept for later calls. Cells are stored
//! speed-minor (consecutive speeds adjacent): a vehicle braking or launching at a steady
//! acceleration walks along memory, so table reads stay in cache. Each table is one contiguous
//! array over the whole grid, allocated zeroed so that the operating system maps only the
//! pages of the cells a trajectory set touches (a small part of the grid).

use crate::suite::KEY_SLOTS;
use std::collections::HashMap;

/// Table key: slot 0 the model index, then the bin indices of the non-axis sample features,
/// then those of the condition features; unused slots are 0.
pub(crate) type TableKey = [i64; KEY_SLOTS];

/// The grid covers speeds 0 to this (m/s); faster samples are evaluated directly.
pub(crate) const AXIS0_MAX: f64 = 50.0;
/// The grid covers accelerations within ± this (m/s²); others are evaluated directly.
pub(crate) const AXIS1_MAX: f64 = 10.0;
/// The cell number [`Grid::cells`] gives a row outside the grid.
pub(crate) const OFF_GRID: u32 = u32::MAX;
/// Above this many reserved table values (4 bytes of address space each; the cells computed
/// use far less memory) the cache is emptied before the next call. 2^29 values (2 GiB of
/// address space, about 5,200 tables of the 0.1 × 0.1 grid) hold what one assessment worker
/// scores for an intersection — the models of its fleet × grade bins × 13 climate conditions ×
/// 3 suites, about 4,000 tables. The earlier bound of 2^26 (650 tables) emptied the cache at
/// every call there, so each call recomputed its cells: 0.52 s per scored run instead of 0.07 s
/// (sample city, 2026-12-16). The resident memory is the touched pages only (≈ 250 MB then).
pub(crate) const MAX_CACHED_VALUES: usize = 1 << 29;

/// The cell grid for given axis bins: `rows` acceleration rows of `columns` speeds each, rows
/// padded to a power-of-two stride so that finding a cell's page is a shift, not a division.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Grid {
    columns: i64,
    half_rows: i64,
    rows: usize,
    stride_shift: u32,
}

impl Grid {
    pub(crate) fn new(bin0: f64, bin1: f64) -> Self {
        let columns = (AXIS0_MAX / bin0).round() as i64 + 1;
        let half_rows = (AXIS1_MAX / bin1).round() as i64;
        Self {
            columns,
            half_rows,
            rows: (2 * half_rows + 1) as usize,
            stride_shift: (columns as u64).next_power_of_two().trailing_zeros(),
        }
    }

    /// Cell number of bin indices `(index0, index1)` (speed, acceleration), or `None` outside
    /// the grid.
    #[inline]
    pub(crate) fn cell(&self, index0: i64, index1: i64) -> Option<u32> {
        if (0..self.columns).contains(&index0)
            && (-self.half_rows..=self.half_rows).contains(&index1)
        {
            Some((((index1 + self.half_rows) << self.stride_shift) + index0) as u32)
        } else {
            None
        }
    }

    /// Cell numbers of rows with speeds `speed` and accelerations `accel` (bins `bin0`,
    /// `bin1`) into `cells`; [`OFF_GRID`] for a row outside the grid.
    ///
    /// Equal to `cell(snap(speed, bin0).0, snap(accel, bin1).0)` row by row (tested), written
    /// without branches or integer conversions of unbounded values so that it vectorises:
    /// the rounding is the same half-to-even shift trick, valid for `|value / bin| < 2^51`
    /// (larger values are off the grid anyway).
    pub(crate) fn cells(
        &self,
        speed: &[f64],
        accel: &[f64],
        bin0: f64,
        bin1: f64,
        cells: &mut Vec<u32>,
    ) {
        cells.clear();
        cells.resize(speed.len().min(accel.len()), OFF_GRID);
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: `cells_avx2` needs exactly the AVX2 feature detected here.
                #[allow(unsafe_code)]
                unsafe {
                    self.cells_avx2(speed, accel, bin0, bin1, cells)
                };
                return;
            }
        }
        self.cells_portable(speed, accel, bin0, bin1, cells);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn cells_avx2(&self, speed: &[f64], accel: &[f64], bin0: f64, bin1: f64, cells: &mut [u32]) {
        self.cells_portable(speed, accel, bin0, bin1, cells);
    }

    #[inline(always)]
    fn cells_portable(
        &self,
        speed: &[f64],
        accel: &[f64],
        bin0: f64,
        bin1: f64,
        cells: &mut [u32],
    ) {
        // `value + SHIFT` rounds `value` half-to-even to an integer `r` (|value| < LIMIT), and
        // its bits are then SHIFT's bits plus `r` (one binade, unit spacing).
        const SHIFT: f64 = 6_755_399_441_055_744.0;
        const LIMIT: f64 = 2_251_799_813_685_248.0;
        let shift_bits = SHIFT.to_bits() as i64;
        let columns = self.columns as u64;
        let rows = self.rows as u64;
        let half = self.half_rows;
        let stride_shift = self.stride_shift;
        for ((&speed, &accel), cell) in speed.iter().zip(accel).zip(cells.iter_mut()) {
            let quotient0 = speed / bin0;
            let quotient1 = accel / bin1;
            let index0 = ((quotient0 + SHIFT).to_bits() as i64).wrapping_sub(shift_bits);
            let row = ((quotient1 + SHIFT).to_bits() as i64)
                .wrapping_sub(shift_bits)
                .wrapping_add(half);
            let inside = (quotient0.abs() < LIMIT)
                & (quotient1.abs() < LIMIT)
                & ((index0 as u64) < columns)
                & ((row as u64) < rows);
            let number = (row << stride_shift).wrapping_add(index0) as u32;
            *cell = if inside { number } else { OFF_GRID };
        }
    }

    /// Bin indices `(speed, acceleration)` of a cell.
    pub(crate) fn indices(&self, cell: u32) -> (i64, i64) {
        let cell = i64::from(cell);
        (
            cell & ((1 << self.stride_shift) - 1),
            (cell >> self.stride_shift) - self.half_rows,
        )
    }

    /// Number of cell numbers (rows × stride).
    fn cells_len(&self) -> usize {
        self.rows << self.stride_shift
    }
}

/// One table: every cell of the grid in one contiguous array (speed-minor rows of a
/// power-of-two stride), plus one trailing slot that is never written and serves
/// [`OFF_GRID`]. A cell holds its model output's bits XOR [`EMPTY`], so that a zero word — what
/// a fresh, lazily zeroed allocation holds — means "not computed yet": the operating system
/// maps the pages a trajectory set touches and no others, and a read needs no page lookup and
/// no branch.
#[derive(Debug)]
pub(crate) struct Table {
    cells: Box<[u32]>,
}

/// The NaN a stored word decodes to when its cell is not computed (model outputs are finite).
const EMPTY: u32 = 0x7fc0_0001;

/// Keep glibc's mmap threshold fixed at its default (128 KiB). glibc raises the threshold
/// after a large block is freed (up to 32 MiB), so once a cache was emptied, new tables came
/// from the heap, where `calloc` must write zeros over the whole table: every page resident
/// (measured: a worker at 5.4 GB for one Salt Lake City assessment). With the threshold fixed,
/// every table is a fresh anonymous mapping: untouched pages stay unmapped and `free` returns it.
fn fixed_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only changes an allocator tuning parameter; it is called once.
            #[allow(unsafe_code)]
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
            }
        });
    }
}

impl Table {
    fn new(grid: &Grid) -> Self {
        fixed_mmap_threshold();
        // `vec![0; n]` allocates zeroed memory (calloc of a fresh mapping, see
        // `fixed_mmap_threshold`): untouched pages stay unmapped.
        Self {
            cells: vec![0u32; grid.cells_len() + 1].into_boxed_slice(),
        }
    }

    /// The cached model output of `cell`, if computed.
    #[inline]
    pub(crate) fn get(&self, cell: u32) -> Option<f32> {
        let value = self.value(cell);
        (!value.is_nan()).then_some(value)
    }

    /// The cached model output of `cell`, NaN when not computed (or `cell` is [`OFF_GRID`]).
    #[inline(always)]
    fn value(&self, cell: u32) -> f32 {
        let last = self.cells.len() - 1;
        f32::from_bits(self.cells[(cell as usize).min(last)] ^ EMPTY)
    }

    /// `grams[i] = max(floor, rate of cells[i]) × dt_s` for the rows of one run; a row whose
    /// cell is not cached (or off the grid) gets NaN. Returns whether every cell was cached.
    ///
    /// The hot loop of warm `lut` scoring: branch-free (a clamped index, a XOR, a select), so
    /// that it vectorises (AVX-512 or AVX2 gathers), with the table reads of the rows a few
    /// steps ahead prefetched (the tables of a large trajectory set exceed the caches).
    pub(crate) fn gather(&self, cells: &[u32], floor: f32, dt_s: f64, grams: &mut [f64]) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: `gather_avx512` needs exactly the AVX-512F feature detected here.
                #[allow(unsafe_code)]
                return unsafe { self.gather_avx512(cells, floor, dt_s, grams) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: `gather_avx2` needs exactly the AVX2 feature detected here.
                #[allow(unsafe_code)]
                return unsafe { self.gather_avx2(cells, floor, dt_s, grams) };
            }
        }
        self.gather_portable(cells, floor, dt_s, grams, |_| ())
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn gather_avx512(&self, cells: &[u32], floor: f32, dt_s: f64, grams: &mut [f64]) -> bool {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        self.gather_portable(cells, floor, dt_s, grams, |address| {
            _mm_prefetch::<_MM_HINT_T0>(address.cast())
        })
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn gather_avx2(&self, cells: &[u32], floor: f32, dt_s: f64, grams: &mut [f64]) -> bool {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        self.gather_portable(cells, floor, dt_s, grams, |address| {
            _mm_prefetch::<_MM_HINT_T0>(address.cast())
        })
    }

    #[inline(always)]
    fn gather_portable(
        &self,
        cells: &[u32],
        floor: f32,
        dt_s: f64,
        grams: &mut [f64],
        prefetch: impl Fn(*const u32),
    ) -> bool {
        // Prefetch one cache line per block of BLOCK rows, AHEAD blocks ahead; the block
        // itself is a branch-free loop.
        const BLOCK: usize = 16;
        const AHEAD: usize = 2;
        let table = &self.cells;
        let last = table.len() - 1;
        let mut complete = true;
        let rows = cells.len().min(grams.len());
        let (cells, grams) = (&cells[..rows], &mut grams[..rows]);
        for (block, (cells_block, grams_block)) in cells
            .chunks(BLOCK)
            .zip(grams.chunks_mut(BLOCK))
            .enumerate()
        {
            if let Some(&ahead) = cells.get((block + AHEAD) * BLOCK) {
                prefetch(table.as_ptr().wrapping_add((ahead as usize).min(last)));
            }
            let mut all = true;
            for (&cell, grams) in cells_block.iter().zip(grams_block.iter_mut()) {
                let value = f32::from_bits(table[(cell as usize).min(last)] ^ EMPTY);
                all &= !value.is_nan();
                // NaN stays NaN through max (floor is the second operand) and the product.
                *grams = f64::from(if value.is_nan() { value } else { value.max(floor) }) * dt_s;
            }
            complete &= all;
        }
        complete
    }

    /// Store the model output of `cell`; returns whether the cell was new.
    fn set(&mut self, cell: u32, value: f32) -> bool {
        let last = self.cells.len() - 1;
        match self.cells.get_mut(cell as usize) {
            Some(slot) if (cell as usize) < last => {
                let new = *slot == 0;
                *slot = value.to_bits() ^ EMPTY;
                new
            }
            _ => false,
        }
    }
}

/// All tables of one suite.
#[derive(Debug, Default)]
pub(crate) struct LutCache {
    index: HashMap<TableKey, usize>,
    tables: Vec<Table>,
    values: usize,
    reserved: usize,
}

impl LutCache {
    /// The table of `key`, if any.
    #[inline]
    pub(crate) fn table(&self, key: &TableKey) -> Option<&Table> {
        self.index.get(key).map(|&slot| &self.tables[slot])
    }

    /// Store computed cells of `key`'s table, creating it when needed.
    pub(crate) fn store(&mut self, grid: &Grid, key: TableKey, cells: &[u32], values: &[f32]) {
        let slot = match self.index.get(&key) {
            Some(&slot) => slot,
            None => {
                self.tables.push(Table::new(grid));
                self.index.insert(key, self.tables.len() - 1);
                self.tables.len() - 1
            }
        };
        let table = &mut self.tables[slot];
        for (&cell, &value) in cells.iter().zip(values) {
            self.values += usize::from(table.set(cell, value));
        }
        self.reserved = self.tables.len() * grid.cells_len();
    }

    /// Number of table values reserved (every cell of every table: the bound of the cache;
    /// the memory actually used is the pages of the cells computed, see [`Self::computed`]).
    pub(crate) fn cached_values(&self) -> usize {
        self.reserved
    }

    /// Number of cells computed and stored.
    #[cfg(test)]
    pub(crate) fn computed(&self) -> usize {
        self.values
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_cells_round_trip() {
        let grid = Grid::new(0.1, 0.1);
        for (index0, index1) in [(0, -100), (0, 0), (37, 12), (500, 100)] {
            let cell = grid.cell(index0, index1);
            assert!(cell.is_some());
            assert_eq!(cell.map(|cell| grid.indices(cell)), Some((index0, index1)));
        }
        assert!(grid.cell(-1, 0).is_none());
        assert!(grid.cell(501, 0).is_none());
        assert!(grid.cell(0, 101).is_none());
    }

    #[test]
    fn vectorised_cells_equal_snapped_cells() {
        let grid = Grid::new(0.1, 0.1);
        let mut speeds = vec![
            0.0, 0.04, 0.05, 0.15, 0.25, 49.95, 50.0, 50.04, 50.05, 51.0, 1e300,
        ];
        let mut accels = vec![
            0.0, -0.05, 0.05, -9.95, -10.0, -10.04, -10.05, 10.05, 3.3, -1e300, 2.0,
        ];
        // A dense sweep over and past the grid edges, ties included.
        for step in 0..20_000 {
            speeds.push(f64::from(step) * 0.0027);
            accels.push(f64::from(step) * 0.00113 - 11.3);
        }
        let mut cells = Vec::new();
        grid.cells(&speeds, &accels, 0.1, 0.1, &mut cells);
        for ((&speed, &accel), &cell) in speeds.iter().zip(&accels).zip(&cells) {
            let expected = grid
                .cell(crate::snap(speed, 0.1).0, crate::snap(accel, 0.1).0)
                .unwrap_or(OFF_GRID);
            assert_eq!(cell, expected, "speed {speed} accel {accel}");
        }
    }

    #[test]
    fn cache_stores_and_counts_cells() {
        let grid = Grid::new(0.1, 0.1);
        let mut cache = LutCache::default();
        let key = [3, 0, 20, 50, 0, 0, 0, 0];
        let cells = [grid.cell(1, 2).unwrap_or(0), grid.cell(2, 2).unwrap_or(0)];
        cache.store(&grid, key, &cells, &[1.5, 2.5]);
        let table = cache.table(&key);
        assert_eq!(table.and_then(|table| table.get(cells[0])), Some(1.5));
        assert_eq!(table.and_then(|table| table.get(cells[1])), Some(2.5));
        assert_eq!(table.and_then(|table| table.get(cells[1] + 1)), None);
        assert_eq!(table.and_then(|table| table.get(OFF_GRID)), None);
        assert_eq!(cache.computed(), 2);
        assert_eq!(cache.cached_values(), 201 * 512);
        // A gather serves the cached cells and marks the others (and off-grid rows) NaN.
        let mut grams = [0.0f64; 4];
        let complete = table.is_some_and(|table| {
            table.gather(&[cells[0], cells[1], cells[1] + 1, OFF_GRID], 2.0, 0.5, &mut grams)
        });
        assert!(!complete);
        assert_eq!(&grams[..2], &[1.0, 1.25]);
        assert!(grams[2].is_nan() && grams[3].is_nan());
    }
}
