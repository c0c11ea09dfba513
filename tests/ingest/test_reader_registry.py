"""Readers as plug-ins (issue 14, part 4): a new plant format is one file behind an entry point.

The toy package is installed the way pip installs one, as a ``*.dist-info`` folder with
an ``entry_points.txt`` on ``sys.path``, so the registry finds it through
``importlib.metadata`` exactly as it finds a plant's real package.
"""

from __future__ import annotations

import shutil
import sys
import textwrap
from pathlib import Path

import pytest
from sqlalchemy import create_engine, select
from sqlalchemy.orm import Session

from rackqc.db import models
from rackqc.pipeline.ingest import readers
from rackqc.pipeline.ingest.inbox import scan
from rackqc.pipeline.stages import run_ingest

from plantfiles import DATA

#: A product design as JSON: the plant's own format of the toy package.
TOY_READER = '''
import json
from pathlib import Path

from rackqc.domain.errors import ReadError
from rackqc.domain.product import Product
from rackqc.pipeline.ingest.readers import PRODUCT_ORDER


class JsonProductReader:
    kind = "product_json"
    endings = (".product.json",)
    order = PRODUCT_ORDER
    companions = ()

    def read(self, path, keymap=None):
        try:
            return Product.model_validate(json.loads(Path(path).read_text()))
        except ValueError as exc:
            raise ReadError(path, "JSON", str(exc).splitlines()[0], "a product design as JSON")


READER = JsonProductReader()
'''


def install_toy_package(root: Path, entry_points: str, module: str = TOY_READER) -> None:
    (root / "toy_formats.py").write_text(module)
    info = root / "toy_formats-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-formats\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[rackqc.readers]\n" + textwrap.dedent(entry_points))


@pytest.fixture
def site(tmp_path, monkeypatch):
    root = tmp_path / "site"
    root.mkdir()
    monkeypatch.syspath_prepend(str(root))
    readers.clear_cache()
    yield root
    sys.modules.pop("toy_formats", None)
    readers.clear_cache()


def test_the_builtin_readers_claim_the_plant_formats():
    registry = readers.registry()
    assert [r.kind for r in registry.readers] == ["calypso", "dfq", "bench_tdms", "bench_csv", "product"]
    assert registry.for_name("RP7_RK1_CHR.TXT").kind == "calypso" and registry.for_name("x.bin") is None
    assert all(isinstance(r, readers.Reader) for r in registry.readers)


def test_a_reader_from_an_entry_point_ingests_its_format(site, tmp_path, db_url):
    install_toy_package(site, "json_product = toy_formats:READER\n")
    from rackqc.domain.product import read_product

    design = read_product(DATA / "products" / "RP7-M20.toml").model_dump(mode="json")
    design["product"]["id"] = "RP9-JSON"
    box = tmp_path / "inbox"
    box.mkdir()
    import json
    (box / "RP9-JSON.product.json").write_text(json.dumps(design))
    items, _ = scan(box)
    assert [i.kind for i in items] == ["product_json"]
    summary = run_ingest(box, tmp_path / "data", db_url)
    assert summary.exit_code == 0, summary.errors
    engine = create_engine(db_url)
    with Session(engine) as s:
        assert s.scalar(select(models.Product.design)) == design
        assert s.scalar(select(models.IngestLog.kind)) == "product_json"
    engine.dispose()
    assert readers.registry().sources["product_json"] == "entry point json_product = toy_formats:READER"


def test_a_broken_or_clashing_entry_point_warns_and_the_others_still_read(site):
    install_toy_package(site, """\
        missing = toy_formats:NO_SUCH_READER
        clash = toy_formats:CLASH
        no_kind = toy_formats:NO_KIND
        json_product = toy_formats:READER
        """, TOY_READER + textwrap.dedent('''
        class _Clash(JsonProductReader):
            kind = "csv_again"
            endings = (".csv",)
        CLASH = _Clash()
        class _NoKind(JsonProductReader):
            kind = "not an identifier"
        NO_KIND = _NoKind()
        '''))
    with pytest.warns(RuntimeWarning) as caught:
        registry = readers.registry()
    messages = " | ".join(str(w.message) for w in caught)
    assert "missing = toy_formats:NO_SUCH_READER: failed to load" in messages
    assert "clash" in messages and "already claimed" in messages
    assert "no_kind" in messages and "has no kind" in messages
    assert [r.kind for r in registry.readers][-1] == "product_json"
    assert registry.for_name("a.csv").kind == "bench_csv"


def test_a_file_no_reader_claims_names_the_endings_the_readers_claim(tmp_path, db_url):
    box = tmp_path / "inbox"
    box.mkdir()
    shutil.copy(DATA / "products" / "RP7-M20.toml", box / "notes.bin")
    summary = run_ingest(box, tmp_path / "data", db_url)
    (_, message), = summary.errors
    assert "no reader for 'notes.bin'" in message and "*.dfq" in message and "*_chr.txt" in message
