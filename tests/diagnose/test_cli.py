"""The command line of diagnosis: ``rackqc effects list``, ``rackqc diagnose``, ``rackqc models``,
on a real store (a generated plant with a hidden pinion runout, through the nightly job)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.read.explain import CANDIDATE_KEYS, CHANNEL_KEYS, UNEXPLAINED_KEYS
from rackqc.sample_data.plant import generate_plant

from dashboard_store import ingest_copy

N_SETS, SEED, HIDDEN = 6, 11, ("pinion_runout",)
CONTRACT_KEYS = {"gear_set", "model", "channels", "candidates", "missing", "unexplained"}
PLUGIN = textwrap.dedent('''
    """A test plug-in: a constant yoke offset (physics of no consequence)."""
    import numpy as np

    from rackqc.effects.base import Effect, Parameter


    class CliTestLean(Effect):
        name = "cli_test_lean"
        physics = "the bench leans: a slope of yoke reading along the rack"
        channels = ("yoke_position",)
        parameters = (Parameter("slope", "um/mm", 0.0, -1.0, 1.0, amplitude=True, doc="yoke slope"),)

        def contribution(self, ctx, params):
            return {"yoke_position": params["slope"] * np.asarray(ctx.kinematics.rack_position_mm, float)}
''')


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), catch_exceptions=False, env={"COLUMNS": "400"})


@pytest.fixture(scope="module")
def plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli_plant")
    generate_plant(out, n_sets=N_SETS, seed=SEED, hidden=HIDDEN)
    return out


@pytest.fixture
def store(plant, tmp_path, db_url) -> list[str]:
    """The plant through ``rackqc nightly``; the --data/--db arguments of every command."""
    data = ingest_copy(plant / "inbox", tmp_path / "data", db_url, nightly=True)
    return ["--data", str(data), "--db", db_url]


def serials(plant: Path) -> list[str]:
    return sorted(json.loads((plant / "truth.json").read_text(encoding="utf-8"))["gear_sets"])


def test_effects_list_shows_builtins_and_a_plugin(tmp_path):
    (tmp_path / "lean.py").write_text(PLUGIN, encoding="utf-8")
    result = invoke("effects", "list", "--plugins", str(tmp_path / "lean.py"))
    assert result.exit_code == 0, result.output
    for name in ("pinion_runout", "rack_bow", "cli_test_lean"):
        assert name in result.stdout
    assert "lean.py" in result.stdout and "um/mm" in result.stdout


def test_a_broken_plugin_warns_naming_the_file(tmp_path):
    (tmp_path / "broken_effect.py").write_text("import not_a_module_anywhere\n", encoding="utf-8")
    result = invoke("effects", "list", "--plugins", str(tmp_path / "broken_effect.py"))
    assert result.exit_code == 0, result.output
    assert "pinion_runout" in result.stdout
    assert "broken_effect.py" in result.stderr and "warning" in result.stderr


def test_diagnose_json_names_the_hidden_runout(store, plant):
    found = []
    for serial in serials(plant):
        result = invoke("diagnose", "--serial", serial, "--json", *store)
        assert result.exit_code == 0, result.output
        report = json.loads(result.stdout)
        assert set(report) == CONTRACT_KEYS and report["gear_set"] == serial and report["model"] == "analytical"
        assert report["channels"] and all(set(c) == set(CHANNEL_KEYS) for c in report["channels"].values())
        assert report["candidates"] and all(set(c) == set(CANDIDATE_KEYS) for c in report["candidates"])
        assert all(set(u) == set(UNEXPLAINED_KEYS) for u in report["unexplained"])
        assert "stored by the nightly diagnosis stage" in result.stderr     # the night's report, read back
        found.append(report["missing"][:1] == ["pinion_runout"])
    assert sum(found) > len(found) / 2, found
    again = invoke("diagnose", "--serial", serial, "--json", "--recompute", *store)
    assert again.exit_code == 0 and "stored by the compute stage" in again.stderr, again.output   # diagnosed now
    assert json.loads(again.stdout)["missing"] == report["missing"]
    # --compare: the multibody prediction too, its difference a model-form term. This bench follows the
    # analytical model, so the term is not wanted and the answer and the contract stay what they were.
    first = serials(plant)[found.index(True)]
    compared = invoke("diagnose", "--serial", first, "--compare", "multibody", "--json", *store)
    assert compared.exit_code == 0, compared.output
    report = json.loads(compared.stdout)
    assert set(report) == CONTRACT_KEYS and report["model"] == "analytical"
    assert report["missing"][:1] == ["pinion_runout"]
    assert not [u for u in report["unexplained"] if "multibody prediction's difference" in u["description"]]


def test_diagnose_readable_summary_and_unknown_serial(store, plant):
    result = invoke("diagnose", "--serial", serials(plant)[0], *store)
    assert result.exit_code == 0, result.output
    assert "pinion_runout" in result.stdout and "Candidates" in result.stdout
    multibody = invoke("diagnose", "--serial", serials(plant)[0], "--model", "multibody", "--json", *store)
    assert multibody.exit_code == 0, multibody.output
    assert json.loads(multibody.stdout)["model"] == "multibody" and "computed now" in multibody.stderr
    unknown = invoke("diagnose", "--serial", "NO-SUCH-SET", *store)
    assert unknown.exit_code == 2 and "NO-SUCH-SET" in unknown.stderr


def test_diagnose_all_counts_add_up(store, plant):
    result = invoke("diagnose", "--all", "--json", "--by", "station", *store)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    n = summary["n_diagnosed"]
    assert n + summary["skipped"] == N_SETS and n > 0
    assert sum(g["n_sets"] for g in summary["groups"]) == n
    for g in summary["groups"]:
        assert all(0 < e["missing_count"] <= g["n_sets"] for e in g["effects"])
        assert g["none_missing"] <= g["n_sets"]
    runout = sum(e["missing_count"] for g in summary["groups"] for e in g["effects"] if e["effect"] == "pinion_runout")
    assert runout > n / 2


def test_models_lists_the_analytical_version(store):
    result = invoke("models", "--json", *store)
    assert result.exit_code == 0, result.output
    rows = {r["version"]: r for r in json.loads(result.stdout)}
    analytical = rows["analytical"]
    assert analytical["ok"] == 2 * N_SETS and analytical["error"] == 0
    assert math.isfinite(analytical["yoke_median"]) and analytical["yoke_median"] > 0
    table = invoke("models", *store)
    assert table.exit_code == 0 and "analytical" in table.stdout


def test_compute_with_effects_scores_out_of_sample_and_the_error_falls(store):
    result = invoke("compute", "--effects", "pinion_runout", *store)
    assert result.exit_code == 0, result.output
    rows = {r["version"]: r for r in json.loads(invoke("models", "--json", *store).stdout)}
    with_runout = rows["analytical+pinion_runout"]
    assert with_runout["effects"] == "pinion_runout" and "out of sample" in with_runout["params_source"]
    assert with_runout["ok"] == 2 * N_SETS and with_runout["error"] == 0
    assert with_runout["yoke_median"] < 0.5 * rows["analytical"]["yoke_median"]
    assert with_runout["yoke_mean"] < rows["analytical"]["yoke_mean"]
    unknown = invoke("compute", "--effects", "no_such_effect", *store)
    assert unknown.exit_code == 1 and "no_such_effect" in unknown.stderr


# Runouts of 14.8-19.9 µm in all 6 gear sets (coefficient of variation 0.11): what a model error looks
# like to the population check (issue 13, part 4). Seed 84 draws them; graded on the generator's truth.
STEADY_SEED = 84


@pytest.fixture(scope="module")
def steady_plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli_steady")
    generate_plant(out, n_sets=N_SETS, seed=STEADY_SEED, hidden=HIDDEN)
    return out


def test_diagnose_all_text_prints_the_population_warnings_through_the_console_entry_point(steady_plant, tmp_path,
                                                                                          db_url):
    sizes = [g["effects"]["pinion_runout"]["e"]
             for g in json.loads((steady_plant / "truth.json").read_text(encoding="utf-8"))["gear_sets"].values()]
    assert max(sizes) / min(sizes) < 1.4, sizes                  # the plant is what the test needs
    data = ingest_copy(steady_plant / "inbox", tmp_path / "data", db_url, nightly=True)
    done = subprocess.run([sys.executable, "-m", "rackqc.cli", "diagnose", "--all", "--by", "none",
                           "--data", str(data), "--db", db_url], capture_output=True, text=True,
                          env=os.environ | {"COLUMNS": "400"}, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stdout.splitlines() if line.startswith("probable model error")]
    assert lines and "pinion_runout" in lines[0] and "probably the baseline model" in lines[0], done.stdout


def test_sample_data_flags_reach_the_generator_and_a_bad_one_is_one_plain_line(tmp_path):
    out = tmp_path / "plant"
    done = subprocess.run([sys.executable, "-m", "rackqc.cli", "sample-data", str(out), "--sets", "2", "--seed", "3",
                           "--outside", "space_dent", "--model-errors", "position_shift,gain",
                           "--coloured-noise", "yoke:0.99:0.2"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    truth = json.loads((out / "truth.json").read_text(encoding="utf-8"))
    for g in truth["gear_sets"].values():
        assert set(g["model_errors"]) == {"position_shift", "gain"} and "space_dent" in g["effects"]
        drive = next(r for r in g["runs"] if r["test"] == "rack_drive")
        assert drive["coloured_noise"] == {"yoke_position": {"phi": 0.99, "sigma": 0.2}}
    for bad, words in ((["--coloured-noise", "yoke:1.5:0.2"], "out of range"),
                       (["--coloured-noise", "yoke"], "CHANNEL:PHI:SIGMA"),
                       (["--model-errors", "tilt"], "unknown name(s) tilt"),
                       (["--outside", "pinion_runout"], "unknown name(s) pinion_runout")):
        wrong = subprocess.run([sys.executable, "-m", "rackqc.cli", "sample-data", str(tmp_path / "x"), *bad],
                               capture_output=True, text=True, timeout=600)
        assert wrong.returncode == 2 and words in wrong.stderr and "Traceback" not in wrong.stderr, wrong.stderr
