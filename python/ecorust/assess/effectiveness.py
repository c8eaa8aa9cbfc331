"""Regional effectiveness E = 1 − mean(chosen) / mean(baseline) (DESIGN §4).

E is a ratio of means over the scenarios of a group (intersections × whatever factors are not in
the grouping), not a mean of per-scenario ratios: a busy, high-emission intersection weighs more
than a quiet one, as in the study.

The annual average combines peak and off-peak hours. Peak hours are 6–10 and 16–20 (8 h a day),
off-peak 10–16 and 20–01 (11 h). Emissions are per vehicle, so an hour's weight is its number of
hours times its traffic volume (8.4 % and 5.5 % of AADT per hour, DESIGN §4); seasons and weather
states count equally unless the table carries a ``weight`` column (for example the share of rainy
hours of a season), which then multiplies the hour weight.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import polars as pl

from ecorust import conventions
from ecorust.assess.constraints import require_columns
from ecorust.exceptions import ConfigError, DataError

__all__ = [
    "DEFAULT_HOUR_WEIGHTS",
    "EFFECTIVENESS_GROUPS",
    "annual_effectiveness",
    "annual_weights",
    "regional_effectiveness",
]

DEFAULT_HOUR_WEIGHTS: Mapping[str, float] = {
    hour: conventions.HOURS_PER_DAY[hour] * conventions.HOUR_SHARES[hour] for hour in conventions.HOURS
}
"""Weight of each demand hour in the annual average: hours per day × share of AADT per hour
(:mod:`ecorust.conventions`; hours spelt ``peak`` and ``off_peak``)."""

EFFECTIVENESS_GROUPS = ("city", "penetration", "season", "hour", "weather", "powertrain")
"""The grouping of the issue: city × adoption level × season × hour × weather × powertrain."""


def _effectiveness() -> pl.Expr:
    """1 − chosen / baseline; null where the baseline emits nothing (an all-electric fleet)."""
    return (
        pl.when(pl.col("baseline_co2_g_per_vehicle") > 0)
        .then(1 - pl.col("chosen_co2_g_per_vehicle") / pl.col("baseline_co2_g_per_vehicle"))
        .otherwise(None)
    )


def _effectiveness_columns(weight: pl.Expr | None = None) -> list[pl.Expr]:
    """The group's scenario count and its (weighted) mean CO2 per vehicle under baseline and chosen.

    Unweighted means are plain means: a literal weight would not broadcast inside ``group_by``
    (``pl.lit(1.0).sum()`` is 1 there, which once turned these means into sums).
    """
    def mean(column: str) -> pl.Expr:
        if weight is None:
            return pl.col(column).mean()
        return (pl.col(column) * weight).sum() / weight.filter(pl.col(column).is_not_null()).sum()

    return [
        pl.len().alias("scenarios"),
        mean("baseline_co2_g_per_vehicle").alias("baseline_co2_g_per_vehicle"),
        mean("chosen_co2_g_per_vehicle").alias("chosen_co2_g_per_vehicle"),
    ]


def regional_effectiveness(
    chosen: pl.DataFrame, by: Sequence[str] = EFFECTIVENESS_GROUPS
) -> pl.DataFrame:
    """E per group of scenarios.

    Parameters
    ----------
    chosen
        :attr:`Selection.chosen <ecorust.assess.selection.Selection.chosen>`: needs
        ``baseline_co2_g_per_vehicle``, ``chosen_co2_g_per_vehicle`` and the ``by`` columns;
        ``baseline_throughput_veh``/``chosen_throughput_veh`` give a throughput change too.
    by
        Grouping columns; columns of the default grouping that the table lacks are skipped.

    Returns
    -------
    polars.DataFrame
        ``by`` columns, ``scenarios``, the two mean CO2 values (g/veh), ``effectiveness``
        (fraction, 0.05 = 5 %; null when the baseline mean is 0), ``adopted_share`` (share of scenarios not on the baseline) and,
        when throughput is known, ``throughput_change`` (fraction).

    Raises
    ------
    DataError
        Missing CO2 columns.

    Notes
    -----
    A group whose baseline emits no CO2 (an all-electric fleet: 0 g tailpipe) has a null E.

    Examples
    --------
    >>> chosen = pl.DataFrame({
    ...     "penetration": [0.1, 0.1, 1.0, 1.0],
    ...     "baseline_co2_g_per_vehicle": [100.0, 300.0, 100.0, 300.0],
    ...     "chosen_co2_g_per_vehicle": [100.0, 260.0, 80.0, 240.0],
    ... })
    >>> regional_effectiveness(chosen, by=["penetration"])["effectiveness"].round(6).to_list()
    [0.1, 0.2]
    """
    require_columns(chosen, ["baseline_co2_g_per_vehicle", "chosen_co2_g_per_vehicle"], "selection table")
    by = [column for column in by if column in chosen.columns]
    extra = []
    if "benefit" in chosen.columns:
        extra.append((pl.col("benefit") > 0).mean().alias("adopted_share"))
    if {"baseline_throughput_veh", "chosen_throughput_veh"} <= set(chosen.columns):
        extra.append(
            (pl.col("chosen_throughput_veh").sum() / pl.col("baseline_throughput_veh").sum() - 1).alias(
                "throughput_change"
            )
        )
    grouped = chosen.group_by(by, maintain_order=True) if by else chosen.group_by(pl.lit(0).alias("_all"))
    table = grouped.agg(*_effectiveness_columns(), *extra)
    if not by:
        table = table.drop("_all")
    table = table.with_columns(effectiveness=_effectiveness())
    return table.sort(by) if by else table


def annual_effectiveness(
    chosen: pl.DataFrame,
    by: Sequence[str] = ("city", "penetration", "powertrain"),
    hour_weights: Mapping[str, float] = DEFAULT_HOUR_WEIGHTS,
) -> pl.DataFrame:
    """The annual average E, weighting the demand hours (and optional per-row ``weight``).

    Parameters
    ----------
    chosen
        As for :func:`regional_effectiveness`, with an ``hour`` column whose values are keys of
        ``hour_weights``.
    by
        Grouping columns (those the table lacks are skipped); ``hour`` must not be one of them.
    hour_weights
        Weight per hour value.

    Returns
    -------
    polars.DataFrame
        ``by``, ``scenarios``, weighted mean CO2 (g/veh) under baseline and chosen,
        ``effectiveness``.

    Raises
    ------
    ConfigError
        ``hour`` in ``by``, or a non-positive weight.
    DataError
        An hour value with no weight, or a missing column.

    Examples
    --------
    >>> chosen = pl.DataFrame({
    ...     "hour": ["peak", "off_peak"],
    ...     "baseline_co2_g_per_vehicle": [100.0, 100.0],
    ...     "chosen_co2_g_per_vehicle": [90.0, 70.0],
    ... })
    >>> round(annual_effectiveness(chosen, by=[], hour_weights={"peak": 3, "off_peak": 1})
    ...       ["effectiveness"][0], 6)
    0.15
    """
    if "hour" in by:
        raise ConfigError("the annual average runs over the hours: `hour` cannot be a grouping column")
    if any(weight <= 0 for weight in hour_weights.values()):
        raise ConfigError(f"hour weights must be positive, got {dict(hour_weights)}")
    require_columns(chosen, ["hour", "baseline_co2_g_per_vehicle", "chosen_co2_g_per_vehicle"], "selection table")
    unknown = set(chosen["hour"].unique().to_list()) - set(hour_weights)
    if unknown:
        raise DataError(
            f"hour value(s) {sorted(map(str, unknown))} have no weight; weights exist for {sorted(hour_weights)}"
        )
    weights = pl.DataFrame({"hour": list(hour_weights), "_hour_weight": [float(w) for w in hour_weights.values()]})
    frame = chosen.join(weights, on="hour", how="left")
    share = pl.col("weight") if "weight" in frame.columns else pl.lit(1.0)
    by = [column for column in by if column in chosen.columns]
    # An hour's weight is spread over its scenarios (equally, or by ``weight``), so an hour with
    # more scenarios does not weigh more.
    hour_group = [*by, "hour"]
    frame = frame.with_columns(_share=share).with_columns(
        _weight=pl.col("_hour_weight") * pl.col("_share") / pl.col("_share").sum().over(hour_group)
    )
    grouped = frame.group_by(by, maintain_order=True) if by else frame.group_by(pl.lit(0).alias("_all"))
    table = grouped.agg(*_effectiveness_columns(pl.col("_weight")))
    if not by:
        table = table.drop("_all")
    table = table.with_columns(effectiveness=_effectiveness())
    return table.sort(by) if by else table


def annual_weights(frame: pl.DataFrame, by: Sequence[str], hour_weights: Mapping[str, float]) -> pl.DataFrame:
    """``_weight`` (the annual average's weight of a scenario) and ``_year_share`` (its share of a
    year's vehicles at its intersection) for the scenarios of ``frame``."""
    weights = pl.DataFrame({"hour": list(hour_weights), "_hour_weight": [float(w) for w in hour_weights.values()]})
    present = frame["hour"].unique().to_list()
    total = sum(float(hour_weights[h]) for h in present if h in hour_weights)
    by = [c for c in by if c in frame.columns]
    return frame.join(weights, on="hour", how="left").with_columns(
        _weight=pl.col("_hour_weight") / pl.len().over([*by, "hour"]),
        # Vehicles of a year: AADT × 365 split over the hours by their weights, and within an hour
        # equally over its scenarios of one intersection (seasons).
        _year_share=pl.col("_hour_weight") / total / pl.len().over([*by, "intersection_id", "hour"]),
    )
