//! Errors of the control kernels (mapped to Python in `crates/ecorust-py/src/errors.rs`).

use thiserror::Error;

/// What can go wrong in `ecorust-control`.
///
/// The planner (`plan`) uses the three message variants; the observation and command kernel
/// uses the structured ones, whose messages name the offending parameter in backticks.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ControlError {
    /// Inputs of the wrong shape or value (a Python `DataError`).
    #[error("{0}")]
    Data(String),
    /// Bad settings (a Python `ConfigError`).
    #[error("{0}")]
    Config(String),
    /// A name or id that is not known (a Python `DataError` naming it).
    #[error("{0}")]
    Unknown(String),
    /// A per-row input whose length differs from the one it must match (a `DataError`);
    /// `reference` is written as given (a parameter in backticks, or words).
    #[error("`{parameter}` has {rows} rows, {reference} has {expected}")]
    Length {
        parameter: &'static str,
        rows: usize,
        reference: &'static str,
        expected: usize,
    },
    /// An array of the wrong shape (a `DataError`).
    #[error("`{parameter}` must have shape {expected:?}, got {got:?}")]
    Shape {
        parameter: &'static str,
        expected: Vec<usize>,
        got: Vec<usize>,
    },
    /// A setting outside its range (a `ConfigError`).
    #[error("`{parameter}` must be {allowed}, got `{value}`")]
    Setting {
        parameter: &'static str,
        allowed: &'static str,
        value: f64,
    },
    /// A signal link index outside the signal program (a `DataError`).
    #[error("signal link `{link}` is outside the program's {links} links (`link_table`)")]
    SignalLink { link: i64, links: usize },
    /// A categorical value outside its one-hot group (a `DataError`).
    #[error("`{parameter}` value `{value}` (observation column {column}) is outside 0–{max}")]
    OneHot {
        parameter: &'static str,
        value: i64,
        column: usize,
        max: usize,
    },
    /// No entry of the signal link table for a lane and destination (a `DataError`).
    #[error(
        "`link_table` has no entry for edge code `{edge_code}`, lane `{lane_index}`, destination `{destination}`"
    )]
    NoLink {
        edge_code: i64,
        lane_index: i64,
        destination: i64,
    },
    /// A vehicle id missing from the run's demand table (a `DataError`).
    #[error("vehicle `{vehicle}` is not in the demand table (`vehicle_rows`)")]
    UnknownVehicle { vehicle: String },
    /// A demand row outside the per-vehicle arrays (a `DataError`).
    #[error("demand row `{row}` of vehicle `{vehicle}` is outside the {rows} rows of `eco`")]
    DemandRow {
        vehicle: String,
        row: usize,
        rows: usize,
    },
    /// A kernel method called before the run was set (a `ConfigError`).
    #[error("`ObservationKernel.{method}` needs `set_run` first")]
    NoRun { method: &'static str },
}

/// `Ok` when `got == expected`, else [`ControlError::Shape`] naming the array.
pub fn check_shape(
    parameter: &'static str,
    got: &[usize],
    expected: &[usize],
) -> Result<(), ControlError> {
    if got == expected {
        Ok(())
    } else {
        Err(ControlError::Shape {
            parameter,
            expected: expected.to_vec(),
            got: got.to_vec(),
        })
    }
}

/// `Ok` when `rows == expected`, else [`ControlError::Length`] naming both inputs.
pub fn check_rows(
    parameter: &'static str,
    rows: usize,
    reference: &'static str,
    expected: usize,
) -> Result<(), ControlError> {
    if rows == expected {
        Ok(())
    } else {
        Err(ControlError::Length {
            parameter,
            rows,
            reference,
            expected,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_parameter() {
        let error = check_rows("turn", 3, "`eco`", 4);
        assert_eq!(
            error.map_err(|error| error.to_string()),
            Err("`turn` has 3 rows, `eco` has 4".to_string())
        );
        let error = ControlError::NoRun { method: "select" };
        assert_eq!(
            error.to_string(),
            "`ObservationKernel.select` needs `set_run` first"
        );
        let error = check_shape("time_left_s", &[4, 3], &[4, 2]);
        assert_eq!(
            error.map_err(|error| error.to_string()),
            Err("`time_left_s` must have shape [4, 2], got [4, 3]".to_string())
        );
        assert!(check_rows("speed_mps", 2, "`ids`", 2).is_ok());
    }
}
