"""The figure builders as pure functions: data frames in, plotly figures out, no browser."""

from __future__ import annotations

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import pytest

from rackqc.dashboard import figures
from rackqc.dashboard.downsample import downsample


def run_frame(n: int = 12_000, sources=("measured", "analytical")) -> pd.DataFrame:
    half = n // 2
    s = np.concatenate([np.linspace(-75, 75, half), np.linspace(75, -75, half)])
    direction = np.concatenate([np.ones(half, int), -np.ones(half, int)])
    frame = {"rack_position": s, "direction": direction, "time": np.arange(n) / 100.0}
    for k, source in enumerate(sources):
        frame[f"{source}:yoke_position"] = 5 * np.sin(s / 7) + k
        frame[f"{source}:rack_roll"] = 0.02 * np.cos(s / 9) + 0.001 * k
        frame[f"{source}:rack_force"] = direction * (170 + k)
    return pd.DataFrame(frame)


def axis_titles(fig: go.Figure) -> list[tuple[str, str]]:
    """(axis name, title) of every axis that shows tick labels."""
    layout = fig.to_plotly_json()["layout"]
    out = []
    for key, axis in layout.items():
        if not (key.startswith("xaxis") or key.startswith("yaxis")):
            continue
        if axis.get("visible") is False or axis.get("showticklabels") is False:
            continue
        out.append((key, (axis.get("title") or {}).get("text", "")))
    return out


def assert_units_on_every_axis(fig: go.Figure) -> None:
    titles = axis_titles(fig)
    assert titles, "a figure without axes"
    # Shared x axes: plotly hides the tick labels of all but the bottom one; the bottom one carries the title.
    shown = [(k, t) for k, t in titles if t]
    for key, title in shown:
        assert "(" in title and title.rstrip().endswith(")"), f"{key} title {title!r} has no unit"
    unlabelled = {k for k, t in titles if not t}
    matched = {k for k in unlabelled if fig.layout[k].matches}
    assert unlabelled == matched, f"axes without a title: {sorted(unlabelled - matched)}"


def test_downsample_keeps_extremes_and_range():
    x = np.linspace(0, 100, 12_000)
    y = np.sin(x)
    y[7000] = 50.0
    xs, ys = downsample(x, y, max_points=500)
    assert len(xs) <= 500 and ys.max() == 50.0 and np.all(np.diff(xs) >= 0)
    xs, ys = downsample(x, y, x_range=(10, 20), max_points=500)
    assert xs.min() >= 10 and xs.max() <= 20


def test_downsample_drops_nan_and_sorts_a_falling_stroke():
    x = np.linspace(75, -75, 100)
    y = np.where(np.arange(100) < 10, np.nan, x)
    xs, ys = downsample(x, y)
    assert np.all(np.isfinite(ys)) and np.all(np.diff(xs) > 0) and len(xs) == 90


def test_traces_figure_has_every_source_both_strokes_and_residuals():
    fig = figures.traces_figure(run_frame(), "GS-1")
    names = {t.name for t in fig.data}
    assert {"measured, stroke +y", "measured, stroke −y", "analytical, stroke +y", "analytical, stroke −y"} <= names
    # 2 channels x 2 sources x 2 strokes of values, plus 2 channels x 1 model x 2 strokes of residuals.
    assert len(fig.data) == 12
    assert max(len(t.x) for t in fig.data) <= figures.MAX_POINTS
    assert_units_on_every_axis(fig)


def test_traces_figure_zoom_gives_full_resolution_of_the_range():
    fig = figures.traces_figure(run_frame(), "GS-1", x_range=(-5.0, 5.0))
    xs = np.concatenate([np.asarray(t.x) for t in fig.data])
    assert xs.min() >= -5 and xs.max() <= 5
    assert len(fig.data[0].x) == np.sum((np.linspace(-75, 75, 6000) >= -5) & (np.linspace(-75, 75, 6000) <= 5))


def test_traces_figure_residual_is_measured_minus_model():
    frame = run_frame(n=200)
    fig = figures.traces_figure(frame, "GS-1", max_points=10_000)
    residual = [t for t in fig.data if t.yaxis == "y4" and t.name == "analytical, stroke +y"][0]
    assert np.allclose(residual.y, -1.0)


def test_traces_figure_without_channels_says_so():
    fig = figures.traces_figure(pd.DataFrame({"rack_position": [0.0], "direction": [1]}), "GS-1")
    assert "records none of rack roll, yoke travel" in fig.layout.annotations[0].text


def test_forces_figure_draws_the_band_as_magnitudes():
    frame = run_frame()
    fig = figures.forces_figure({"rack_force": frame}, {"rack_force": (150.0, 350.0)})
    bands = sorted(shape.y0 for shape in fig.layout.shapes)
    assert bands == [-350.0, -150.0, 150.0, 350.0]
    assert_units_on_every_axis(fig)


def cmm_values() -> pd.DataFrame:
    rows = []
    for kind, unit, nominal, tol in (("HELIX_L", "deg", 26.0, 0.05), ("HELIX_R", "deg", 26.0, 0.05),
                                     ("PRESS_L", "deg", 20.0, 0.2), ("PRESS_R", "deg", 20.0, 0.2),
                                     ("PITCH", "um", 0.0, 12.0), ("OVERBALL", "mm", 24.05, 0.03)):
        for space in range(1, 6):
            value = nominal + (2 * tol if (kind == "PITCH" and space == 3) else 0.1 * tol * space)
            rows.append({"kind": kind, "space": space, "value": value, "nominal": nominal,
                         "lower_limit": nominal - tol, "upper_limit": nominal + tol, "unit": unit, "attribute": 0})
    return pd.DataFrame(rows)


def test_cmm_figure_has_six_panels_with_bands_and_marks_out_of_tolerance():
    fig = figures.cmm_figure(cmm_values(), "rack")
    assert len([t for t in fig.data if t.name == "measured − nominal"]) == 6
    pitch = [t for t in fig.data if t.name == "measured − nominal"][4]
    assert list(pitch.marker.color).count(figures.COLORS["fail"]) == 1
    assert_units_on_every_axis(fig)


def summary() -> pd.DataFrame:
    return pd.DataFrame({"serial": ["A", "B", "C"], "model_error_um": [1.0, 5.0, np.nan],
                         "yoke_clearance": ["pass", "fail", "unknown"], "rack_roll": ["pass", "pass", "pass"]})


def test_flag_counts_and_worst():
    fig = figures.flag_counts_figure(summary(), "night")
    counts = {t.name: list(t.x) for t in fig.data}
    assert counts == {"pass": [1, 3], "fail": [1, 0], "unknown": [1, 0]}
    assert_units_on_every_axis(fig)
    worst = figures.worst_figure(summary())
    assert list(worst.data[0].y) == ["B", "A"] and list(worst.data[0].customdata) == ["B", "A"]
    assert_units_on_every_axis(worst)
    # A night the compute stage has not predicted: every error None, the panel says so.
    unpredicted = figures.worst_figure(summary().assign(model_error_um=[None, None, None]))
    assert not unpredicted.data and "no gear set" in unpredicted.layout.annotations[0].text


@pytest.mark.parametrize("by", ["day", "station", "batch"])
def test_trend_figure(by):
    trend = pd.DataFrame({"group": ["x", None], "n": [3, 4], "yoke_pp_mean_um": [30.0, 40.0],
                          "yoke_pp_max_um": [50.0, 60.0], "roll_pp_mean_deg": [0.05, 0.06], "yoke_over": [0, 1],
                          "roll_over": [0, 0], "product": ["P", "P"]})
    fig = figures.trend_figure(trend, by, 100.0)
    assert list(fig.data[0].x) == ["x", "(none)"]
    assert_units_on_every_axis(fig)


def test_diagnose_figures():
    theta = np.linspace(0, 720, 2000)
    before, after = 5 * np.cos(np.radians(theta)), 0.1 * np.sin(theta)
    fig = figures.angle_figure(theta, before, after, {"before": (np.arange(5), np.zeros(5))}, "yoke_position")
    assert {t.name for t in fig.data} == {"residual before", "residual after", "synchronous average before"}
    assert max(fig.data[0].x) < 360
    assert_units_on_every_axis(fig)
    spectrum = figures.spectrum_figure({"before": (np.arange(50.0), np.ones(50))}, "yoke_position")
    assert max(spectrum.data[0].x) <= 20
    assert_units_on_every_axis(spectrum)
    error = figures.error_figure({"yoke": 3.9, "roll": 0.0015}, {"yoke": 0.8, "roll": 0.0015}, ["pinion_runout"])
    yoke = [t for t in error.data if t.xaxis == "x"]
    assert [t.y[0] for t in yoke] == [3.9, 0.8]
    assert_units_on_every_axis(error)


def test_population_and_ladder_figures():
    groups = [{"group": "EOL-1", "n_sets": 4, "effects": [{"effect": "pinion_runout", "missing_share": 0.25,
                                                          "missing_count": 1}]},
              {"group": "EOL-2", "n_sets": 4, "effects": [{"effect": "pinion_runout", "missing_share": 0.75,
                                                          "missing_count": 3}]}]
    fig = figures.population_figure(groups, "station")
    assert list(fig.data[0].y) == [25.0, 75.0]
    # The station missing the effect most often comes first, each bar says how many gear sets it holds.
    assert list(fig.layout.xaxis.categoryarray) == ["EOL-2 (n = 4)", "EOL-1 (n = 4)"]
    assert_units_on_every_axis(fig)
    errors = pd.DataFrame([(0, "analytical", "A", "yoke", 4.0), (1, "analytical + pinion_runout", "A", "yoke", 1.0),
                           (0, "analytical", "B", "yoke", 6.0), (1, "analytical + pinion_runout", "B", "yoke", 1.2)],
                          columns=["step", "model", "gear_set", "channel", "error"])
    ladder = figures.ladder_figure(errors)
    assert list(ladder.data[0].x) == ["analytical", "analytical + pinion_runout"]
    assert list(ladder.data[0].y) == [5.0, 1.1]
    assert_units_on_every_axis(ladder)


def test_statistics_figures():
    classes = pd.Series([6.0, 7.0, 7.0, 9.0, 12.0, np.nan])
    fig = figures.yield_figure(classes, 8)
    assert list(fig.data[0].x) == ["6", "7", "9", ">11", "unknown"]
    assert "50.0 %" in fig.layout.title.text
    assert_units_on_every_axis(fig)
    moments = pd.DataFrame({"kind": ["PITCH"], "unit": ["um"], "n": [100], "mean": [1.0], "mean_square": [5.0],
                            "lower": [-12.0], "upper": [12.0]})
    table = figures.capability_table(moments)
    assert table["std"].iloc[0] == pytest.approx(2.0)
    assert table["cp"].iloc[0] == pytest.approx(2.0) and table["cpk"].iloc[0] == pytest.approx(11 / 6)
    assert_units_on_every_axis(figures.capability_figure(table))


def test_versions_figure():
    table = pd.DataFrame({"version": ["analytical", "analytical+pinion_runout"], "runs": [8, 8],
                          "yoke_mean": [4.0, 1.0], "yoke_max": [6.0, 1.5], "roll_mean": [0.002, 0.002],
                          "roll_max": [0.003, 0.003], "force_mean": [np.nan, np.nan], "force_max": [np.nan, np.nan],
                          "torque_mean": [np.nan, np.nan], "torque_max": [np.nan, np.nan]})
    fig = figures.versions_figure(table)
    assert len(fig.data) == 4
    assert_units_on_every_axis(fig)


def test_figure_frame_round_trips_plotted_data_with_axis_titles():
    fig = figures.worst_figure(summary())
    frame = figures.figure_frame(fig.to_plotly_json())
    assert list(frame["y"]) == ["B", "A"] and list(frame["x"]) == [5.0, 1.0]
    assert frame["x_axis"].iloc[0].endswith("(µm)")
    # Plotly 6 sends numeric arrays typed ({"dtype", "bdata"}); the export decodes them.
    typed = go.Figure(go.Scatter(x=np.arange(3.0), y=np.arange(3.0) * 2)).to_plotly_json()
    import json

    import plotly.io as pio

    data = json.loads(pio.to_json(typed))
    assert list(figures.figure_frame(data)["y"]) == [0.0, 2.0, 4.0]


def test_empty_figure_says_why():
    assert figures.empty_figure("no data").layout.annotations[0].text == "no data"


def test_csv_export_heads_columns_with_words_and_units_and_rounds_to_the_resolution():
    from rackqc.dashboard.export import plotted_export, series_export

    frame = pd.DataFrame({"rack_position": [12.3456789], "direction": [1], "measured:yoke_position": [0.0132000001],
                          "analytical:rack_roll": [0.013200000000000003], "measured:pinion_torque": [1.23456789]})
    out = series_export(frame)
    assert list(out.columns) == ["rack position [mm]", "direction", "measured yoke travel [µm]",
                                 "analytical rack roll [deg]", "measured pinion torque [N·m]"]
    assert out.iloc[0].tolist() == [12.346, 1, 0.01, 0.0132, 1.2346]
    assert "0.013200000000000003" not in out.to_csv(index=False)
    plotted = plotted_export(pd.DataFrame({"trace": ["a", "b"], "x": ["GS-1", 0.1 + 0.2], "y": [1 / 3, 2.0],
                                           "x_axis": ["", ""], "y_axis": ["", ""]}))
    assert plotted["x"].tolist() == ["GS-1", 0.3] and plotted["y"].tolist() == [0.333333, 2.0]


def test_plant_words_and_units_come_from_the_one_table():
    from rackqc.domain.channels import compound_symbol, rounded, shown

    assert figures.label("HELIX_L") == "helix angle L (deg)" and figures.word("iso1328_grade") == "ISO 1328-1 class"
    assert figures.unit("um") == "µm" and figures.unit("yoke") == "µm" and figures.unit("N*m") == "N·m"
    assert compound_symbol("um/s") == "µm/s"
    assert shown(40.7815, 0.01) == "40.78" and shown(None, 0.1) == "—" and rounded(0.013200000000000003, 1e-4) == 0.0132


def test_a_serial_holding_html_is_plain_text_in_a_title():
    """Issue 16, item 8: a rack serial with <a href=...> became a live link in a plot title."""
    from rackqc.dashboard.figures import flag_totals_figure, plain_text

    hostile = "<a href='https://evil.example'>RK26-1</a> & <b>co</b>"
    counts = pd.DataFrame({"check_name": ["roll_pp"], "status": ["pass"], "n": [3]})
    fig = flag_totals_figure(counts, f"flags of {hostile}")
    assert "<a" not in fig.layout.title.text and "<b>" not in fig.layout.title.text
    assert fig.layout.title.text == "flags of " + plain_text(hostile)
    assert plain_text(hostile) == ("&lt;a href='https://evil.example'&gt;RK26-1&lt;/a&gt; &amp; "
                                   "&lt;b&gt;co&lt;/b&gt;")
