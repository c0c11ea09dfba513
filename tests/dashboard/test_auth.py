"""Who may see the dashboard: loopback without authentication, anything else only with it."""

from __future__ import annotations

import base64

import pytest
from typer.testing import CliRunner

from rackqc.cli import app as cli
from rackqc.dashboard.auth import AuthRequired, BasicAuth, ProxyHeaderAuth, add_user, auth_from, check_bind


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1", "127.0.0.2"])
def test_loopback_needs_no_authentication(host):
    check_bind(host, None)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "plant-server"])
def test_any_other_address_refuses_to_start_without_authentication(host):
    with pytest.raises(AuthRequired, match="refusing to listen"):
        check_bind(host, None)
    check_bind(host, ProxyHeaderAuth())


def test_serve_command_refuses_0000_without_auth(tmp_path):
    result = CliRunner().invoke(cli, ["serve", "--host", "0.0.0.0", "--data", str(tmp_path)])
    assert result.exit_code == 2
    assert "refusing to listen on 0.0.0.0" in result.output


def test_users_file_keeps_only_hashes(tmp_path):
    users = tmp_path / "users"
    add_user(users, "alice", "s3cret")
    add_user(users, "bob", "other")
    add_user(users, "alice", "new")
    text = users.read_text()
    assert "s3cret" not in text and "new" not in text and text.count("alice:") == 1
    assert set(BasicAuth.from_file(users).users) == {"alice", "bob"}
    users.write_text("# nobody\n")
    with pytest.raises(ValueError, match="no users"):
        BasicAuth.from_file(users)
    with pytest.raises(ValueError, match="either"):
        auth_from(users, "X-Forwarded-User")


def _basic(user: str, password: str) -> dict:
    return {"Authorization": "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()}


@pytest.fixture
def app_with(plant_store, tmp_path):
    from rackqc.config import Settings
    from rackqc.dashboard.app import create_app

    def make(auth):
        app = create_app(Settings.load(data_dir=plant_store), auth=auth, cache_dir=tmp_path / "cache")
        return app.server.test_client()

    return make


def test_basic_auth_guards_pages_callbacks_and_assets(app_with, tmp_path):
    users = tmp_path / "users"
    add_user(users, "alice", "s3cret")
    client = app_with(BasicAuth.from_file(users))
    for path in ("/", "/gear-set", "/_dash-layout", "/_dash-dependencies", "/assets/rackqc.css"):
        refused = client.get(path)
        assert refused.status_code == 401 and "Basic" in refused.headers["WWW-Authenticate"]
        assert client.get(path, headers=_basic("alice", "wrong")).status_code == 401
        # Refused; the 5th failure for one name locks it out from this address (429, Throttle).
        assert client.get(path, headers=_basic("mallory", "s3cret")).status_code in (401, 429)
        assert client.get(path, headers=_basic("alice", "s3cret")).status_code == 200


def test_proxy_header_auth(app_with):
    client = app_with(ProxyHeaderAuth("X-Forwarded-User"))
    assert client.get("/").status_code == 401
    assert client.get("/", headers={"X-Forwarded-User": " "}).status_code == 401
    assert client.get("/", headers={"X-Forwarded-User": "alice"}).status_code == 200


# --- issue 16, item 8: the dashboard under attack -------------------------------------------------

def test_failed_sign_ins_lock_the_address_out_and_a_locked_out_password_is_not_even_checked(app_with, tmp_path):
    from rackqc.dashboard.auth import Throttle

    users = tmp_path / "users"
    add_user(users, "alice", "s3cret")
    now = [1000.0]
    auth = BasicAuth(BasicAuth.from_file(users).users, throttle=Throttle(clock=lambda: now[0]))
    client = app_with(auth)
    for _ in range(4):
        assert client.get("/", headers=_basic("alice", "guess")).status_code == 401
    locked = client.get("/", headers=_basic("alice", "guess"))             # the 5th failure locks
    assert locked.status_code == 429 and 0 < int(locked.headers["Retry-After"]) <= 301
    assert client.get("/", headers=_basic("alice", "s3cret")).status_code == 429   # even the right password
    now[0] += 301
    assert client.get("/", headers=_basic("alice", "s3cret")).status_code == 200   # the lock-out ends
    # Many names from one address lock the address out for every name.
    for i in range(20):
        client.get("/", headers=_basic(f"user{i}", "guess"))
    assert client.get("/", headers=_basic("alice", "s3cret")).status_code == 429


def test_a_success_clears_the_failures_of_that_name(tmp_path):
    from rackqc.dashboard.auth import Throttle

    throttle = Throttle()
    for _ in range(10):
        throttle.failed("10.0.0.1", "alice")
        throttle.succeeded("10.0.0.1", "alice")
    assert throttle.wait_s("10.0.0.1", "alice") == 0
    assert throttle.wait_s("10.0.0.2", "alice") == 0        # another address is not locked out


def test_an_unknown_name_costs_the_same_hash_check_as_a_known_one(app_with, tmp_path, monkeypatch):
    """The response time told names apart (5 ms unknown, 250 ms known): now both check one hash
    of the same method and cost. Checked by what is computed, not by timing (docs/performance.md)."""
    import rackqc.dashboard.auth as auth_module

    users = tmp_path / "users"
    add_user(users, "alice", "s3cret")
    checked = []
    real = auth_module.check_password_hash
    monkeypatch.setattr(auth_module, "check_password_hash",
                        lambda hashed, password: checked.append(hashed.split("$", 1)[0]) or real(hashed, password))
    client = app_with(BasicAuth.from_file(users))
    assert client.get("/", headers=_basic("alice", "wrong")).status_code == 401
    assert client.get("/", headers=_basic("mallory", "wrong")).status_code == 401
    stored_method = users.read_text().split(":", 1)[1].split("$", 1)[0]
    assert checked == [stored_method, stored_method]


def test_every_response_carries_the_security_headers(app_with):
    client = app_with(None)
    for path in ("/", "/_dash-layout", "/assets/rackqc.css"):
        headers = client.get(path).headers
        assert headers["X-Frame-Options"] == "DENY" and headers["X-Content-Type-Options"] == "nosniff"
        assert "frame-ancestors 'none'" in headers["Content-Security-Policy"]
        assert "default-src 'self'" in headers["Content-Security-Policy"]


@pytest.mark.parametrize("body", [b"not json", b"[1, 2]", b'{"inputs": []}', b'{"output": "x.children", "inputs": 3}',
                                  b'{"output": "x.children", "inputs": [{"value": 1}]}',
                                  b'{"output": "x.children", "inputs": [], "state": {"a": 1}}'])
def test_a_malformed_callback_request_is_a_400_with_one_plain_line_not_a_500(app_with, body):
    # Issue 16, item 8: hand-made callback bodies reached Dash and came back as bare HTTP 500s.
    answer = app_with(None).post("/_dash-update-component", data=body, content_type="application/json")
    assert answer.status_code == 400
    text = answer.get_data(as_text=True)
    assert text.startswith("malformed callback request: ") and text.count("\n") == 1 and "Traceback" not in text
    assert answer.headers["X-Frame-Options"] == "DENY"
