"""The rackqc dashboard: ``create_app(settings)`` builds it, ``serve(...)`` runs it.

Dash pages (``rackqc/dashboard/pages``, one file and its callbacks per page) over the
store, opened read-only; server-side caches and background callbacks on disk
(diskcache) under ``cache_dir``. ``serve`` binds 127.0.0.1 unless authentication
is configured (rackqc.dashboard.auth).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import dash
import waitress
from dash import MATCH, Input, Output, State, dcc, html

from rackqc.config import Settings
from rackqc.dashboard import ids
from rackqc.dashboard.auth import Auth, check_bind, install
from rackqc.dashboard.cache import SessionCache, background_manager
from rackqc.dashboard.context import CACHE_KEY, STORE_KEY, keep_warm
from rackqc.dashboard.export import csv_download
from rackqc.dashboard.security import install_headers, refuse_malformed_callbacks
from rackqc.read.database import Store

PAGES = Path(__file__).resolve().parent / "pages"

_NEW_SESSION = """
function(_path, current) {
    if (current) { return window.dash_clientside.no_update; }
    // randomUUID needs a secure context; plain http on a plant network may not be one.
    return (window.crypto && crypto.randomUUID) ? crypto.randomUUID()
        : Date.now().toString(36) + Math.random().toString(36).slice(2);
}
"""

_PNG = """
function(n, id) {
    if (!n) { return window.dash_clientside.no_update; }
    const holder = document.getElementById(JSON.stringify({graph: id.graph, type: "graph"}));
    const plot = holder && holder.querySelector(".js-plotly-plot");
    if (plot) { Plotly.downloadImage(plot, {format: "png", filename: "rackqc-" + id.graph, scale: 2}); }
    return window.dash_clientside.no_update;
}
"""


def create_app(settings: Settings, auth: Auth | None = None, cache_dir: str | Path | None = None) -> dash.Dash:
    """The Dash app over the store of ``settings`` (never migrated or written from here)."""
    cache_dir = Path(cache_dir) if cache_dir else Path(tempfile.mkdtemp(prefix="rackqc-dashboard-"))
    app = dash.Dash(__name__, use_pages=True, pages_folder=str(PAGES), title="rackqc",
                    background_callback_manager=background_manager(cache_dir),
                    suppress_callback_exceptions=True)
    store = Store(settings)
    app.server.config[STORE_KEY] = store
    app.server.config[CACHE_KEY] = SessionCache(cache_dir)
    install_headers(app.server)
    refuse_malformed_callbacks(app.server)
    if auth is not None:
        install(app.server, auth)
    app.layout = lambda: _shell(store)
    app.clientside_callback(_NEW_SESSION, Output(ids.SESSION, "data"), Input(ids.URL, "pathname"),
                            State(ids.SESSION, "data"))
    app.clientside_callback(_PNG, Output({"type": ids.PNG_BUTTON, "graph": MATCH}, "title"),
                            Input({"type": ids.PNG_BUTTON, "graph": MATCH}, "n_clicks"),
                            State({"type": ids.PNG_BUTTON, "graph": MATCH}, "id"), prevent_initial_call=True)
    app.callback(Output({"type": ids.CSV_DOWNLOAD, "graph": MATCH}, "data"),
                 Input({"type": ids.CSV_BUTTON, "graph": MATCH}, "n_clicks"),
                 State(ids.graph_match(), "figure"), State(ids.SESSION, "data"),
                 prevent_initial_call=True)(csv_download)
    return app


def _shell(store: Store) -> html.Div:
    nav = [dcc.Link(page["name"], href=page["relative_path"], className="nav-link")
           for page in dash.page_registry.values()]
    missing = store.missing_tables()
    status = html.Div(
        f"The store ({store.describe()}) has no {', '.join(missing)} yet: run `rackqc nightly INBOX` "
        "(or `rackqc demo`) first." if missing else "", id=ids.STORE_STATUS,
        className="message message-warning" if missing else "")
    return html.Div([
        dcc.Location(id=ids.URL, refresh="callback-nav"),
        dcc.Store(id=ids.SESSION, storage_type="session"),
        html.Header([html.Span("rackqc", className="brand"),
                     html.Span("steering-gear quality: measured vs model", className="tagline"),
                     html.Nav(nav)], className="topbar"),
        status,
        html.Main(dash.page_container, className="content"),
    ])


def serve(data: str | Path | None = None, host: str = "127.0.0.1", port: int = 8050, db: str | None = None,
          auth: Auth | None = None) -> None:
    """Run the dashboard; refuses a non-loopback ``host`` without ``auth`` (AuthRequired)."""
    check_bind(host, auth)
    settings = Settings.load(data_dir=data, db=db)
    app = create_app(settings, auth)
    keep_warm(app)
    print(f"rackqc dashboard on http://{host}:{port}/ over {app.server.config[STORE_KEY].describe()}", flush=True)
    # waitress, not Flask's development server: several engineers at once, and no debugger to reach.
    waitress.serve(app.server, host=host, port=port, threads=8, ident="rackqc")
