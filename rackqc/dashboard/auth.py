"""Who may see the dashboard: nobody from outside the machine unless authentication is configured.

Two ways, checked on every request (pages, callbacks, assets):

- **basic auth** with users from a file, one ``name:hash`` a line (``#`` comments),
  the hash from werkzeug's ``generate_password_hash``; add a user with
  ``python -m rackqc.dashboard.auth USERS_FILE NAME`` (asks for the password);
- **a reverse proxy's header** (e.g. ``X-Forwarded-User`` set by an SSO proxy):
  a request without it is refused. Only safe when the proxy is the only way in
  and overwrites the header a client sends (docs/dashboard.md).

``check_bind`` refuses any address but loopback without one of them.

Basic auth is throttled (:class:`Throttle`): after a few failed sign-ins from one
address for one name, or many from one address, that address waits (HTTP 429,
``Retry-After``) and its passwords are not even checked. A name that is not in
the file costs as much time as a wrong password (a hash of a decoy is checked),
so names cannot be told apart by the response time.
"""

from __future__ import annotations

import getpass
import ipaddress
import secrets
import sys
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass, field
from pathlib import Path

from flask import Flask, Response, request
from werkzeug.security import check_password_hash, generate_password_hash

REALM = "rackqc"


class AuthRequired(RuntimeError):
    """The dashboard was asked to listen beyond this machine without authentication."""


@dataclass
class Throttle:
    """Failed sign-ins per (address, name) and per address in a sliding window; a lock-out when too many.

    Defaults: 5 failures for one name or 20 from one address within 15 min lock that
    address out for 5 min (for that name, or for all). A success clears its (address,
    name) count. In memory, per dashboard process (waitress runs one).
    """

    per_name: int = 5
    per_address: int = 20
    window_s: float = 900.0
    lockout_s: float = 300.0
    clock: object = time.monotonic
    _failures: dict = field(default_factory=lambda: defaultdict(deque), repr=False)
    _locked_until: dict = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def wait_s(self, address: str, name: str) -> float:
        """Seconds ``address`` must still wait before signing in as ``name`` (0: it may try)."""
        now = self.clock()
        with self._lock:
            until = max(self._locked_until.get((address, name), 0.0), self._locked_until.get(address, 0.0))
        return max(0.0, until - now)

    def failed(self, address: str, name: str) -> None:
        now = self.clock()
        with self._lock:
            for key, limit in (((address, name), self.per_name), (address, self.per_address)):
                times = self._failures[key]
                times.append(now)
                while times and times[0] < now - self.window_s:
                    times.popleft()
                if len(times) >= limit:
                    self._locked_until[key] = now + self.lockout_s
                    times.clear()

    def succeeded(self, address: str, name: str) -> None:
        with self._lock:
            self._failures.pop((address, name), None)


@dataclass(frozen=True)
class BasicAuth:
    users: dict[str, str]          # name -> password hash
    source: str = ""
    throttle: Throttle = field(default_factory=Throttle, compare=False)

    @classmethod
    def from_file(cls, path: str | Path) -> "BasicAuth":
        path = Path(path)
        users = {}
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            name, sep, hashed = line.partition(":")
            if not sep or not name or not hashed:
                raise ValueError(f"{path}:{number}: expected 'name:hash' (python -m rackqc.dashboard.auth {path} NAME)")
            users[name] = hashed
        if not users:
            raise ValueError(f"{path}: no users (add one with python -m rackqc.dashboard.auth {path} NAME)")
        return cls(users, str(path))

    def allows(self) -> bool:
        given = request.authorization
        if given is None or given.type != "basic":
            return False
        address, name = request.remote_addr or "", given.username or ""
        if self.throttle.wait_s(address, name) > 0:
            return False
        # An unknown name checks the decoy hash: the same work, the same time as a known one.
        ok = check_password_hash(self.users.get(name, self._decoy), given.password or "") and name in self.users
        (self.throttle.succeeded if ok else self.throttle.failed)(address, name)
        return ok

    @property
    def _decoy(self) -> str:
        return _decoy_hash(next(iter(self.users.values())))

    def refusal(self) -> Response:
        given = request.authorization
        wait = self.throttle.wait_s(request.remote_addr or "", (given.username or "") if given else "")
        if wait > 0:
            return Response("rackqc: too many failed sign-ins from this address; try again later.\n", 429,
                            {"Retry-After": str(int(wait) + 1)})
        return Response("rackqc: sign in with your dashboard user.\n", 401,
                        {"WWW-Authenticate": f'Basic realm="{REALM}", charset="UTF-8"'})


@dataclass(frozen=True)
class ProxyHeaderAuth:
    header: str = "X-Forwarded-User"

    def allows(self) -> bool:
        return bool(request.headers.get(self.header, "").strip())

    def refusal(self) -> Response:
        return Response(f"rackqc: this dashboard is served through the plant's sign-in proxy "
                        f"(no {self.header} header on this request).\n", 401)


Auth = BasicAuth | ProxyHeaderAuth

_DECOYS: dict[str, str] = {}


def _decoy_hash(model: str) -> str:
    """A hash of a random password made like ``model`` (same method and cost), once per method."""
    method = model.split("$", 1)[0]
    if method not in _DECOYS:
        _DECOYS[method] = generate_password_hash(secrets.token_hex(16), method=method)
    return _DECOYS[method]


def auth_from(users_file: str | Path | None = None, proxy_header: str | None = None) -> Auth | None:
    """The authentication the command line asked for (at most one kind), or None."""
    if users_file and proxy_header:
        raise ValueError("give either a users file or a proxy header, not both")
    if users_file:
        return BasicAuth.from_file(users_file)
    return ProxyHeaderAuth(proxy_header) if proxy_header else None


def install(server: Flask, auth: Auth) -> None:
    """Refuse every request that ``auth`` does not allow."""
    def guard():
        if not auth.allows():
            return auth.refusal()
        return None

    server.before_request(guard)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(host: str, auth: Auth | None) -> None:
    """Raise AuthRequired for an address other machines can reach when no authentication is set."""
    if auth is None and not is_loopback(host):
        raise AuthRequired(
            f"refusing to listen on {host} without authentication: anyone on the network could read the "
            "plant's data. Give --auth-file USERS (basic auth; add users with python -m rackqc.dashboard.auth USERS "
            "NAME) or --proxy-header X-Forwarded-User behind a sign-in proxy; see docs/dashboard.md.")


def add_user(path: str | Path, name: str, password: str) -> None:
    """Add or replace ``name`` in the users file, storing only a salted hash."""
    if not name or ":" in name:
        raise ValueError("a user name must be non-empty and without ':'")
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines() if path.exists() else []
    lines = [line for line in lines if line.partition(":")[0].strip() != name]
    lines.append(f"{name}:{generate_password_hash(password)}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    path.chmod(0o600)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m rackqc.dashboard.auth USERS_FILE NAME   (asks for the password)", file=sys.stderr)
        return 2
    password = getpass.getpass(f"password for {argv[1]}: ")
    if password != getpass.getpass("again: "):
        print("the two passwords differ", file=sys.stderr)
        return 1
    add_user(argv[0], argv[1], password)
    print(f"{argv[1]} added to {argv[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
