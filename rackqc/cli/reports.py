"""What ``rackqc effects list``, ``rackqc diagnose`` and ``rackqc models`` print.

The answers come from the read side (:mod:`rackqc.read.explain`); this module only
lays them out. Every cell is a :class:`rich.text.Text`, so a bracket in an effect's
description or a serial is printed as it is, never read as markup.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from rich.progress import Progress
from rich.table import Table
from rich.text import Text

from rackqc.cli.console import out, say
from rackqc.domain.channels import BY_SHORT


def _table(title: str, columns, **kw) -> Table:
    table = Table(title=Text(title), **kw)
    for column in columns:
        table.add_column(Text(column), overflow="fold")
    return table


def _row(table: Table, *cells) -> None:
    table.add_row(*(c if isinstance(c, Text) else Text(str(c)) for c in cells))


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
    table = _table("Effects", ("name", "source", "channels", "parameters [unit] bounds", "physics"), show_lines=True)
    for e in rows:
        _row(table, e["name"], e["source"], ", ".join(e["channels"]), e["parameters_text"], e["physics"])
    out.print(table)
    return rows


def run_diagnose(serial: str, data: Path | None, db: str | None, model: str = "analytical", as_json: bool = False,
                 plugins: list[Path] | None = None) -> dict:
    """``rackqc diagnose --serial``: the diagnosis of the gear set's latest rack-drive run;
    --json prints exactly :func:`rackqc.read.explain.contract` on stdout. Raises NotInStore."""
    from rackqc.read.explain import contract, diagnose_serial, open_read_only

    store = open_read_only(data, db)
    try:
        result = diagnose_serial(store, serial, model, plugins)
    finally:
        store.engine.dispose()
    report = contract(result.report)
    stored = result.baseline_source == "stored"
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
    channels = _table("Channels", ("channel", "rms residual", "noise floor", "unit", "structured"))
    for name, c in report["channels"].items():
        unit = BY_SHORT[name].symbol if name in BY_SHORT else c["unit"]
        _row(channels, name, _g(c["rms_residual"]), _g(c["noise_floor"]), unit, "yes" if c["structured"] else "no")
    out.print(channels)
    candidates = _table("Candidates", ("effect", "channel", "explained", "ΔBIC", "plausible", "parameters"))
    for c in report["candidates"]:
        units = c.get("units", {})
        params = ", ".join(f"{k}={_g(v)} {units.get(k, '')}".strip() for k, v in c["params"].items())
        name = Text(c["effect"])
        if c["effect"] in report["missing"]:
            name.append(" (missing)", style="bold")
        _row(candidates, name, c["channel"], f"{100 * (c['explained_fraction'] or 0):.1f} %", _g(c["criterion"]),
             "yes" if c["plausible"] else "no", params)
    out.print(candidates)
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
        table = _table(f"{summary['by']} {g['group']}: {g['n_sets']} gear sets, {g['none_missing']} with nothing "
                       "missing", ("effect", "missing", "share", "parameter: median [p05, p95]"))
        for e in g["effects"]:
            params = "\n".join(f"{p}: {_g(d['p50'])} [{_g(d['p05'])}, {_g(d['p95'])}]" for p, d in e["params"].items())
            _row(table, e["effect"], e["missing_count"], f"{100 * e['missing_share']:.0f} %", params)
        out.print(table)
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
    table = _table("Model versions: per-run RMS error (measured − predicted, one offset per run), median / mean",
                   ("version", "effects", "params", "ok", "error",
                    *(f"{c} [{BY_SHORT[c].symbol}]" for c in RMS_COLUMNS)))
    for r in frame.to_dict("records"):
        _row(table, r["version"], r["effects"] or "–", r["params_source"], r["ok"], r["error"],
             *(f"{_g(_finite(r[c + '_median']))} / {_g(_finite(r[c + '_mean']))}" for c in RMS_COLUMNS))
    out.print(table)
    return frame


