"""Every everyday mistake at the command line ends in a cause and a fix, with its exit status
(README.md, "Exit status"), and never a traceback: run through the console entry point."""

from __future__ import annotations

import os
import socket
import textwrap

import pytest
from cli.conftest import rackqc
from conftest import _fresh_pg_database
from sqlalchemy import text

from rackqc.db.engine import make_engine, upgrade


def told(ran, code: int, *words: str) -> None:
    """``ran`` ended with ``code`` in one or two plain lines (cause, then fix) holding ``words``."""
    assert "Traceback" not in ran.err + ran.out, ran.err
    assert ran.code == code, ran.err
    assert 1 <= len(ran.messages) <= 2, ran.messages
    assert ran.messages[0].startswith("error:"), ran.messages
    for word in words:
        assert word in ran.err, (word, ran.err)


def test_a_typo_in_hidden_names_the_closest_effect(tmp_path):
    ran = rackqc("sample-data", str(tmp_path / "p"), "--sets", "1", "--hidden", "pinion_runnout")
    told(ran, 2, "pinion_runnout", "did you mean 'pinion_runout'", "fix:")
    assert not (tmp_path / "p" / "inbox").exists()


def test_an_unknown_option_value_is_a_usage_mistake(demo_store):
    told(rackqc("diagnose", "--serial", "GS26-00001", "--model", "multibodi", "--data", str(demo_store)),
         2, "'multibodi' is not one of", "rackqc diagnose --help")
    told(rackqc("compute", "--workers", "0", "--data", str(demo_store)), 2, "--workers")


def test_an_existing_sample_data_folder_needs_overwrite(tmp_path):
    out = tmp_path / "plant"
    assert rackqc("sample-data", str(out), "--sets", "1").code == 0
    told(rackqc("sample-data", str(out), "--sets", "1"), 2, "already holds files", "--overwrite")
    again = rackqc("sample-data", str(out), "--sets", "2", "--seed", "3", "--overwrite")
    assert again.code == 0, again.err
    assert "wrote 2 gear sets" in again.err


@pytest.fixture
def busy_port():
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        yield listener.getsockname()[1]


def test_a_busy_port_is_named_before_anything_is_served(busy_port, demo_store, tmp_path):
    serve = rackqc("serve", "--port", str(busy_port), "--data", str(demo_store))
    told(serve, 2, f"port {busy_port}", "--port")
    assert "dashboard on" not in serve.out
    demo = rackqc("demo", "--port", str(busy_port), "--data", str(tmp_path / "d"), cwd=tmp_path)
    told(demo, 2, f"port {busy_port}")
    assert not (tmp_path / "d").exists(), "the demo checks the port before its night"


def test_an_unreachable_database_names_the_store_not_its_password(demo_store):
    with socket.socket() as free:            # a port nobody listens on
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    ran = rackqc("models", "--db", f"postgresql+psycopg://plant:secret@127.0.0.1:{port}/rackqc")
    told(ran, 5, "cannot reach", f"127.0.0.1:{port}", "--db")
    assert "secret" not in ran.err


def test_a_data_folder_without_a_store_is_left_as_it_was(tmp_path):
    told(rackqc("diagnose", "--serial", "GS26-00001", "--data", str(tmp_path / "typo")), 5, "no store in",
         "--data")
    told(rackqc("list", "--data", str(tmp_path / "typo")), 5, "no store in")
    assert not (tmp_path / "typo").exists()


def test_an_unknown_serial_points_to_rackqc_list(demo_store):
    told(rackqc("diagnose", "--serial", "GS99-00000", "--data", str(demo_store)), 2, "GS99-00000",
         "rackqc list")
    told(rackqc("export", "GS99-00000", "--out", "x", "--data", str(demo_store)), 2, "GS99-00000")


@pytest.mark.postgres
def test_a_read_only_database_stops_ingest_with_exit_5(tmp_path, demo_store):
    if not os.environ.get("RACKQC_TEST_PG_URL"):
        pytest.skip("RACKQC_TEST_PG_URL is not set")
    for url in _fresh_pg_database():
        engine = make_engine(url)
        upgrade(engine)
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            conn.execute(text(f'ALTER DATABASE "{engine.url.database}" SET default_transaction_read_only = on'))
        engine.dispose()
        inbox = tmp_path / "inbox"
        inbox.mkdir()
        (inbox / "rp.toml").write_bytes(next((demo_store / "archive").rglob("*.toml")).read_bytes())
        ran = rackqc("ingest", str(inbox), "--data", str(tmp_path / "data"), "--db", url)
        assert "Traceback" not in ran.err and ran.code == 5, ran.err
        assert "read-only" in ran.err and (inbox / "rp.toml").exists()


def test_a_broken_plugin_warns_with_a_fix_and_the_others_still_work(tmp_path, demo_store):
    plugin = tmp_path / "my_effect.py"
    plugin.write_text("import not_a_module_anywhere\n", encoding="utf-8")
    ran = rackqc("effects", "list", "--plugins", str(plugin))
    assert ran.code == 0 and "Traceback" not in ran.err
    assert ran.messages == [
        f"warning: rackqc effect plug-in {plugin}: failed to import: ModuleNotFoundError: "
        "No module named 'not_a_module_anywhere'",
        "fix: correct the file, or leave it out of --plugins and RACKQC_PLUGINS; the other effects are used"]
    assert "pinion_runout" in ran.out
    syntax = tmp_path / "typo_effect.py"
    syntax.write_text(textwrap.dedent("def contribution(:\n"), encoding="utf-8")
    ran = rackqc("diagnose", "--serial", "GS26-00001", "--plugins", str(syntax), "--data", str(demo_store))
    assert ran.code == 0 and "Traceback" not in ran.err and "typo_effect.py" in ran.messages[0]
