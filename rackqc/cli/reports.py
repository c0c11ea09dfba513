"""What ``rackqc effects list``, ``rackqc diagnose`` and ``rackqc models`` print.

The answers come from the read side (:mod:`rackqc.read.explain`); this module only
lays them out. Every cell is a :class:`rich.text.Text`, so a bracket in an effect's
description or a serial is printed as it is, never read as markup.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Callable, Sequence

from rich.progress import Progress
from rich.table import Table
from rich.text import Text

from rackqc.cli.console import out, say
from rackqc.domain.channels import BY_SHORT

#: A number as cells print them (a dash for none), with its unit or percent sign: never split.
_NUMBER = r"(?:[-+–]?(?:\d[\d.,]*(?:[eE][-+]?\d+)?|∞)|–)"
_PIECE = re.compile(rf"{_NUMBER}(?: ?%| (?:µm|um|mm|deg|N·m|N\*m|Nm|N|s|Hz|°))?(?=\s|$)|\S+")
#: Characters of a table's borders and padding per column, and at its left end (rich's heavy-head box).
_PER_COLUMN, _ENDS = 3, 1


def pieces(cell: str) -> list[str]:
    """The parts of a cell no layout may split: each number with its unit, each other word."""
    return _PIECE.findall(cell)


def column_widths(columns: Sequence[str], rows: Sequence[Sequence[str]], width: int) -> list[int] | None:
    """Per column, the width (characters) of a table of these cells ``width`` wide at most, in which
    no number or word is split; None if no such table exists. Columns get their full width first
    where it costs least, so that as many as possible stay on one line."""
    cols = [(header, *(row[i] for row in rows)) for i, header in enumerate(columns)]
    least = [max(len(p) for cell in col for p in pieces(cell) or [" "]) for col in cols]
    full = [max(len(line) for cell in col for line in cell.splitlines() or [""]) for col in cols]
    spare = width - _ENDS - _PER_COLUMN * len(columns) - sum(least)
    if spare < 0:
        return None
    widths = list(least)
    for i in sorted(range(len(cols)), key=lambda i: full[i] - least[i]):
        grow = min(max(full[i] - least[i], 0), spare)
        widths[i] += grow
        spare -= grow
    return widths


def record_lines(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """One line per record, ``column: value`` pairs: the layout for a terminal too narrow for the table."""
    return ["   ".join(f"{c}: {' '.join(v.split()) or '–'}" for c, v in zip(columns, row)) for row in rows]


def show(title: str, columns: Sequence[str], rows: Sequence[Sequence[object]], show_lines: bool = False) -> None:
    """Print ``rows`` on stdout as a table that fits the terminal, else one record per line.

    Every cell is plain text (a bracket in a serial or a description is printed as it is);
    no number is ever split across lines (:func:`column_widths`).
    """
    cells = [[str(c) for c in row] for row in rows]
    if not cells:
        say(f"{title}: none", console=out)
        return
    widths = column_widths(columns, cells, out.width)
    if widths is None:
        say(title, console=out, style="bold")
        for line in record_lines(columns, cells):
            say(line, console=out)
        return
    table = Table(title=Text(title), show_lines=show_lines)
    for i, (column, wide) in enumerate(zip(columns, widths)):
        numeric = all(len(pieces(row[i])) <= 1 and _PIECE.fullmatch(row[i].strip() or "–")
                      and re.match(_NUMBER, row[i].strip() or "–") for row in cells)
        table.add_column(Text(column), width=wide, justify="right" if numeric else "left")
    for row in cells:
        table.add_row(*(Text(c) for c in row))
    out.print(table)


def _g(value) -> str:
    return "–" if value is None else f"{value:.4g}"


def _finite(value):
    return value if value == value else None


def _bar(progress: Callable[[], Progress] | None) -> Progress:
    return progress() if progress else Progress(disable=True)


def run_effects_list(plugins: list[Path] | None = None) -> list[dict]:
    """``rackqc effects list``: a table of every registered effect on stdout (broken plug-ins warn)."""
    from rackqc.read.explain import effect_rows

    rows = effect_rows(plugins)
    show("Effects", ("name", "source", "channels", "parameters [unit] bounds", "physics"),
         [(e["name"], e["source"], ", ".join(e["channels"]), e["parameters_text"], e["physics"]) for e in rows],
         show_lines=True)
    return rows


def run_diagnose(serial: str, data: Path | None, db: str | None, model: str = "analytical", as_json: bool = False,
                 plugins: list[Path] | None = None, compare: str | None = None, recompute: bool = False) -> dict:
    """``rackqc diagnose --serial``: the diagnosis of the gear set's latest rack-drive run, the one
    the nightly stage stored if it is current (unless ``plugins``, ``compare`` or ``recompute``);
    --json prints exactly :func:`rackqc.read.explain.contract` on stdout. Raises NotInStore."""
    from rackqc.read.explain import contract, diagnose_serial, open_read_only

    store = open_read_only(data, db)
    try:
        result = diagnose_serial(store, serial, model, plugins, compare, recompute)
    finally:
        store.engine.dispose()
    report = contract(result.report)
    stored = result.baseline_source == "stored"
    if result.stored_at is not None:
        say(f"diagnosis: stored by the nightly diagnosis stage on {result.stored_at:%Y-%m-%d %H:%M} for these "
            "inputs (--recompute diagnoses again)")
    else:
        say(f"baseline: {model} prediction {'stored by the compute stage' if stored else 'computed now (none stored)'}")
    if as_json:
        print(json.dumps(report, ensure_ascii=False, indent=2))
    else:
        print_diagnosis(result.report)
    return report


def print_diagnosis(report: dict) -> None:
    """One gear set's diagnosis: the verdict line, the channels, the candidates, what is unexplained."""
    headline = Text()
    headline.append(report["gear_set"], style="bold")
    headline.append(f" ({report['test']}, model {report['model']}): missing {', '.join(report['missing']) or 'nothing'}")
    out.print(headline)
    show("Channels", ("channel", "rms residual", "noise floor", "unit", "structured"),
         [(name, _g(c["rms_residual"]), _g(c["noise_floor"]), BY_SHORT[name].symbol if name in BY_SHORT
           else c["unit"], "yes" if c["structured"] else "no") for name, c in report["channels"].items()])
    rows = []
    for c in report["candidates"]:
        units = c.get("units", {})
        params = ", ".join(f"{k}={_g(v)} {units.get(k, '')}".strip() for k, v in c["params"].items())
        name = c["effect"] + (" (missing)" if c["effect"] in report["missing"] else "")
        rows.append((name, c["channel"], f"{100 * (c['explained_fraction'] or 0):.1f} %", _g(c["criterion"]),
                     "yes" if c["plausible"] else "no", params))
    show("Candidates", ("effect", "channel", "explained", "ΔBIC", "plausible", "parameters"), rows)
    for u in report["unexplained"]:
        say(f"{u['channel']}: {u['description']} ({100 * (u['fraction_of_residual'] or 0):.0f} % of the residual)",
            "unexplained", console=out)


def run_diagnose_all(data: Path | None, db: str | None, model: str = "analytical", by: str | None = "station",
                     as_json: bool = False, plugins: list[Path] | None = None,
                     progress: Callable[[], Progress] | None = None, workers: int | None = None,
                     dask: str | None = None) -> dict:
    """``rackqc diagnose --all``: every gear set diagnosed, aggregated with diagnose_population;
    in ``workers`` processes or on the Dask cluster ``dask`` (rackqc.read.explain.diagnose_all)."""
    from rackqc.read.explain import diagnose_all, open_read_only, population_summary

    store = open_read_only(data, db)
    try:
        with _bar(progress) as bar:
            task = bar.add_task("diagnose", total=None)
            reports, skipped = diagnose_all(store, model, plugins, on_total=lambda n: bar.update(task, total=n),
                                            on_gear_set=lambda serial: bar.advance(task), workers=workers,
                                            dask=dask)
    finally:
        store.engine.dispose()
    for message in skipped:
        say(message, "skipped", "yellow")
    summary = population_summary(reports, by)
    summary["skipped"] = len(skipped)
    if as_json:
        print(json.dumps(summary, ensure_ascii=False, indent=2))
        return summary
    say(f"diagnosed {len(reports)} gear sets ({len(skipped)} skipped), model {model}, by {summary['by']}",
        console=out)
    for g in summary["groups"]:
        show(f"{summary['by']} {g['group']}: {g['n_sets']} gear sets, {g['none_missing']} with nothing missing",
             ("effect", "missing", "share", "parameter: median [p05, p95]"),
             [(e["effect"], e["missing_count"], f"{100 * e['missing_share']:.0f} %",
               "\n".join(f"{p}: {_g(d['p50'])} [{_g(d['p05'])}, {_g(d['p95'])}]" for p, d in e["params"].items()))
              for e in g["effects"]])
        for w in g.get("warnings", []):
            say(f"{summary['by']} {g['group']}: {w['description']}", "probable model error", "yellow", console=out)
    return summary


def run_models(data: Path | None, db: str | None, as_json: bool = False):
    """``rackqc models``: every model version with its population error per channel."""
    from rackqc.read.explain import RMS_COLUMNS, model_errors, open_read_only

    store = open_read_only(data, db)
    try:
        frame = model_errors(store)
    finally:
        store.engine.dispose()
    if as_json:
        print(frame.to_json(orient="records", indent=2))
        return frame
    show("Model versions: per-run RMS error (measured − predicted, one offset per run), median / mean",
         ("version", "effects", "params", "ok", "error", *(f"{c} [{BY_SHORT[c].symbol}]" for c in RMS_COLUMNS)),
         [(r["version"], r["effects"] or "–", r["params_source"], r["ok"], r["error"],
           *(f"{_g(_finite(r[c + '_median']))} / {_g(_finite(r[c + '_mean']))}" for c in RMS_COLUMNS))
          for r in frame.to_dict("records")])
    return frame


def run_list(what: str, data: Path | None, db: str | None, filters, verdict: str | None = None,
             limit: int = 50, as_json: bool = False) -> list[dict]:
    """``rackqc list``: the store's gear sets, racks or bench days (rackqc.read.queries), newest first."""
    from rackqc.read import queries
    from rackqc.read.explain import open_read_only

    store = open_read_only(data, db)
    try:
        with store.connect() as conn:
            if what == "days":
                frame, total = queries.day_list(conn, filters, limit), None
            elif what == "racks":
                frame, total = queries.rack_list(conn, filters, limit)
            else:
                frame, total = queries.gear_set_list(conn, filters, verdict, limit)
    finally:
        store.engine.dispose()
    records = frame.astype(object).where(frame.notna(), None).to_dict("records")
    if as_json:
        print(json.dumps(records, ensure_ascii=False, indent=2, default=str))
        return records
    columns = {"gear-sets": LIST_HEADERS_GEAR_SETS, "racks": LIST_HEADERS_RACKS, "days": LIST_HEADERS_DAYS}[what]
    show(f"{what.replace('-', ' ')}: {len(records)}" + (f" of {total}" if total is not None else "")
         + " (newest first)", list(columns.values()), [[_cell(r[k]) for k in columns] for r in records])
    if total is not None and total > len(records):
        say(f"{total - len(records)} more: narrow with --day, --station, --verdict or raise --limit")
    return records


#: Column -> header of each listing (plant words, units in brackets).
LIST_HEADERS_GEAR_SETS = {"serial": "gear set", "rack_serial": "rack", "product": "product", "station": "station",
                          "tested_at": "tested", "yoke_pp_um": "yoke travel p-p [µm]", "verdict": "verdict"}
LIST_HEADERS_RACKS = {"rack_serial": "rack", "product": "product", "reports": "CMM reports",
                      "measured_at": "last measured", "iso_class": "ISO 1328-1 class", "gear_set": "gear set"}
LIST_HEADERS_DAYS = {"day": "bench day", "gear_sets": "gear sets", "stations": "stations", "pass": "pass",
                     "fail": "fail", "unknown": "unknown"}


def _cell(value) -> str:
    """A listing's cell: times to the minute, floats to 4 digits, nothing as –."""
    if value is None:
        return "–"
    if hasattr(value, "strftime") and hasattr(value, "hour"):
        return value.strftime("%Y-%m-%d %H:%M")
    if isinstance(value, float):
        return _g(value)
    return str(value)
