//! Factor catalogue, scenario-tree enumeration and training-environment grids.
//!
//! - [`tree`]: the generic scenario tree (dimensions, blocks, validity rules, derived values),
//!   streamed as columnar chunks together with the table of distinct simulation keys.
//! - [`parquet`]: streams scenario chunks to a Parquet file through the `parquet` crate;
//!   the level, block and derived columns are dictionary-encoded from their level ids
//!   (`pages`), `scenario_id` and `simulation_key` by the crate's Arrow column writers.
//! - [`grid`]: the per-partition training-environment grid and the 28 partitions
//!   (adoption level × lane/phase class) of the study (DESIGN §4).
//!
//! The factor catalogue itself is data (`data/factors.toml`); the Python layer maps factor
//! levels to level ids and hands this crate plain integer and float tables.

pub mod error;
pub mod grid;
mod pages;
pub mod parquet;
pub mod tree;

pub use self::parquet::{Dictionary, OutputColumn, ParquetWriter, Source};
pub use error::ScenarioError;
pub use grid::{
    adoption_index, lane_phase_class, partition_of, training_grid, Axis, LanePhaseClass,
    LANE_PHASE_CLASSES,
};
pub use tree::{
    Block, BlockPlan, Chunk, Clause, Derived, Dimension, Enumerator, KeyTable, Rule, TreeSpec,
};
