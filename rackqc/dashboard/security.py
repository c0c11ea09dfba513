"""HTTP headers that keep the dashboard's pages from being framed, sniffed or fed foreign scripts.

Installed on every response (pages, callbacks, assets). The content security policy
allows only the dashboard's own origin: its scripts and styles are served from
``/assets`` and Dash's own routes; Dash writes its start-up and clientside
callbacks inline and plotly evaluates generated code, hence ``'unsafe-inline'`` and
``'unsafe-eval'`` for scripts (still no script from any other origin); exported
PNGs are ``data:``/``blob:`` images.
"""

from __future__ import annotations

from flask import Flask, Response, request

CONTENT_SECURITY_POLICY = "; ".join((
    "default-src 'self'",
    "script-src 'self' 'unsafe-inline' 'unsafe-eval'",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "font-src 'self' data:",
    "connect-src 'self'",
    "object-src 'none'",
    "base-uri 'self'",
    "form-action 'self'",
    "frame-ancestors 'none'",
))

HEADERS = {
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Frame-Options": "DENY",                      # browsers without frame-ancestors
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "Cross-Origin-Opener-Policy": "same-origin",
}


def install_headers(server: Flask) -> None:
    """Add :data:`HEADERS` to every response the server sends (an existing value is kept)."""
    def add(response: Response) -> Response:
        for name, value in HEADERS.items():
            response.headers.setdefault(name, value)
        return response

    server.after_request(add)


#: Dash's callback route (under the app's URL prefix).
CALLBACK_ROUTE = "_dash-update-component"


def malformed_callback(body) -> str | None:
    """What is wrong with a callback request's JSON body, or None if it has the shape Dash sends:
    an object with ``output`` (text) and ``inputs`` and, if given, ``state`` and ``changedPropIds``
    (lists; each input and state an object naming its ``id`` and ``property``, or a list of them
    for a pattern-matching one)."""
    if not isinstance(body, dict):
        return "the body is not a JSON object"
    if not isinstance(body.get("output"), str):
        return "'output' is missing or not text"
    for key in ("inputs", "state", "changedPropIds"):
        if key in body and not isinstance(body[key], list):
            return f"'{key}' is not a list"
    for key in ("inputs", "state"):
        for item in body.get(key, ()):
            # A pattern-matching input (ALL, MATCH) is a list of such entries.
            for entry in item if isinstance(item, list) else [item]:
                if not isinstance(entry, dict) or "id" not in entry or "property" not in entry:
                    return f"an entry of '{key}' does not name its 'id' and 'property'"
    if "inputs" not in body:
        return "'inputs' is missing"
    return None


def refuse_malformed_callbacks(server: Flask) -> None:
    """Answer a callback request whose body Dash could not have sent with 400 and one plain line,
    before Dash reads it: a hand-made or truncated request is the client's mistake, not a server
    error, and must not reach a callback (where it became a bare HTTP 500)."""
    def check():
        if request.method != "POST" or not request.path.endswith(CALLBACK_ROUTE):
            return None
        problem = malformed_callback(request.get_json(silent=True))
        if problem is None:
            return None
        return Response(f"malformed callback request: {problem}\n", status=400, mimetype="text/plain")

    server.before_request(check)
