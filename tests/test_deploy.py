"""The deployment files (Dockerfile, deploy/compose.yaml) run real rackqc commands with valid options,
and the dashboard's command would pass the check that refuses 0.0.0.0 without authentication.

No container is started: the commands are parsed by rackqc's own command line (click, under typer)
with the container's paths replaced by real ones here, so an option renamed or a path argument
missing fails this test, not a deployment. docs/deploy.md says what was run by hand.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import click
import pytest
import typer
import yaml

from rackqc.cli import app
from rackqc.dashboard.auth import AuthRequired, add_user, auth_from, check_bind

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "deploy" / "compose.yaml").read_text(encoding="utf-8"))
DOCKERFILE = (ROOT / "Dockerfile").read_text(encoding="utf-8")


def dockerfile(instruction: str) -> list[str]:
    """Every argument of ``instruction`` lines (continuations joined)."""
    text = re.sub(r"\\\n\s*", " ", DOCKERFILE)
    return [line.split(None, 1)[1] for line in text.splitlines() if line.startswith(instruction + " ")]


def image_command() -> list[str]:
    return json.loads(dockerfile("CMD")[-1])


def commands() -> dict[str, list[str]]:
    """Service (or "image") -> the command it runs, compose's ${VAR...} filled in."""
    out = {"image": image_command()}
    for name, service in COMPOSE["services"].items():
        command = service.get("command", out["image"] if service.get("image") == "rackqc:latest" else None)
        if command is not None:
            command = shlex.split(command) if isinstance(command, str) else list(command)
            out[name] = [re.sub(r"\$\{[^}]*\}", "secret", part) for part in command]
    return out


@pytest.fixture
def here(tmp_path):
    """The container's paths, made real: the inbox, and a users file with one user."""
    (tmp_path / "inbox").mkdir()
    add_user(tmp_path / "users", "alice", "correct horse")
    return {"/inbox": str(tmp_path / "inbox"), "/run/secrets/rackqc-users": str(tmp_path / "users")}


def parse(argv: list[str], here: dict) -> click.Context:
    """rackqc's own parsing of ``argv`` (a real sub-command, known options, valid values)."""
    group = typer.main.get_command(app)
    parent = click.Context(group, info_name="rackqc")
    command = group.get_command(parent, argv[1])
    assert command is not None, f"rackqc has no command {argv[1]!r}"
    return command.make_context(argv[1], [here.get(a, a) for a in argv[2:]], parent=parent)


def rackqc_commands() -> dict[str, list[str]]:
    return {k: c for k, c in commands().items() if c[0] == "rackqc"}


def test_every_service_runs_the_image_or_postgres():
    for name, service in COMPOSE["services"].items():
        assert service["image"] in ("rackqc:latest", "postgres:16"), name
    assert {"postgres", "scheduler", "worker", "nightly", "dashboard"} <= set(COMPOSE["services"])


@pytest.mark.parametrize("service", sorted(rackqc_commands()))
def test_rackqc_commands_are_real_commands_with_valid_options(service, here):
    ctx = parse(rackqc_commands()[service], here)
    assert ctx.params  # parsed into the command's own parameters


def test_the_nightly_job_runs_on_postgresql_and_the_dask_cluster(here):
    ctx = parse(commands()["nightly"], here)
    assert str(ctx.params["inbox"]) == here["/inbox"]
    assert ctx.params["db"].startswith("postgresql+psycopg://") and "@postgres:5432/" in ctx.params["db"]
    assert ctx.params["dask"] == "tcp://scheduler:8786"
    assert commands()["worker"][:3] == ["dask", "worker", "tcp://scheduler:8786"]
    assert commands()["scheduler"][:4] == ["dask", "scheduler", "--port", "8786"]


def test_the_dashboard_command_passes_the_bind_check_and_would_fail_without_auth(here):
    assert commands()["dashboard"] == image_command()
    params = parse(image_command(), here).params
    assert params["host"] == "0.0.0.0"
    check_bind(params["host"], auth_from(params["auth_file"], params["proxy_header"]))   # what serve calls
    with pytest.raises(AuthRequired):
        check_bind(params["host"], auth_from(None, params["proxy_header"]))
    secret = COMPOSE["services"]["dashboard"]["secrets"][0]
    assert Path(image_command()[image_command().index("--auth-file") + 1]) == Path("/run/secrets") / secret


def test_the_image_installs_the_package_as_the_readme_does():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    install = "python3 -m venv .venv && .venv/bin/pip install"
    assert f"{install} -e ." in readme
    assert any(run.startswith(f"{install} --no-cache-dir -e .") for run in dockerfile("RUN"))
    # The users file and the database password stay out of the image.
    ignored = (ROOT / ".dockerignore").read_text(encoding="utf-8").split()
    assert {"deploy/users", "deploy/.env"} <= set(ignored)
