"""Building blocks every page uses: a graph with its export buttons, messages, a page header."""

from __future__ import annotations

import json

from dash import Input, Output, State, clientside_callback, dcc, html

from rackqc.dashboard import ids


def graph_config(name: str) -> dict:
    # The toolbar's camera exports PNG too, at twice the screen resolution for reports.
    return {"displaylogo": False, "toImageButtonOptions": {"format": "png", "filename": f"rackqc-{name}", "scale": 2}}


def graph_card(name: str, figure=None, caption: str = "") -> html.Div:
    """A graph with "PNG" and "CSV" buttons above it (the CSV holds the plotted data, or for
    downsampled series the full-resolution data the server kept)."""
    buttons = html.Div([
        html.Button("PNG", id={"type": ids.PNG_BUTTON, "graph": name}, className="export-button",
                    title="Download this plot as a PNG image"),
        html.Button("CSV", id={"type": ids.CSV_BUTTON, "graph": name}, className="export-button",
                    title="Download the data of this plot as CSV"),
        dcc.Download(id={"type": ids.CSV_DOWNLOAD, "graph": name}),
    ], className="export-bar")
    graph = dcc.Graph(id=ids.graph(name), figure=figure or {}, config=graph_config(name))
    # The plot stays visible (dimmed) while a slower callback adds traces to it.
    loading = dcc.Loading(graph, type="circle", delay_show=250, overlay_style={"visibility": "visible",
                                                                                "opacity": 0.6})
    return html.Div([buttons, loading,
                     html.Div(caption, className="caption") if caption else None], className="card")


def message(text: str, kind: str = "info") -> html.Div:
    """A visible message: kind "info", "warning" or "error" (style in assets/rackqc.css)."""
    return html.Div(text, className=f"message message-{kind}", role="alert" if kind == "error" else "status")


def page_header(title: str, what: str) -> html.Div:
    """Title and one sentence of what the page is for, so nobody has to be told."""
    return html.Div([html.H2(title), html.P(what, className="lead")], className="page-header")


_AFTER_DRAWN = """function(figure, value, passed) {
    // A redraw of the same thing (a zoom) passes nothing on: only a new value opens the gate.
    if (JSON.stringify(value) === JSON.stringify(passed)) { return window.dash_clientside.no_update; }
    const started = Date.now();
    return new Promise(done => {
        const check = () => {
            const holder = document.getElementById(%s);
            const plot = holder && holder.querySelector('.js-plotly-plot');
            const drawn = plot && plot._fullLayout && !holder.classList.contains('dash-graph--pending');
            if (drawn || Date.now() - started > 5000) { done(value); } else { setTimeout(check, 30); }
        };
        check();
    });
}"""


def after_drawn(gate: str, graph_name: str, value: State) -> None:
    """Copy ``value`` into the store ``gate`` once graph ``graph_name`` has been drawn.

    Callbacks that listen to the gate start after the plot a page is for is on the screen,
    instead of competing with its drawing for the CPU (a page's first plot comes first).
    """
    dom_id = json.dumps(ids.graph(graph_name), sort_keys=True, separators=(",", ":"))
    clientside_callback(_AFTER_DRAWN % json.dumps(dom_id), Output(gate, "data"),
                        Input(ids.graph(graph_name), "figure"), value, State(gate, "data"),
                        prevent_initial_call=True)
