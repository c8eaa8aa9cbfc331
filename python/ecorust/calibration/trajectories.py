"""Leader–follower trajectory tables for IDM calibration, and a CitySim converter.

Schema of the calibration input (CSV or Parquet, one row per vehicle and frame; NGSIM-like):

============  =======  ==============================================================
column        unit     meaning
============  =======  ==============================================================
frame         –        integer frame number (consecutive frames are one sampling step)
vehicle_id    –        integer vehicle id
leader_id     –        id of the vehicle ahead in the same lane; empty or −1: none
position_m    m        front-bumper position along the lane (increasing downstream)
speed_mps     m/s      speed
length_m      m        vehicle length (bounding box), used for gaps and the vehicle class
time_s        s        optional; else ``frame / frame_rate``
vehicle_class –        optional ``car`` or ``heavy`` (``truck``, ``bus`` are read as heavy)
============  =======  ==============================================================

The gap is ``position(leader) − position(follower) − length(leader)``, the approach rate
``speed(follower) − speed(leader)``, and the target is the follower's speed at the next sampled
frame. Without class labels a vehicle is *heavy* when its median length is at least
``heavy_length_m`` (7 m by default: passenger cars and vans are under 6 m, buses and trucks above
8 m in the FHWA classes).

CitySim (UCF SST, drone video at 30 fps) ships ``frameNum, carId, headXft, headYft, tailXft,
tailYft, speed`` (mph), ``laneId`` and more; :func:`convert_citysim` maps it to the schema above by
projecting the head position onto each lane's mean travel direction and taking as leader the next
vehicle ahead in the same lane and frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from ecorust.exceptions import ConfigError, DataError
from ecorust.tables import require_columns

__all__ = [
    "CITYSIM_COLUMNS",
    "PAIR_COLUMNS",
    "Observations",
    "build_observations",
    "convert_citysim",
]

#: Required columns of the calibration input.
PAIR_COLUMNS: tuple[str, ...] = ("frame", "vehicle_id", "leader_id", "position_m", "speed_mps", "length_m")
#: CitySim columns :func:`convert_citysim` reads.
CITYSIM_COLUMNS: tuple[str, ...] = ("frameNum", "carId", "headXft", "headYft", "tailXft", "tailYft", "speed", "laneId")

FOOT_M = 0.3048
MPH_MPS = 0.44704
CITYSIM_FRAME_RATE_HZ = 30.0


@dataclass(frozen=True)
class Observations:
    """Next-step speed observations of the drivers of one vehicle class.

    Attributes
    ----------
    vehicle_class
        ``car`` or ``heavy``.
    driver_ids
        Original vehicle id of each driver (index into this array = ``driver``).
    driver, gap_m, speed_mps, approach_rate_mps, next_speed_mps, step_s
        One entry per observation: driver index, gap (m), speed (m/s), speed minus leader speed
        (m/s), speed one step later (m/s), and that step (s).
    """

    vehicle_class: str
    driver_ids: np.ndarray
    driver: np.ndarray
    gap_m: np.ndarray
    speed_mps: np.ndarray
    approach_rate_mps: np.ndarray
    next_speed_mps: np.ndarray
    step_s: np.ndarray

    @property
    def drivers(self) -> int:
        """Number of drivers."""
        return len(self.driver_ids)

    def __len__(self) -> int:
        return len(self.driver)


def convert_citysim(frame: pl.DataFrame) -> pl.DataFrame:
    """CitySim trajectory table → calibration schema (:data:`PAIR_COLUMNS` plus ``time_s``).

    Parameters
    ----------
    frame
        A CitySim CSV as read by polars (columns :data:`CITYSIM_COLUMNS`, feet and mph).

    Returns
    -------
    polars.DataFrame
        Rows in the calibration schema, positions in metres along each lane's mean direction.

    Raises
    ------
    DataError
        When a CitySim column is missing.
    """
    require_columns(frame, CITYSIM_COLUMNS, "the CitySim table")
    data = frame.select(
        pl.col("frameNum").cast(pl.Int64).alias("frame"),
        pl.col("carId").cast(pl.Int64).alias("vehicle_id"),
        pl.col("laneId").cast(pl.Utf8).alias("lane"),
        (pl.col("headXft") * FOOT_M).alias("head_x"),
        (pl.col("headYft") * FOOT_M).alias("head_y"),
        ((pl.col("headXft") - pl.col("tailXft")) * FOOT_M).alias("dx"),
        ((pl.col("headYft") - pl.col("tailYft")) * FOOT_M).alias("dy"),
        (pl.col("speed") * MPH_MPS).alias("speed_mps"),
    ).with_columns((pl.col("dx") ** 2 + pl.col("dy") ** 2).sqrt().alias("length_m"))
    # Mean travel direction of each lane (unit vector of the summed head−tail vectors).
    directions = (
        data.filter(pl.col("length_m") > 0)
        .group_by("lane")
        .agg((pl.col("dx") / pl.col("length_m")).sum().alias("ux"), (pl.col("dy") / pl.col("length_m")).sum().alias("uy"))
        .with_columns(norm=(pl.col("ux") ** 2 + pl.col("uy") ** 2).sqrt())
        .select("lane", (pl.col("ux") / pl.col("norm")).alias("ux"), (pl.col("uy") / pl.col("norm")).alias("uy"))
    )
    data = (
        data.join(directions, on="lane", how="left")
        .with_columns((pl.col("head_x") * pl.col("ux") + pl.col("head_y") * pl.col("uy")).alias("position_m"))
        .sort("frame", "lane", "position_m")
        .with_columns(pl.col("vehicle_id").shift(-1).over("frame", "lane").alias("leader_id"))
    )
    return data.select(
        "frame",
        (pl.col("frame") / CITYSIM_FRAME_RATE_HZ).alias("time_s"),
        "vehicle_id",
        "leader_id",
        "position_m",
        "speed_mps",
        "length_m",
    ).sort("vehicle_id", "frame")


def build_observations(
    frame: pl.DataFrame,
    *,
    frame_rate_hz: float | None = None,
    step_frames: int = 1,
    heavy_length_m: float = 7.0,
    min_gap_m: float = 0.5,
    min_observations: int = 20,
) -> dict[str, Observations]:
    """Next-step speed observations per vehicle class from a leader–follower table.

    Parameters
    ----------
    frame
        Table in the calibration schema (module docstring).
    frame_rate_hz
        Frames per second, needed when there is no ``time_s`` column.
    step_frames
        Keep every ``step_frames``-th frame (e.g. 15 turns CitySim's 30 fps into 0.5 s steps).
    heavy_length_m
        Length (m) from which an unlabelled vehicle is heavy.
    min_gap_m
        Observations with a smaller gap (m) are dropped (overlapping boxes, lane changes).
    min_observations
        Drivers with fewer observations are dropped.

    Returns
    -------
    dict of str to Observations
        Keyed by vehicle class; classes without drivers are absent.

    Raises
    ------
    DataError
        When a column is missing or no observation remains.
    ConfigError
        When an option is out of range.
    """
    require_columns(frame, PAIR_COLUMNS, "the trajectory table")
    if step_frames < 1:
        raise ConfigError(f"step_frames must be ≥ 1, got `{step_frames}`")
    if "time_s" not in frame.columns:
        if not frame_rate_hz or frame_rate_hz <= 0:
            raise ConfigError("the trajectory table has no `time_s` column: give a positive frame rate (--frame-rate)")
        frame = frame.with_columns((pl.col("frame") / frame_rate_hz).alias("time_s"))
    numeric = {"frame": pl.Int64, "vehicle_id": pl.Int64, "position_m": pl.Float64, "speed_mps": pl.Float64,
               "length_m": pl.Float64, "time_s": pl.Float64}
    for column, dtype in numeric.items():
        cast = frame[column].cast(dtype, strict=False)
        bad = cast.is_null() & frame[column].is_not_null()
        if bad.any():
            row = int(bad.arg_true()[0])
            raise DataError(
                f"trajectory table, column `{column}`, data row {row + 1}: `{frame[column][row]}` is not a number "
                f"({int(bad.sum())} row(s) affected)"
            )
    repeated = frame.with_row_index("row").filter(pl.struct("frame", "vehicle_id").is_duplicated())
    if repeated.height:
        first = repeated.row(0, named=True)
        raise DataError(
            f"trajectory table, columns `frame`, `vehicle_id`: vehicle `{first['vehicle_id']}` appears more than once "
            f"in frame `{first['frame']}` (data row {first['row'] + 1}); one row per vehicle and frame"
        )
    data = frame.with_columns(
        *(pl.col(column).cast(dtype, strict=False) for column, dtype in numeric.items()),
        pl.col("leader_id").cast(pl.Int64, strict=False),
    ).filter(pl.col("frame") % step_frames == 0)
    if "vehicle_class" in data.columns:
        classes = data.group_by("vehicle_id").agg(pl.col("vehicle_class").first().cast(pl.Utf8).str.to_lowercase())
        unknown = classes.filter(~pl.col("vehicle_class").is_in(["car", "heavy", "truck", "bus"]))
        if unknown.height:
            raise DataError(
                f"column `vehicle_class` has value `{unknown['vehicle_class'][0]}` (vehicle {unknown['vehicle_id'][0]}); "
                "allowed: car, heavy, truck, bus"
            )
        classes = classes.with_columns(
            pl.when(pl.col("vehicle_class") == "car").then(pl.lit("car")).otherwise(pl.lit("heavy")).alias("vehicle_class")
        )
    else:
        classes = data.group_by("vehicle_id").agg(
            pl.when(pl.col("length_m").median() >= heavy_length_m).then(pl.lit("heavy")).otherwise(pl.lit("car")).alias("vehicle_class")
        )
    followers = data.sort("vehicle_id", "frame").with_columns(
        pl.col("speed_mps").shift(-1).over("vehicle_id").alias("next_speed_mps"),
        (pl.col("time_s").shift(-1).over("vehicle_id") - pl.col("time_s")).alias("step_s"),
        (pl.col("frame").shift(-1).over("vehicle_id") - pl.col("frame")).alias("frame_step"),
    )
    leaders = data.select(
        pl.col("frame"),
        pl.col("vehicle_id").alias("leader_id"),
        pl.col("position_m").alias("leader_position_m"),
        pl.col("speed_mps").alias("leader_speed_mps"),
        pl.col("length_m").alias("leader_length_m"),
    )
    pairs = (
        followers.filter(pl.col("leader_id").is_not_null() & (pl.col("leader_id") >= 0))
        .join(leaders, on=["frame", "leader_id"], how="inner")
        .with_columns(
            (pl.col("leader_position_m") - pl.col("position_m") - pl.col("leader_length_m")).alias("gap_m"),
            (pl.col("speed_mps") - pl.col("leader_speed_mps")).alias("approach_rate_mps"),
        )
        .filter(
            (pl.col("frame_step") == step_frames)
            & (pl.col("step_s") > 0)
            & (pl.col("gap_m") > min_gap_m)
            & pl.col("next_speed_mps").is_finite()
        )
        .drop("vehicle_class", strict=False)
        .join(classes, on="vehicle_id", how="left")
    )
    counts = pairs.group_by("vehicle_id").len()
    keep = counts.filter(pl.col("len") >= min_observations)["vehicle_id"]
    pairs = pairs.filter(pl.col("vehicle_id").is_in(keep.implode())).sort("vehicle_id", "frame")
    if pairs.height == 0:
        raise DataError(
            "no leader–follower observation left: need followers with a leader in the same frame, a gap "
            f"> {min_gap_m} m, consecutive frames and ≥ {min_observations} observations per driver"
        )
    result = {}
    for (vehicle_class,), group in pairs.group_by("vehicle_class", maintain_order=True):
        driver_ids, driver = np.unique(group["vehicle_id"].to_numpy(), return_inverse=True)
        result[vehicle_class] = Observations(
            vehicle_class=vehicle_class,
            driver_ids=driver_ids,
            driver=driver.astype(np.int32),
            gap_m=group["gap_m"].to_numpy(),
            speed_mps=group["speed_mps"].to_numpy(),
            approach_rate_mps=group["approach_rate_mps"].to_numpy(),
            next_speed_mps=group["next_speed_mps"].to_numpy(),
            step_s=group["step_s"].to_numpy(),
        )
    return dict(sorted(result.items()))
