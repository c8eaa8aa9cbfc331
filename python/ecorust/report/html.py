"""The offline HTML report of an assessment folder (``ecorust report DIR``).

Reads ``DIR/summary.json`` and the analysis tables ``DIR/tables/*.parquet`` written by
:func:`ecorust.assess.pipeline.assess_impact`, draws the figures (:mod:`ecorust.report.plots`),
saves them as ``DIR/figures/*.png`` and writes ``DIR/report.html``: one self-contained file
(figures embedded as base64 PNG, inline CSS, no script, no network), readable offline.
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
import math
from pathlib import Path

import polars as pl

from ecorust.exceptions import DataError

__all__ = ["present_table", "render_table", "write_report"]

log = logging.getLogger(__name__)

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.82em; margin: 0.6em 0; }
th, td { border: 1px solid #ddd; padding: 3px 7px; text-align: right; }
th { background: #f3f3f3; } td.text { text-align: left; }
.scroll { overflow-x: auto; max-width: 100%; }
img { max-width: 100%; } .note { color: #555; font-size: 0.9em; }
.headline { font-size: 1.05em; background: #f6faf6; border: 1px solid #cde3cd; padding: 0.6em 1em; }
.caveats { background: #fff8e6; border: 1px solid #f0d9a0; padding: 0.4em 1em; font-size: 0.92em; }
"""

# Sections of the report: (table name, title, explanation).
_SECTIONS = [
    ("adoption_curve", "Emission reduction and throughput vs adoption",
     "Regional effectiveness E = 1 − mean CO2 per vehicle under the chosen controllers / under the "
     "baseline (human drivers), with its 95 % interval (bootstrap over intersections and seeds, paired "
     "by common random numbers), and the CO2 saved per year at the modelled intersections "
     "(saving per vehicle × AADT × 365). The annual average weights the peak and off-peak hours by "
     "hours × traffic volume."),
    ("suite_effectiveness", "The same answer under each emission model",
     "E re-scored from the same trajectories under every emission suite; the controllers are the ones "
     "chosen under the default suite (the selection is made under the default)."),
    ("ceiling", "The signal-free ceiling: what the signals cost",
     "Human drivers with each signal group held green in turn (same seeds, so the same demand and "
     "vehicles): the CO2 per vehicle the signals cost, per emission suite, with its 95 % interval "
     "(same bootstrap and annual hour weights as E). Eco-driving removes part of the stops and "
     "slow-downs the signals cause, so E is expected below the ceiling (only a controller that also drove "
     "more smoothly than humans on an open road could pass it); the share captured is E at the highest "
     "adoption level / the ceiling. Run with --ceiling (on in the full and study-faithful profiles)."),
    ("suite_check", "What each emission model says at the anchor points",
     "Rates of a 2015 gasoline passenger car at 20 °C (``ecorust emissions check``) and the number of "
     "physically implausible rates flagged over all of the suite's models."),
    ("low_adoption_share", "Benefit reached at low adoption",
     "Share of the 100 %-adoption benefit already reached at 10 % adoption."),
    ("peak_offpeak", "Peak vs off-peak", "E by demand hour, with 95 % intervals."),
    ("season_weather", "By season and weather", "E by season and weather state."),
    ("annual_effectiveness", "Annual average by powertrain", "E per adoption level and powertrain variant."),
    ("correlations", "What drives the benefit",
     "Pearson correlation between per-scenario benefit and each factor, per adoption level, with "
     "two-tailed p-values (α = 0.05). With few intersections these correlations are weak evidence."),
    ("pareto", "Pareto curve", "Cumulative share of the CO2 saved against the share of intersections, best first."),
    ("top_share", "Top 20 % of intersections", "Share of the total CO2 saved that the top 20 % deliver."),
    ("venn", "Overlap of the top-20 % sets", "Intersections in exactly the top-20 % sets of these adoption levels."),
    ("spatial", "Spatial map",
     "Benefit per intersection at its location (all intersections; grey: no benefit). The same results "
     "are in intersections.geojson for QGIS or kepler.gl."),
    ("safety", "Safety",
     "Surrogate safety measures under the chosen controllers relative to the baseline (0 = as human "
     "driving). Safer is a higher time to collision and post-encroachment time, and a lower speed, "
     "speed difference at conflicts and deceleration rate. Recorded on a sample of the runs."),
    ("policy_choices", "Policy choice",
     "How often each controller was chosen. A scenario falls back to human driving (benefit 0) when "
     "no candidate meets all three network constraints, when the best feasible candidate does not "
     "emit less than human driving, or when no candidate was simulated there (no trained policy for "
     "its class)."),
    ("constraint_rejections", "Why candidates were rejected",
     "Per adoption level and candidate: of the (scenario, candidate) pairs, how many each network "
     "constraint rejected — throughput lower than human driving, waiting time at the preceding "
     "intersection longer, or the queue at the following intersection above τ at raised inflow."),
    ("inflow_margin", "Following-intersection constraint: inflow margin r",
     "Share of intersections whose downstream queue/lane-length ratio stays ≤ τ at each inflow increase."),
    ("effectiveness", "Effectiveness by city × adoption × season × hour × weather × powertrain",
     "The full breakdown."),
    ("failures", "Failed simulations", "Simulations that failed; they are reported, not fatal."),
]
_MAX_ROWS = {"effectiveness": 60, "pareto": 40, "spatial": 48, "failures": 30, "suite_check": 40}

# Column presentation: raw name → (human label, kind). Kinds: pct (fraction shown in %), pct_ci
# (a fraction with its _low/_high columns, one cell), g, t, int, text, num.
_COLUMNS = {
    "city": ("city", "text"),
    "penetration": ("adoption", "level"),
    "hour": ("hour", "text"),
    "season": ("season", "text"),
    "weather": ("weather", "text"),
    "powertrain": ("powertrain", "text"),
    "suite": ("emission suite", "text"),
    "default": ("default suite", "text"),
    "scenarios": ("scenarios", "int"),
    "effectiveness": ("CO2 reduction E (95 % interval)", "pct_ci"),
    "effectiveness_peak": ("E peak hour", "pct_ci"),
    "effectiveness_off_peak": ("E off-peak hour", "pct_ci"),
    "co2_saved_t_per_year": ("CO2 saved (t/year, 95 % interval)", "t_ci"),
    "throughput_change": ("throughput change", "pct"),
    "adopted_share": ("scenarios with eco-driving chosen", "pct"),
    "baseline_co2_g_per_vehicle": ("CO2 human driving (g/vehicle)", "g"),
    "chosen_co2_g_per_vehicle": ("CO2 chosen controllers (g/vehicle)", "g"),
    "intersections": ("intersections", "int"),
    "ceiling": ("signal-free ceiling (95 % interval)", "pct_ci"),
    "signal_g_per_vehicle": ("CO2 with the signals (g/vehicle)", "g"),
    "free_g_per_vehicle": ("CO2 held green (g/vehicle)", "g"),
    "captured": ("share of the ceiling captured", "pct"), "captured_at": ("captured at adoption", "level"),
    "seeds": ("seeds", "int"),
    "share": ("share of the 100 % benefit at 10 %", "pct"),
    "intersection_id": ("intersection", "text"),
    "benefit": ("CO2 reduction", "pct"),
    "co2_saved_g": ("CO2 saved per run (g)", "g"),
    "latitude": ("latitude", "num"), "longitude": ("longitude", "num"),
    "rank": ("rank", "int"), "intersection_share": ("share of intersections", "pct"),
    "cumulative_share": ("cumulative share of CO2 saved", "pct"), "in_top": ("in top 20 %", "text"),
    "top_intersections": ("intersections in the top 20 %", "int"), "top_benefit_share": ("their share of CO2 saved", "pct"),
    "levels": ("adoption levels", "text"), "level_count": ("levels", "int"),
    "measure": None, "label": ("measure", "text"), "baseline_mean": ("human driving", "num"),
    "chosen_mean": ("chosen controllers", "num"), "ratio": ("chosen / human", "num"),
    "controller": ("controller", "text"), "chosen": ("scenarios chosen", "int"), "candidate_in": ("scenarios as candidate", "int"),
    "rejected:throughput": ("rejected: throughput", "int"), "rejected:queue": ("rejected: downstream queue", "int"),
    "rejected:wait": ("rejected: waiting time", "int"), "not_lowest": ("feasible, not the lowest CO2", "int"),
    "no_reduction": ("feasible, no CO2 reduction", "int"),
    "candidates": ("(scenario, candidate) pairs", "int"), "throughput": ("rejected: throughput", "int"),
    "wait": ("rejected: waiting time", "int"), "queue": ("rejected: downstream queue", "int"),
    "feasible": ("meeting all three", "int"),
    "inflow_increase_pct": ("inflow increase (%)", "num"), "complying": ("intersections complying", "int"),
    "compliance": ("share complying", "pct"),
    "feature": None, "n": ("pairs", "int"), "r": ("Pearson r", "num"), "p_value": ("p-value", "num"),
    "significant": ("significant (p < 0.05)", "text"),
    "anchor": ("operating point", "text"), "rate_g_per_s": ("CO2 (g/s)", "num"), "rate_g_per_km": ("CO2 (g/km)", "num"),
    "idle_g_per_s": ("idle (g/s)", "num"), "flags": ("flags at this point", "text"),
    "flagged_rates": ("implausible rates flagged (all models)", "int"), "passed": ("passes the check", "text"),
    "chunk_id": ("chunk", "text"), "item_key": ("run", "text"), "error_type": ("error", "text"), "message": ("message", "text"),
}
_TABLE_COLUMNS = {
    "low_adoption_share": {"effectiveness_low": ("E at 10 % adoption", "pct"), "effectiveness_high": ("E at 100 % adoption", "pct"),
                           "low_penetration": None, "high_penetration": None},
}
_HIDDEN_SUFFIXES = ("_low", "_high")


def _cell(value: object, kind: str, row: dict, column: str) -> tuple[str, bool]:
    if kind == "text":
        text, _ = _format(value)
        return text, True
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "", False
    if kind == "level":
        return f"{100 * float(value):g}%", False
    if kind == "int":
        return f"{int(value):,}", False
    if kind == "pct":
        return f"{100 * float(value):.1f}%", False
    if kind == "g":
        return f"{float(value):,.1f}", False
    if kind == "pct_ci":
        low, high = row.get(f"{column}_low"), row.get(f"{column}_high")
        text = f"{100 * float(value):.1f}%"
        if low is not None and high is not None:
            text += f" [{100 * low:.1f}, {100 * high:.1f}]"
            if not (low > 0 or high < 0):
                text += " — not distinguishable from 0"
        return text, False
    if kind == "t_ci":
        low, high = row.get(f"{column}_low"), row.get(f"{column}_high")
        text = f"{float(value):,.0f}"
        if low is not None and high is not None:
            text += f" [{low:,.0f}, {high:,.0f}]"
        return text, False
    return _format(value)


def present_table(frame: pl.DataFrame, max_rows: int = 30, overrides: dict | None = None) -> str:
    """An HTML table with human column names, units and percentages (intervals in one cell).

    Columns of :data:`_COLUMNS` mapped to ``None`` and the ``*_low``/``*_high`` companions of an
    interval column are not shown; unknown columns keep their name.

    Examples
    --------
    >>> frame = pl.DataFrame({"penetration": [0.2], "effectiveness": [0.031], "effectiveness_low": [0.012],
    ...                       "effectiveness_high": [0.05]})
    >>> "3.1% [1.2, 5.0]" in present_table(frame) and "adoption" in present_table(frame)
    True
    """
    shown = []
    names = {**_COLUMNS, **(overrides or {})}
    for column in frame.columns:
        spec = names.get(column, (column, "auto"))
        if spec is None:
            continue
        base = column.rsplit("_", 1)[0]
        if column.endswith(_HIDDEN_SUFFIXES) and base in frame.columns and column not in (overrides or {}):
            continue
        shown.append((column, *spec))
    head = "".join(f"<th>{html.escape(label)}</th>" for _, label, _ in shown)
    rows = []
    for row in frame.head(max_rows).iter_rows(named=True):
        cells = []
        for column, _, kind in shown:
            text, is_text = _format(row[column]) if kind == "auto" else _cell(row[column], kind, row, column)
            cells.append(f'<td class="text">{html.escape(text)}</td>' if is_text else f"<td>{html.escape(text)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    more = ""
    if frame.height > max_rows:
        more = f'<p class="note">… {frame.height - max_rows} more rows in the Parquet file.</p>'
    return f'<div class="scroll"><table><tr>{head}</tr>{"".join(rows)}</table></div>{more}'


def _format(value: object) -> tuple[str, bool]:
    if value is None:
        return "", False
    if isinstance(value, bool):
        return ("yes" if value else "no"), True
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN", False
        if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e6):
            return f"{value:.3g}", False
        return f"{value:.4g}", False
    if isinstance(value, int):
        return str(value), False
    return str(value), True


def render_table(frame: pl.DataFrame, max_rows: int = 30) -> str:
    """An HTML ``<table>`` of ``frame`` (first ``max_rows`` rows; values escaped).

    Examples
    --------
    >>> print(render_table(pl.DataFrame({"a": [1], "b": ["<x>"]})))
    <table><tr><th>a</th><th>b</th></tr><tr><td>1</td><td class="text">&lt;x&gt;</td></tr></table>
    """
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    rows = []
    for row in frame.head(max_rows).iter_rows():
        cells = []
        for value in row:
            text, is_text = _format(value)
            cells.append(f'<td class="text">{html.escape(text)}</td>' if is_text else f"<td>{html.escape(text)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    more = ""
    if frame.height > max_rows:
        more = f'<p class="note">… {frame.height - max_rows} more rows in the Parquet file.</p>'
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>{more}"


def _figure_png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(figure)
    return buffer.getvalue()


def _pivot_check(table: pl.DataFrame) -> pl.DataFrame:
    """The anchor-point rates of every suite side by side (g/s), and a last row of flag counts."""
    if table.is_empty() or "suite" not in table.columns:
        return table
    suites = table["suite"].unique(maintain_order=True).to_list()
    wide = table.pivot(on="suite", index="anchor", values="rate_g_per_s", aggregate_function="first")
    wide = wide.select("anchor", *[pl.col(s).round(3).cast(pl.String) for s in suites])
    flags = table.group_by("suite", maintain_order=True).agg(pl.col("flagged_rates").first(), pl.col("passed").first())
    verdict = {row["suite"]: f"{'passes' if row['passed'] else 'flagged'} ({row['flagged_rates']} implausible rates)"
               for row in flags.iter_rows(named=True)}
    last = pl.DataFrame({"anchor": ["emissions check (all models)"], **{s: [verdict.get(s, "")] for s in suites}})
    return pl.concat([wide, last]).rename({"anchor": "operating point (CO2 g/s, 2015 gasoline car, 20 °C)"})


_RESHAPE = {"suite_check": _pivot_check}


def _interval_text(row: dict, key: str, scale: float = 100.0, unit: str = "%", digits: int = 1) -> str:
    value, low, high = row.get(key), row.get(f"{key}_low"), row.get(f"{key}_high")
    if value is None:
        return "n/a"
    text = f"<b>{scale * value:,.{digits}f}{unit}</b>"
    if low is not None and high is not None:
        text += f" [{scale * low:,.{digits}f}, {scale * high:,.{digits}f}]"
        if unit == "%" and not (low > 0 or high < 0):
            text += " (not distinguishable from 0)"
    return text


def _headline(summary: dict) -> str:
    """The answer in one box: E in % and t CO2/year with 95 % intervals, per adoption level."""
    curve = summary.get("adoption_curve") or []
    if not curve:
        return ""
    hours = summary.get("hours") or []
    average = "annual average (peak and off-peak hours)" if summary.get("annual_average") else (
        f"{' and '.join(h.replace('_', '-') for h in hours)} hour only" if hours else "all runs")
    parts = [
        f"Regional CO2 reduction E under the default emission suite <b>{html.escape(str(summary.get('suite', '')))}</b>, "
        f"{average}, with 95 % intervals:"
    ]
    items = []
    for row in curve:
        if row.get("effectiveness") is None:
            continue
        line = f"{100 * row['penetration']:g}% adoption: E = {_interval_text(row, 'effectiveness')}"
        if row.get("co2_saved_t_per_year") is not None:
            line += f"; {_interval_text(row, 'co2_saved_t_per_year', 1.0, ' t CO2/year', 0)} saved"
        items.append(f"<li>{line}</li>")
    parts.append("<ul>" + "".join(items) + "</ul>")
    intersections = summary.get("intersections", 0)
    parts.append(
        f"At the {intersections} modelled intersections of {html.escape(str(summary.get('dataset', '')))}, "
        f"{summary.get('seeds', '')} seed(s) each, {summary.get('horizon_s', 0):g} s measured per run; "
        f"inflow margin r = {summary.get('inflow_margin_pct', 0):g}%."
    )
    return '<div class="headline">' + "".join(f"<p>{p}</p>" if not p.startswith("<ul>") else p for p in parts) + "</div>"


def _caveats(summary: dict) -> str:
    """What a reader must know before using the numbers, stated plainly."""
    items = []
    origin = summary.get("dataset_origin")
    if origin == "synthetic":
        items.append("The intersections are <b>synthetic</b> (drawn from published distributions of a real city), "
                     "not a real city's: the result shows what the method gives, not what a real city would save.")
    elif origin == "unknown":
        items.append("The dataset does not say whether its intersections are real or synthetic.")
    items.append(f"{summary.get('intersections', 0)} intersections, {summary.get('seeds', '')} seed(s) per "
                 f"simulation, {summary.get('horizon_s', 0):g} s measured per run (profile "
                 f"`{html.escape(str(summary.get('profile', '')))}`). With few intersections or seeds the intervals are wide "
                 "and the correlations, Pareto curve and top-20 % sets are weak evidence.")
    for line in summary.get("missing_policies", []):
        items.append(html.escape(line))
    backlog = summary.get("insertion_backlog") or {}
    if backlog.get("runs_flagged"):
        items.append(f"{backlog['runs_flagged']} of {backlog.get('runs', '?')} runs could not insert more than "
                     f"{100 * backlog.get('flag_share', 0):g}% of the vehicles they demanded (insertion backlog; "
                     f"{backlog.get('vehicles_never_inserted', 0):,.0f} of {backlog.get('vehicles_demanded', 0):,.0f} "
                     "vehicles overall): their CO2 per vehicle describes a smaller demand.")
    items.append("CO2 per vehicle counts the vehicles that completed the approach, junction and departure inside "
                 "the measured window (the same definition in simulate, evaluate and assess).")
    rule = summary.get("constraint_rule")
    if rule == "paired":
        items.append("Throughput and waiting time are tested against human driving paired over the same seeds; a "
                     "candidate is rejected only for a loss outside its 95 % interval and above the tolerance "
                     "(1 % of throughput, 5 % of waiting time).")
    elif rule == "strict":
        items.append("Throughput and waiting time are compared strictly (any loss of the seed means rejects).")
    if len(summary.get("suites", [])) > 1:
        items.append(f"Emission suites compared: {', '.join(summary['suites'])}; the selection is made under the "
                     f"default, {html.escape(str(summary.get('suite')))}.")
    for note in summary.get("notes", []):
        items.append(html.escape(note))
    return '<div class="caveats"><p><b>Read this first</b></p><ul>' + "".join(f"<li>{item}</li>" for item in items) + "</ul></div>"


def write_report(directory: str | Path) -> Path:
    """Write ``DIR/report.html`` (and ``DIR/figures/*.png``) from an assessment folder.

    Parameters
    ----------
    directory
        Output folder of ``ecorust assess``.

    Returns
    -------
    pathlib.Path
        Path of the report.

    Raises
    ------
    DataError
        When the folder holds no assessment (no ``summary.json``).
    """
    from ecorust.report.plots import FIGURES

    root = Path(directory)
    summary_path = root / "summary.json"
    if not summary_path.is_file():
        raise DataError(f"`{root}` holds no assessment: `summary.json` is missing (run `ecorust assess` first)")
    try:
        summary = json.loads(summary_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DataError(f"`{summary_path}` is not valid JSON ({error}); rerun `ecorust assess`") from error
    if not isinstance(summary, dict):
        raise DataError(f"`{summary_path}` does not hold an assessment summary (a JSON object)")
    figures_dir = root / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    body = [
        f"<h1>ecorust impact assessment — {html.escape(str(summary.get('dataset', '')))}</h1>",
        _headline(summary),
        _caveats(summary),
        '<p class="note">' + html.escape(
            f"Profile `{summary.get('profile', '')}`; controllers {', '.join(summary.get('controllers', []))}; "
            f"seeds {summary.get('seeds', '')}; emission suites {', '.join(summary.get('suites', [summary.get('suite', '')]))}; "
            f"ecorust {summary.get('ecorust_version', '')} "
            f"(commit {str((summary.get('provenance') or {}).get('git_commit') or 'unknown')[:10]}); "
            f"wall time {summary.get('wall_s', 0):.0f} s."
        ) + "</p>",
    ]
    for name, title, explanation in _SECTIONS:
        path = root / "tables" / f"{name}.parquet"
        if not path.is_file():
            continue
        try:
            table = pl.read_parquet(path)
        except (OSError, pl.exceptions.PolarsError) as error:
            raise DataError(f"table `{path}` cannot be read ({type(error).__name__}: {error}); rerun `ecorust assess`") from error
        body.append(f"<h2>{html.escape(title)}</h2><p>{html.escape(explanation)}</p>")
        if name in _RESHAPE:
            table = _RESHAPE[name](table)
        if name in FIGURES:
            function, caption = FIGURES[name]
            try:
                figure = function(table)
            except Exception as error:  # a figure that cannot be drawn must not lose the report
                log.warning("figure `%s` failed: %s", name, error)
                figure = None
            if figure is not None:
                png = _figure_png(figure)
                (figures_dir / f"{name}.png").write_bytes(png)
                encoded = base64.b64encode(png).decode()
                body.append(f'<img alt="{html.escape(caption)}" src="data:image/png;base64,{encoded}">')
        if table.height:
            body.append(present_table(table, _MAX_ROWS.get(name, 30), _TABLE_COLUMNS.get(name)))
        else:
            body.append('<p class="note">(no rows)</p>')
    from ecorust.outlook.report import outlook_sections  # issue 17: never raises; "not available" when it cannot run

    body.append(outlook_sections(root))
    document = (
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>ecorust assessment — {html.escape(str(summary.get('dataset', '')))}</title>"
        f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>"
    )
    output = root / "report.html"
    temporary = output.with_suffix(".html.tmp")
    temporary.write_text(document, encoding="utf-8")
    temporary.replace(output)
    return output
