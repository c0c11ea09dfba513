"""The dashboard ships plotly.js's basic bundle (scatter, bar, pie) instead of the full one:
it must be the plotly.js the installed plotly writes figures for, and hold every trace type drawn."""

from __future__ import annotations

import re
from pathlib import Path

import plotly.graph_objects as go
from plotly.basedatatypes import BaseTraceType
from plotly.offline import get_plotlyjs_version

from rackqc import dashboard

BUNDLE = Path(dashboard.__file__).parent / "assets" / "plotly-basic.min.js"
BASIC_TRACES = {"scatter", "bar", "pie"}


def test_the_bundle_is_the_plotly_js_of_the_installed_plotly():
    header = BUNDLE.read_text(encoding="utf-8")[:300]
    assert re.search(r"plotly\.js \(basic - minified\) v(\S+)", header).group(1) == get_plotlyjs_version()


def test_every_trace_type_the_dashboard_draws_is_in_the_bundle():
    source = "\n".join(p.read_text(encoding="utf-8") for p in Path(dashboard.__file__).parent.rglob("*.py"))
    classes = {getattr(go, name) for name in re.findall(r"\bgo\.([A-Z]\w+)\(", source)}
    drawn = {cls().type for cls in classes if issubclass(cls, BaseTraceType)}
    assert drawn and drawn <= BASIC_TRACES
