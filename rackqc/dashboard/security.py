"""HTTP headers that keep the dashboard's pages from being framed, sniffed or fed foreign scripts.

Installed on every response (pages, callbacks, assets). The content security policy
allows only the dashboard's own origin: its scripts and styles are served from
``/assets`` and Dash's own routes; Dash writes its start-up and clientside
callbacks inline and plotly evaluates generated code, hence ``'unsafe-inline'`` and
``'unsafe-eval'`` for scripts (still no script from any other origin); exported
PNGs are ``data:``/``blob:`` images.
"""

from __future__ import annotations

from flask import Flask, Response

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
