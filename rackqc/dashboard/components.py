"""Building blocks every page uses: a graph with its export buttons, messages, a page header."""

from __future__ import annotations

import json

from dash import Input, Output, State, clientside_callback, dcc, html

from rackqc.dashboard import ids
from rackqc.domain.channels import CHECKS, Quantity, shown
from rackqc.pipeline.quality.flags import Flag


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
            const also = %s === null || document.querySelector(%s) !== null;
            if ((drawn && also) || Date.now() - started > 5000) { done(value); } else { setTimeout(check, 30); }
        };
        check();
    });
}"""


def after_drawn(gate: str, graph_name: str, value: State, in_layout: bool = False,
                also_shown: str | None = None) -> None:
    """Copy ``value`` into the store ``gate`` once graph ``graph_name`` has been drawn (and, if
    given, an element matching the CSS selector ``also_shown`` is on the page); after 5 s anyway.

    Callbacks that listen to the gate start after the plot a page is for is on the screen,
    instead of competing with its drawing for the CPU (a page's first plot comes first).
    ``in_layout``: the page's layout already holds the figure (no callback sets it on the first
    view), so the gate also opens on the page's first drawing.
    """
    dom_id = json.dumps(ids.graph(graph_name), sort_keys=True, separators=(",", ":"))
    selector = json.dumps(also_shown)
    clientside_callback(_AFTER_DRAWN % (json.dumps(dom_id), selector, selector), Output(gate, "data"),
                        Input(ids.graph(graph_name), "figure"), value, State(gate, "data"),
                        prevent_initial_call=not in_layout)


# --- flags in words (every page shows a check the same way) ---------------------------------------

def _check(flag: Flag):
    return CHECKS.get(flag.check) or Quantity(flag.check, flag.check.replace("_", " "), flag.unit)


def flag_value(flag: Flag) -> str:
    """The checked value at its check's resolution: '48.2', '158.0 … 173.8', '9', or '—'."""
    resolution = _check(flag).resolution
    if flag.value is None:
        return "—"
    if isinstance(flag.value, tuple):
        return " … ".join(shown(v, resolution) for v in flag.value)
    return shown(flag.value, resolution)


def flag_limit(flag: Flag) -> str:
    """'≤ 100' or '150 … 350': the drawing's limit of the check."""
    lo, hi = flag.limit
    return f"≤ {hi:g}" if lo is None else f"{lo:g} … {hi:g}"


def flag_summary(flag: Flag) -> str:
    """'ISO 1328-1 class 9 (limit ≤ 8)', 'yoke travel peak-to-peak 112.3 µm (limit ≤ 100 µm)': one
    failing or unknown check in the plant's words, with its value against its limit."""
    check = _check(flag)
    unit = f" {check.symbol}" if check.symbol else ""
    value = f" {flag_value(flag)}{unit}" if flag.value is not None else ": unknown"
    return f"{check.label}{value} (limit {flag_limit(flag)}{unit})"


def serial_in_url(state_id: str) -> None:
    """Keep ``?serial=`` of the address bar the serial a page shows (``state_id``'s data["serial"]),
    so a reload or a shared link opens the same gear set; replaceState: no new page load."""
    clientside_callback(
        """function(state) {
            const serial = state && state.serial;
            if (!serial) { return window.dash_clientside.no_update; }
            const url = new URL(window.location.href);
            if (url.searchParams.get('serial') !== serial) {
                url.searchParams.set('serial', serial);
                window.history.replaceState(window.history.state, '', url.toString());
            }
            return window.dash_clientside.no_update;
        }""", Output(state_id + URL_SINK, "data"), Input(state_id, "data"), prevent_initial_call=True)


URL_SINK = "-url"


def url_sink(state_id: str) -> dcc.Store:
    """The (empty) output of :func:`serial_in_url`'s callback: put it in the page's layout."""
    return dcc.Store(id=state_id + URL_SINK)


#: The pages that show one gear set, and what each shows of it: the links between them.
GEAR_SET_PAGES = (("/", "Overview", "its row in the table"), ("/gear-set", "Gear set", "measured against predicted"),
                  ("/diagnose", "Diagnose", "which effect the model misses"),
                  ("/models", "Models", "each model version's error"))


def gear_set_links(serial: str, here: str) -> html.Div:
    """Links to the other pages for the same gear set (``here``: this page's path, left out)."""
    from urllib.parse import quote

    links = [dcc.Link(f"{name}: {what}", href=f"{path}?serial={quote(serial)}", className="gear-set-link",
                      id=f"link-{name.lower().replace(' ', '-')}")
             for path, name, what in GEAR_SET_PAGES if path != here]
    return html.Div([html.Span(f"{serial} on the other pages: "), *links], className="gear-set-links")
