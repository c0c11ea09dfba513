"""Where the data goes: arguments over environment over rackqc.toml over defaults."""

from __future__ import annotations

import pytest
from sqlalchemy.engine import make_url

from rackqc.config import Settings
from rackqc.db.engine import make_engine


@pytest.fixture(autouse=True)
def clean_env(monkeypatch, tmp_path):
    monkeypatch.delenv("RACKQC_DATA", raising=False)
    monkeypatch.delenv("RACKQC_DB", raising=False)
    monkeypatch.chdir(tmp_path)


def test_defaults_are_a_folder_in_the_current_directory(tmp_path):
    s = Settings.load()
    assert s.data_dir == tmp_path / "rackqc-data"
    assert s.db_url == f"sqlite:///{tmp_path / 'rackqc-data' / 'rackqc.sqlite'}"
    assert s.series_root == tmp_path / "rackqc-data" / "series"
    assert s.archive_dir == tmp_path / "rackqc-data" / "archive"
    assert s.quarantine_dir == tmp_path / "rackqc-data" / "quarantine"


def test_environment_overrides_defaults(monkeypatch, tmp_path):
    monkeypatch.setenv("RACKQC_DATA", str(tmp_path / "plant"))
    assert Settings.load().db_url == f"sqlite:///{tmp_path / 'plant' / 'rackqc.sqlite'}"
    monkeypatch.setenv("RACKQC_DB", "postgresql+psycopg://u:p@db/rackqc")
    s = Settings.load()
    assert (s.data_dir, s.db_url) == (tmp_path / "plant", "postgresql+psycopg://u:p@db/rackqc")


def test_config_file_sits_below_environment_and_arguments(monkeypatch, tmp_path):
    (tmp_path / "rackqc.toml").write_text('data_dir = "from-file"\ndb = "sqlite:////srv/file.sqlite"\n')
    s = Settings.load()
    assert (s.data_dir, s.db_url) == (tmp_path / "from-file", "sqlite:////srv/file.sqlite")

    monkeypatch.setenv("RACKQC_DATA", str(tmp_path / "from-env"))
    assert Settings.load().data_dir == tmp_path / "from-env"

    s = Settings.load(data_dir=tmp_path / "from-flag", db="sqlite:////srv/flag.sqlite")
    assert (s.data_dir, s.db_url) == (tmp_path / "from-flag", "sqlite:////srv/flag.sqlite")


def test_a_misspelt_config_key_is_an_error(tmp_path):
    (tmp_path / "rackqc.toml").write_text('data-dir = "x"\n')
    with pytest.raises(ValueError, match="data-dir"):
        Settings.load()


def test_settings_are_frozen():
    with pytest.raises(AttributeError):
        Settings.load().db_url = "sqlite://"


def test_make_engine_creates_the_default_sqlite_file_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("RACKQC_DATA", str(tmp_path / "new" / "data"))
    engine = make_engine()
    with engine.connect():
        pass
    engine.dispose()
    assert (tmp_path / "new" / "data" / "rackqc.sqlite").is_file()


def test_make_engine_prefers_its_argument_and_psycopg(monkeypatch):
    monkeypatch.setenv("RACKQC_DB", "sqlite:////nowhere/env.sqlite")
    engine = make_engine("postgresql://u:p@localhost:1/x")   # no connection is made
    assert make_url(engine.url).drivername == "postgresql+psycopg"
    engine.dispose()
