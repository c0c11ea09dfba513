"""The house's floors hold (docs/architecture.md): the import contracts of pyproject.toml."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_import_contract_is_kept():
    # lint-imports reads [tool.importlinter] of pyproject.toml: the floors, the stages' order, no circles.
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "3 kept, 0 broken" in done.stdout


def _imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_only_the_dashboard_imports_the_dashboard():
    # The layers contract says so too; this names the offending file outright.
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "rackqc").rglob("*.py")
                 if not p.is_relative_to(ROOT / "rackqc" / "dashboard")
                 and any(n == "rackqc.dashboard" or n.startswith("rackqc.dashboard.") for n in _imported(p))]
    assert offenders == []


def test_nothing_imports_the_old_top_level_names():
    # pipeline, db, dashboard, sample_data collide with other distributions' packages.
    old = ("pipeline", "db", "dashboard", "sample_data")
    files = [*(ROOT / "rackqc").rglob("*.py"), *(ROOT / "tests").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py")]
    offenders = sorted(str(p.relative_to(ROOT)) for p in files if any(n.split(".")[0] in old for n in _imported(p)))
    assert offenders == []
