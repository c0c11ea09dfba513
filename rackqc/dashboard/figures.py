"""Every plot of the dashboard: pure functions from data frames to plotly figures.

No function here reads the store or the session: the pages pass data in, the
tests call them without a browser. Every axis carries its unit in parentheses.
Run series come as wide frames (see :func:`series_column`): ``rack_position``,
``direction`` and one column ``<source>:<channel>`` per source (``measured``,
``analytical``, ...) and channel.
"""

from __future__ import annotations

import base64
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from rackqc.dashboard.downsample import MAX_POINTS, downsample
from rackqc.domain.channels import CMM_CHARACTERISTICS, MEASURED, quantity, series_column, symbol

COLORS = {"measured": "#222222", "analytical": "#1f77b4", "multibody": "#ff7f0e",
          "analytical + effects": "#2ca02c", "before": "#d62728", "after": "#2ca02c",
          "pass": "#2ca02c", "fail": "#d62728", "unknown": "#9e9e9e"}
STROKES = {1: ("stroke +y", "solid"), -1: ("stroke −y", "dot")}
STATUSES = ("pass", "fail", "unknown")
#: CMM kinds drawn per tooth space, in the order of the panels.
CMM_KINDS = tuple(CMM_CHARACTERISTICS)
TEMPLATE = "plotly_white"
#: The channels a test's main plot draws: the rack drive is judged on roll and yoke travel, the
#: pinion drive on its torque.
MAIN_CHANNELS = {"rack_drive": ("rack_roll", "yoke_position"), "pinion_drive": ("pinion_torque",)}


def label(name: str) -> str:
    """'yoke travel (µm)': the plant's word and unit of a channel, characteristic or check, for an axis."""
    return quantity(name).axis_title()


def word(name: str) -> str:
    """'yoke travel': the plant's word for a channel, CMM characteristic or check (a code name it does
    not know, such as an effect's, as it is)."""
    try:
        return quantity(name).label
    except KeyError:
        return name


def unit(name: str) -> str:
    """'µm': the displayed unit of a channel, characteristic or check (or of a unit code)."""
    try:
        return quantity(name).symbol
    except KeyError:
        return symbol(name)


def empty_figure(message: str) -> go.Figure:
    """A blank plot that says why it is blank (instead of an empty grid of axes)."""
    fig = go.Figure(layout={"template": TEMPLATE, "xaxis": {"visible": False}, "yaxis": {"visible": False}})
    fig.add_annotation(text=message, showarrow=False, font={"size": 14}, xref="paper", yref="paper", x=0.5, y=0.5)
    return fig.update_layout(height=260, margin={"l": 20, "r": 20, "t": 30, "b": 20})


def plain_text(text: str) -> str:
    """``text`` as plotly shows it literally: its title HTML (``<a href>``, ``<b>``) escaped.

    Titles name serials and products from the plant's files; a serial holding
    ``<a href=...>`` must not become a live link (issue 16, item 8).
    """
    return str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _finish(fig: go.Figure, title: str, height: int, export: str | None = None) -> go.Figure:
    fig.update_layout(template=TEMPLATE, title={"text": plain_text(title), "x": 0.01}, height=height,
                      margin={"l": 70, "r": 20, "t": 70, "b": 50},
                      meta={"export": export} if export else None)
    return fig


def sources_in(frame: pd.DataFrame, channel: str) -> list[str]:
    """Sources with a column for ``channel``, measured first."""
    found = [c.split(":", 1)[0] for c in frame.columns if c.endswith(f":{channel}")]
    return sorted(found, key=lambda s: (s != MEASURED, s))


def _stroke_traces(fig, frame, x_col, y, source, name, row, x_range, max_points, showlegend, col=1,
                   color=None):
    for direction, (stroke_name, dash) in STROKES.items():
        rows = frame["direction"].to_numpy() == direction
        if not rows.any():
            continue
        x, v = downsample(frame[x_col].to_numpy()[rows], np.asarray(y)[rows], x_range, max_points)
        fig.add_trace(go.Scatter(x=x, y=v, mode="lines", name=f"{name}, {stroke_name}",
                                 legendgroup=f"{name}{direction}", showlegend=showlegend,
                                 line={"color": color or COLORS.get(source, None), "dash": dash, "width": 1.4}),
                      row=row, col=col)


def _limit_traces(fig, frame, channel, limit, row):
    """The drawing's limit of ``channel`` on its plot, dashed red, named in the legend.

    ("pp", hi): a peak-to-peak limit per stroke, drawn as the stroke's lowest measured value + hi
    (the zero is arbitrary, so only the span is judged); ("band", (lo, hi)): limits of the magnitude,
    drawn at ±lo and ±hi.
    """
    kind, value = limit
    x = frame["rack_position"].to_numpy(float)
    span = [float(np.nanmin(x)), float(np.nanmax(x))]
    measured = frame[series_column(MEASURED, channel)].to_numpy(float)
    lines = []
    if kind == "pp":
        for direction, (stroke_name, dash) in STROKES.items():
            rows = frame["direction"].to_numpy() == direction
            if rows.any() and np.isfinite(measured[rows]).any():
                lines.append((f"limit (peak-to-peak {value:g} {unit(channel)}), {stroke_name}",
                              float(np.nanmin(measured[rows])) + value, dash))
    else:
        lo, hi = value
        lines += [(f"limit (|{word(channel)}| {lo:g} … {hi:g} {unit(channel)})", sign * bound, "dash")
                  for bound in (lo, hi) if bound is not None for sign in (1, -1)]
    for i, (name, y, dash) in enumerate(lines):
        fig.add_trace(go.Scatter(x=span, y=[y, y], mode="lines", name=name, legendgroup=f"limit{channel}{name}",
                                 showlegend=kind == "pp" or i == 0, hoverinfo="name+y",
                                 line={"color": COLORS["fail"], "dash": "dash" if kind == "band" else dash,
                                       "width": 1.2}), row=row, col=1)


def traces_figure(frame: pd.DataFrame, title: str, x_range: tuple[float, float] | None = None,
                  max_points: int = MAX_POINTS, export: str | None = None, test: str = "rack_drive",
                  limits: Mapping[str, tuple] | None = None) -> go.Figure:
    """The channels a test is judged on (:data:`MAIN_CHANNELS`: roll and yoke travel of the rack
    drive, torque of the pinion drive) against rack position, every source, both strokes, the
    drawing's limits (``limits``: channel -> ("pp", max) or ("band", (lo, hi)), see
    :func:`_limit_traces`); the residuals under them. A residual is measured − that source's prediction.
    """
    channels = [c for c in MAIN_CHANNELS.get(test, MAIN_CHANNELS["rack_drive"])
                if series_column(MEASURED, c) in frame]
    if not channels:
        return empty_figure(f"this run records none of {', '.join(map(word, MAIN_CHANNELS.get(test, ())))}")
    titles = [f"{word(c)}: measured and predicted" for c in channels] + \
             [f"{word(c)} residual (measured − predicted)" for c in channels]
    fig = make_subplots(rows=2 * len(channels), cols=1, shared_xaxes=True, vertical_spacing=0.05,
                        subplot_titles=titles)
    for i, channel in enumerate(channels):
        measured = frame[series_column(MEASURED, channel)].to_numpy(float)
        for source in sources_in(frame, channel):
            values = frame[series_column(source, channel)].to_numpy(float)
            _stroke_traces(fig, frame, "rack_position", values, source, source, i + 1, x_range, max_points,
                           showlegend=i == 0)
            if source != MEASURED:
                _stroke_traces(fig, frame, "rack_position", measured - values, source, source,
                               len(channels) + i + 1, x_range, max_points, showlegend=False)
        if limits and channel in limits:
            _limit_traces(fig, frame, channel, limits[channel], i + 1)
        fig.update_yaxes(title_text=label(channel), row=i + 1, col=1)
        fig.update_yaxes(title_text=f"residual ({unit(channel)})", row=len(channels) + i + 1, col=1)
    # Shared x: the unit stands under the bottom panel only.
    fig.update_xaxes(title_text=label("rack_position"), row=2 * len(channels), col=1)
    # Ticks and titles fit the fixed margins of _finish: with automargin plotly lays the four
    # panels out twice, and this plot's first draw is most of the gear-set page's time.
    fig.update_xaxes(automargin=False)
    fig.update_yaxes(automargin=False)
    return _finish(fig, title, 260 * len(channels) * 2, export)


def forces_figure(frames: Mapping[str, pd.DataFrame], limits: Mapping[str, tuple[float, float]],
                  x_range: tuple[float, float] | None = None, max_points: int = MAX_POINTS // 2,
                  export: str | None = None) -> go.Figure:
    """Rack force and pinion torque against rack position with their admissible bands (magnitudes).

    frames: channel -> the run frame that records it; limits: channel -> (lo, hi) of |value|.
    """
    channels = [c for c in ("rack_force", "pinion_torque") if c in frames]
    if not channels:
        return empty_figure("no run records rack force or pinion torque")
    fig = make_subplots(rows=len(channels), cols=1, vertical_spacing=0.22,
                        subplot_titles=[f"{word(c)} against its limits" for c in channels])
    for i, channel in enumerate(channels, start=1):
        frame = frames[channel]
        for source in sources_in(frame, channel):
            _stroke_traces(fig, frame, "rack_position", frame[series_column(source, channel)], source, source,
                           i, x_range, max_points, showlegend=i == 1)
        lo, hi = limits.get(channel, (None, None))
        for bound in (lo, hi):
            if bound is None:
                continue
            for sign in (1, -1):
                fig.add_hline(y=sign * bound, line={"color": COLORS["fail"], "dash": "dash", "width": 1},
                              row=i, col=1)
        fig.update_yaxes(title_text=label(channel), row=i, col=1)
        fig.update_xaxes(title_text=label("rack_position"), row=i, col=1)
    return _finish(fig, "Rack force and pinion torque (dashed: admissible band of the magnitude)",
                   300 * len(channels), export)


def cmm_figure(values: pd.DataFrame, title: str, export: str | None = None) -> go.Figure:
    """Deviation from nominal per tooth space for helix L/R, pressure angle L/R, pitch and over-ball,
    with the tolerance band; values out of tolerance or flagged invalid are marked."""
    kinds = [k for k in CMM_KINDS if (values["kind"] == k).any()]
    if not kinds:
        return empty_figure("no CMM values for this rack")
    fig = make_subplots(rows=(len(kinds) + 1) // 2, cols=2, vertical_spacing=0.1, horizontal_spacing=0.1,
                        subplot_titles=[word(k) for k in kinds])
    for i, kind in enumerate(kinds):
        row, col = i // 2 + 1, i % 2 + 1
        v = values[values["kind"] == kind].sort_values("space")
        dev = v["value"] - v["nominal"]
        lower, upper = v["lower_limit"] - v["nominal"], v["upper_limit"] - v["nominal"]
        shown_unit = symbol(str(v["unit"].iloc[0]))
        band = pd.concat([v["space"], v["space"][::-1]])
        fig.add_trace(go.Scatter(x=band, y=pd.concat([upper, lower[::-1]]), fill="toself", mode="lines",
                                 line={"width": 0}, fillcolor="rgba(44,160,44,0.12)", name="tolerance band",
                                 legendgroup="band", showlegend=i == 0, hoverinfo="skip"), row=row, col=col)
        bad = (dev > upper) | (dev < lower) | (v["attribute"] != 0)
        fig.add_trace(go.Scatter(x=v["space"], y=dev, mode="lines+markers", name="measured − nominal",
                                 legendgroup="dev", showlegend=i == 0, line={"color": COLORS[MEASURED]},
                                 marker={"color": np.where(bad, COLORS["fail"], COLORS[MEASURED]), "size": 6}),
                      row=row, col=col)
        fig.update_yaxes(title_text=f"deviation ({shown_unit})", row=row, col=col)
        fig.update_xaxes(title_text="tooth space (number)", row=row, col=col)
    return _finish(fig, title, 230 * ((len(kinds) + 1) // 2) + 80, export)


def flag_counts_figure(statuses: pd.DataFrame, title: str, export: str | None = None) -> go.Figure:
    """Per check, how many gear sets pass, fail or are unknown; ``statuses``: one row per gear set,
    one column per check holding "pass" / "fail" / "unknown"."""
    checks = [c for c in statuses.columns if c not in ("serial", "model_error_um")]
    counts = pd.DataFrame([(c, status, int((statuses[c] == status).sum())) for c in checks for status in STATUSES],
                          columns=["check_name", "status", "n"])
    return flag_totals_figure(counts if not statuses.empty else counts.iloc[:0], title, export, checks)


def flag_totals_figure(counts: pd.DataFrame, title: str, export: str | None = None,
                       checks: list[str] | None = None) -> go.Figure:
    """The same bars from counts already made (``check_name``, ``status``, ``n``, e.g. summed in SQL)."""
    if counts.empty or not counts["n"].sum():
        return empty_figure("no gear sets to count")
    checks = checks or list(dict.fromkeys(counts["check_name"]))
    n = counts.groupby(["check_name", "status"])["n"].sum()
    fig = go.Figure()
    for status in STATUSES:
        fig.add_trace(go.Bar(y=[word(c) for c in checks], x=[int(n.get((c, status), 0)) for c in checks],
                             name=status, orientation="h", marker_color=COLORS[status]))
    fig.update_layout(barmode="stack")
    fig.update_xaxes(title_text="gear sets (count)")
    fig.update_yaxes(title_text="functional check (name)", autorange="reversed")
    return _finish(fig, title, 320, export)


def worst_figure(summary: pd.DataFrame, n: int = 10, export: str | None = None) -> go.Figure:
    """The ``n`` gear sets whose measurement the analytical model misses most (click one to open it)."""
    # A night without stored predictions reads None for every error (an object column).
    errors = pd.to_numeric(summary["model_error_um"], errors="coerce")
    worst = summary.assign(model_error_um=errors).dropna(subset=["model_error_um"]).nlargest(n, "model_error_um")
    if worst.empty:
        return empty_figure("no gear set with a rack-drive run to compare")
    fig = go.Figure(go.Bar(y=worst["serial"], x=worst["model_error_um"], orientation="h",
                           marker_color=COLORS["analytical"], customdata=worst["serial"],
                           hovertemplate="%{y}: %{x:.2f} µm<extra>click to open</extra>"))
    fig.update_xaxes(title_text="RMS yoke residual, measured − analytical (µm)")
    fig.update_yaxes(title_text="gear set (serial)", autorange="reversed")
    return _finish(fig, f"Largest model error ({len(worst)} worst)", 320, export)


#: Labelled test days on the trend's axis (the day a bar or point is hovered says its own).
DAY_TICKS = 12
TREND_AXES = {"day": "test day (date)", "station": "bench station (name)", "batch": "rack batch (name)"}


def trend_figure(trend: pd.DataFrame, by: str, yoke_limit_um: float | None, export: str | None = None
                 ) -> go.Figure:
    """Gear sets tested, and their yoke peak-to-peak (mean and worst), per day, station or batch."""
    if trend.empty:
        return empty_figure("no bench runs yet")
    groups = trend["group"].fillna("(none)").astype(str)
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.08,
                        subplot_titles=["gear sets tested", "yoke travel peak-to-peak over the run"])
    fig.add_trace(go.Bar(x=groups, y=trend["n"], name="gear sets", marker_color="#7f7f7f"), row=1, col=1)
    fig.add_trace(go.Bar(x=groups, y=trend["yoke_over"], name="over the yoke limit", marker_color=COLORS["fail"]),
                  row=1, col=1)
    fig.add_trace(go.Scatter(x=groups, y=trend["yoke_pp_mean_um"], name="mean", mode="lines+markers",
                             line={"color": COLORS["analytical"]}), row=2, col=1)
    fig.add_trace(go.Scatter(x=groups, y=trend["yoke_pp_max_um"], name="worst", mode="lines+markers",
                             line={"color": COLORS["multibody"]}), row=2, col=1)
    if yoke_limit_um is not None:
        fig.add_hline(y=yoke_limit_um, line={"color": COLORS["fail"], "dash": "dash"}, row=2, col=1,
                      annotation_text="limit")
    fig.update_layout(barmode="overlay")
    fig.update_yaxes(title_text="gear sets (count)", row=1, col=1)
    fig.update_yaxes(title_text="yoke travel pp (µm)", row=2, col=1)
    # Categories, also for days: a date axis would stretch one night over a week of empty time.
    fig.update_xaxes(type="category")
    if by == "day":
        # Days are labels of one width: a dozen of them flat, in the margin as set, instead of
        # the browser measuring every night's label to choose an angle and a margin (Plotly.newPlot
        # of 60 nights in Chromium: 0.03-0.05 s instead of 0.09-0.18 s, docs/performance.md).
        # Every night is still a bar and a point, its day on hover.
        fig.update_xaxes(tickangle=0, nticks=DAY_TICKS, automargin=False)
    fig.update_xaxes(title_text=TREND_AXES[by], row=2, col=1)
    return _finish(fig, f"Trend by {by}", 460, export)


# --- diagnose -----------------------------------------------------------------------------

def angle_figure(angle_deg: np.ndarray, before: np.ndarray, after: np.ndarray | None,
                 averages: Mapping[str, tuple[np.ndarray, np.ndarray]], channel: str,
                 max_points: int = 3000, export: str | None = None) -> go.Figure:
    """The residual against pinion angle (mod 360°), before and after the switched-on effects, with
    its synchronous average (mean per angle bin) on top. ``averages``: name -> (bin centres, means)."""
    fig = go.Figure()
    theta = np.mod(np.asarray(angle_deg, float), 360.0)
    for name, values in (("before", before), ("after", after)):
        if values is None:
            continue
        x, y = downsample(theta, values, None, max_points)
        fig.add_trace(go.Scatter(x=x, y=y, mode="markers", name=f"residual {name}", opacity=0.25,
                                 marker={"size": 3, "color": COLORS[name]}))
    for name, (centres, means) in averages.items():
        fig.add_trace(go.Scatter(x=centres, y=means, mode="lines", name=f"synchronous average {name}",
                                 line={"color": COLORS[name], "width": 3}))
    fig.update_xaxes(title_text="pinion angle mod 360 (deg)", range=[0, 360], dtick=45)
    fig.update_yaxes(title_text=f"{word(channel)} residual ({unit(channel)})")
    return _finish(fig, f"{word(channel).capitalize()} residual in the pinion-angle domain", 380, export)


def spectrum_figure(spectra: Mapping[str, tuple[np.ndarray, np.ndarray]], channel: str, max_order: float = 20.0,
                    export: str | None = None) -> go.Figure:
    """Order spectrum of the residual (orders per pinion revolution), per name ("before", "after")."""
    fig = go.Figure()
    for name, (order, amplitude) in spectra.items():
        keep = np.asarray(order) <= max_order
        fig.add_trace(go.Scatter(x=np.asarray(order)[keep], y=np.asarray(amplitude)[keep], mode="lines",
                                 name=name, line={"color": COLORS.get(name), "width": 2}))
    fig.update_xaxes(title_text="order (per pinion revolution)")
    fig.update_yaxes(title_text=f"amplitude ({unit(channel)})")
    return _finish(fig, f"Order spectrum of the {word(channel)} residual", 320, export)


def error_figure(before: Mapping[str, float], after: Mapping[str, float] | None, effects: Sequence[str],
                 export: str | None = None) -> go.Figure:
    """Out-of-sample RMS error per channel: the baseline and with the switched-on effects, side by side."""
    channels = [c for c in ("yoke", "roll", "force", "torque") if c in before]
    if not channels:
        return empty_figure("no channel to score")
    fig = make_subplots(rows=1, cols=len(channels), subplot_titles=[word(c) for c in channels])
    after_name = "with " + (", ".join(effects) if effects else "no effect")
    for i, c in enumerate(channels, start=1):
        fig.add_trace(go.Bar(x=["baseline"], y=[before[c]], name="baseline", marker_color=COLORS["before"],
                             showlegend=i == 1, text=[f"{before[c]:.3g}"], textposition="outside"), row=1, col=i)
        if after is not None:
            fig.add_trace(go.Bar(x=[after_name], y=[after[c]], name=after_name, marker_color=COLORS["after"],
                                 showlegend=i == 1, text=[f"{after[c]:.3g}"], textposition="outside"),
                          row=1, col=i)
        fig.update_yaxes(title_text=f"out-of-sample RMS ({unit(c)})", row=1, col=i, rangemode="tozero")
        fig.update_xaxes(title_text="model (effects)", row=1, col=i)
    return _finish(fig, "Out-of-sample error before and after (fitted on half the run, scored on the other)",
                   360, export)


def population_figure(groups: Sequence[Mapping], by: str, export: str | None = None,
                      title: str | None = None) -> go.Figure:
    """Per group, the share of gear sets in which each effect is concluded missing, groups sorted by
    their largest share (then name), each labelled with its number of gear sets n."""
    rows = [(f"{g['group']} (n = {g['n_sets']})", e["effect"], 100 * e["missing_share"], e["missing_count"],
             g["n_sets"]) for g in groups for e in g["effects"]]
    if not rows:
        return empty_figure("no effect is missing in this selection")
    table = pd.DataFrame(rows, columns=["group", "effect", "share", "count", "n"])
    order = (table.groupby("group")["share"].max().reset_index()
             .sort_values(["share", "group"], ascending=[False, True])["group"].tolist())
    fig = go.Figure([go.Bar(x=part["group"], y=part["share"], name=effect, showlegend=True,
                            customdata=np.stack([part["count"], part["n"]], axis=1),
                            hovertemplate="%{x}: %{y:.0f} % (%{customdata[0]} of %{customdata[1]})"
                                          f"<extra>{effect}</extra>")
                     for effect, part in table.groupby("effect")])
    fig.update_layout(barmode="group")
    fig.update_xaxes(title_text=f"{by} (gear sets diagnosed)", categoryorder="array", categoryarray=order)
    fig.update_yaxes(title_text="gear sets missing the effect (%)", range=[0, 105])
    return _finish(fig, title or f"Missing effects across the population, by {by}", 340, export)


# --- models -------------------------------------------------------------------------------

def ladder_figure(errors: pd.DataFrame, export: str | None = None, error_name: str = "out-of-sample RMS"
                  ) -> go.Figure:
    """Error across the population as effects are added one at a time.

    errors: one row per (step, model, gear_set, channel, error); step 0 is the baseline.
    Median and interquartile range over the gear sets, one panel per channel (torque too, where
    a stored pinion-drive prediction has it); ``error_name``: what the error is, for the axes.
    """
    if errors.empty:
        return empty_figure("no model errors yet")
    channels = [c for c in ("yoke", "roll", "force", "torque") if c in set(errors["channel"])]
    fig = make_subplots(rows=1, cols=len(channels), subplot_titles=[word(c) for c in channels])
    for i, c in enumerate(channels, start=1):
        part = errors[errors["channel"] == c]
        stats = part.groupby(["step", "model"])["error"].quantile([0.25, 0.5, 0.75]).unstack().reset_index()
        stats = stats.sort_values("step")
        fig.add_trace(go.Scatter(x=stats["model"], y=stats[0.5], mode="lines+markers", name="median",
                                 showlegend=i == 1, line={"color": COLORS["after"], "width": 3},
                                 error_y={"type": "data", "symmetric": False, "array": stats[0.75] - stats[0.5],
                                          "arrayminus": stats[0.5] - stats[0.25]}), row=1, col=i)
        fig.update_yaxes(title_text=f"{error_name} ({unit(c)})", rangemode="tozero", row=1, col=i)
        fig.update_xaxes(title_text="model (effects added)", row=1, col=i)
    n = errors["gear_set"].nunique()
    return _finish(fig, f"Error across {n} gear sets as effects are added (median, bars: quartiles)", 420, export)


def versions_figure(table: pd.DataFrame, export: str | None = None) -> go.Figure:
    """Mean model error per stored model version, one panel per channel, versions in creation order."""
    channels = [c for c in ("yoke", "roll", "force", "torque") if table[f"{c}_mean"].notna().any()]
    fig = make_subplots(rows=1, cols=len(channels), subplot_titles=[word(c) for c in channels])
    for i, c in enumerate(channels, start=1):
        fig.add_trace(go.Bar(x=table["version"], y=table[f"{c}_mean"], name="mean", showlegend=i == 1,
                             marker_color=COLORS["analytical"], customdata=table["runs"],
                             hovertemplate="%{x}: %{y:.3g}, %{customdata} runs<extra></extra>"), row=1, col=i)
        fig.add_trace(go.Scatter(x=table["version"], y=table[f"{c}_max"], name="worst run", mode="markers",
                                 showlegend=i == 1, marker={"color": COLORS["fail"], "symbol": "x"}), row=1, col=i)
        fig.update_yaxes(title_text=f"RMS error ({unit(c)})", rangemode="tozero", row=1, col=i)
        fig.update_xaxes(title_text="model version (name)", row=1, col=i)
    return _finish(fig, "Model error across the population, per stored version", 380, export)


# --- statistics ---------------------------------------------------------------------------

def yield_figure(classes: pd.Series, max_class: int, export: str | None = None) -> go.Figure:
    """Racks per ISO 1328-1 class (12 = worse than 11, NaN = unknown), coloured by the drawing's limit."""
    if classes.empty:
        return empty_figure("no racks in this selection")
    labels = classes.map(lambda c: "unknown" if pd.isna(c) else (">11" if c >= 12 else str(int(c))))
    order = [str(c) for c in range(1, 12)] + [">11", "unknown"]
    counts = labels.value_counts().reindex(order, fill_value=0)
    counts = counts[counts > 0]
    colour = [COLORS["unknown"] if k == "unknown" else COLORS["fail"] if k == ">11" or int(k) > max_class
              else COLORS["pass"] for k in counts.index]
    fig = go.Figure(go.Bar(x=counts.index, y=counts.values, marker_color=colour,
                           text=[f"{100 * v / counts.sum():.0f} %" for v in counts.values], textposition="outside"))
    fig.update_xaxes(title_text="ISO 1328-1 flank class (class)", type="category")
    fig.update_yaxes(title_text="racks (count)")
    passed = sum(v for k, v in counts.items() if k not in ("unknown", ">11") and int(k) <= max_class)
    return _finish(fig, f"Yield by ISO 1328-1 class: {100 * passed / counts.sum():.1f} % at class {max_class} "
                        f"or better", 340, export)


def capability_table(moments: pd.DataFrame) -> pd.DataFrame:
    """Cp and Cpk per characteristic from :func:`rackqc.read.queries.capability`'s moments."""
    out = moments.copy()
    sigma = np.sqrt(np.clip(out["mean_square"] - out["mean"] ** 2, 0.0, None))
    out["std"] = sigma
    with np.errstate(divide="ignore", invalid="ignore"):
        out["cp"] = (out["upper"] - out["lower"]) / (6 * sigma)
        out["cpk"] = np.minimum(out["upper"] - out["mean"], out["mean"] - out["lower"]) / (3 * sigma)
    return out


def capability_figure(table: pd.DataFrame, target: float = 1.33, export: str | None = None) -> go.Figure:
    """Cp and Cpk per CMM characteristic, with the usual 1.33 target."""
    if table.empty:
        return empty_figure("no CMM values in this selection")
    names = [word(k) for k in table["kind"]]
    low = np.asarray(table["cpk"], float) < target
    fig = go.Figure([go.Bar(x=names, y=table["cp"], name="Cp", marker_color=COLORS["analytical"]),
                     go.Bar(x=names, y=table["cpk"], name=f"Cpk (red: below {target})",
                            marker_color=np.where(low, COLORS["fail"], COLORS["multibody"]).tolist())])
    fig.add_hline(y=target, line={"color": COLORS["pass"], "dash": "dash"}, annotation_text=f"target {target}")
    fig.update_layout(barmode="group")
    fig.update_xaxes(title_text="CMM characteristic (name)")
    fig.update_yaxes(title_text="capability index (dimensionless)", rangemode="tozero")
    return _finish(fig, "Process capability per characteristic (every tooth space, deviation from nominal)",
                   340, export)


def figure_frame(figure: Mapping) -> pd.DataFrame:
    """The data of a figure as a long table: trace, x, y, and the titles (with units) of its axes."""
    layout = figure.get("layout", {})
    rows = []
    for trace in figure.get("data", []):
        x, y = _decode(trace.get("x")), _decode(trace.get("y"))
        if x is None or y is None:
            continue
        rows.append(pd.DataFrame({"trace": trace.get("name", ""), "x": list(x), "y": list(y),
                                  "x_axis": _axis_title(layout, "xaxis", trace.get("xaxis", "x")),
                                  "y_axis": _axis_title(layout, "yaxis", trace.get("yaxis", "y"))}))
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=["trace", "x", "y", "x_axis", "y_axis"])


def _axis_title(layout: Mapping, kind: str, ref: str) -> str:
    axis = layout.get(kind + ref[1:], {})
    title = axis.get("title", {})
    return title.get("text", "") if isinstance(title, Mapping) else str(title or "")


def _decode(values):
    """Plotly's typed-array form ({"dtype", "bdata"}) back to a list; anything else as it is."""
    if not isinstance(values, Mapping):
        return values
    raw = np.frombuffer(base64.b64decode(values["bdata"]), dtype=np.dtype(values["dtype"]))
    return raw.reshape(values["shape"]).tolist() if "shape" in values else raw.tolist()
