"""How a callback reaches the app's store and caches: through the app, never a module global.

``create_app`` puts them in the Flask config; a background callback runs in a forked
process, where ``dash.get_app()`` still finds the app it was forked from.
"""

from __future__ import annotations

import dash

from rackqc.dashboard.cache import SessionCache
from rackqc.read.database import Store

STORE_KEY = "RACKQC_STORE"
CACHE_KEY = "RACKQC_SESSION_CACHE"


def store() -> Store:
    return dash.get_app().server.config[STORE_KEY]


def session_cache() -> SessionCache:
    return dash.get_app().server.config[CACHE_KEY]


def gear_set_view(session: str | None, serial: str):
    """The gear set ``serial`` for this session, loaded once (raises gearset.NotInStore)."""
    from rackqc.read.gearset import load_gear_set

    return session_cache().get(session, ("view", serial), lambda: load_gear_set(store(), serial))


def per_store_state(key, query):
    """``query(conn)`` once for the store's present content, shared by every session: an aggregate
    over the whole store (totals, trends, errors per version) changes only when a stage writes
    (rackqc.read.queries.store_stamp), so a fresh session reads it from the disk cache."""
    from rackqc.read.queries import store_stamp

    with store().connect() as conn:
        return session_cache().get(None, ("store", key, store_stamp(conn)), lambda: query(conn))
