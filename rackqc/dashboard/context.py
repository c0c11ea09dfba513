"""How a callback reaches the app's store and caches: through the app, never a module global.

``create_app`` puts them in the Flask config; a background callback runs in a thread of the
server (rackqc.dashboard.cache.ThreadJobManager), inside Dash's app context. The warm-up thread
(:func:`keep_warm`) runs outside any request, so it is handed the app.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from typing import Callable

import dash

from rackqc.dashboard.cache import SessionCache
from rackqc.read.database import Store

log = logging.getLogger(__name__)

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
    return shared_state(store(), session_cache(), key, query)


def shared_state(over: Store, cache: SessionCache, key, query):
    """:func:`per_store_state` on a given store and cache (a thread outside any request has no app)."""
    from rackqc.read.queries import store_stamp

    with over.connect() as conn:
        return cache.get(None, ("store", key, store_stamp(conn)), lambda: query(conn))


#: What the pages open on, aggregated over the whole store: ``fn(store, state)`` functions that
#: call ``state(key, query)`` (:func:`shared_state` bound to the app's store and cache) with the
#: keys and queries their page's first view uses. Registered with :func:`warmed`.
#: By module and name: a page module imported again (a second app) replaces its own.
_WARM_UPS: dict[str, Callable[[Store, Callable], object]] = {}
#: Seconds between two looks at the store's stamp by :func:`keep_warm`.
WARM_EVERY_S = 60.0


def warmed(fn):
    """Register a page's warm-up (see :data:`_WARM_UPS`); returns ``fn``."""
    _WARM_UPS[f"{fn.__module__}.{fn.__qualname__}"] = fn
    return fn


def warm(app: dash.Dash) -> list[str]:
    """Compute every registered warm-up on the app's store now; the names of those that failed
    (a store without a stage's tables yet), each logged."""
    over, cache = app.server.config[STORE_KEY], app.server.config[CACHE_KEY]
    failed = []
    for name, fn in list(_WARM_UPS.items()):
        try:
            fn(over, functools.partial(shared_state, over, cache))
        except Exception:            # noqa: BLE001 (a warm-up only saves time; the page says what is wrong)
            log.warning("dashboard warm-up %s failed", name, exc_info=True)
            failed.append(name)
    return failed


def keep_warm(app: dash.Dash, every_s: float = WARM_EVERY_S) -> threading.Thread:
    """A daemon thread, at a lower priority than the requests, that runs :func:`warm` at start and
    whenever a stage has written since (the store's stamp changed): the morning's first visitor
    finds the night's totals, trend, errors per version and capability computed, not the 2-5 s
    each costs over a year of gear sets."""
    from rackqc.dashboard.cache import BACKGROUND_NICE, lower_thread_priority
    from rackqc.read.queries import store_stamp

    over = app.server.config[STORE_KEY]

    def run() -> None:
        lower_thread_priority(BACKGROUND_NICE)
        seen = None
        while True:
            try:
                with over.connect() as conn:
                    stamp = store_stamp(conn)
            except Exception:        # noqa: BLE001 (an unreachable store: the pages say so; look again later)
                stamp = None
            if stamp is not None and stamp != seen:
                warm(app)
                seen = stamp
            time.sleep(every_s)

    thread = threading.Thread(target=run, name="rackqc-warm-up", daemon=True)
    thread.start()
    return thread
