"""``rackqc tolerance --product P``: which ISO 1328-1 rack class the product's functional limits need.

The Monte Carlo of :mod:`rackqc.design.tolerance` over the store's plant; a table on stdout (or
``--json``), progress and messages on stderr. docs/tolerance.md.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table
from rich.text import Text

from rackqc.cli.console import out, say
from rackqc.cli.options import DataOpt, DbOpt, progress

#: Exit status when the store cannot answer (no such product, nothing judged yet, too few racks).
EXIT_NO_DATA = 2


def register(app: typer.Typer) -> None:
    """Add ``tolerance`` to the ``rackqc`` command."""
    app.command("tolerance")(tolerance)


def tolerance(product: str = typer.Option(..., "--product", help="Product id, as in its design file."),
              target: float = typer.Option(0.99, "--target", min=0.0, max=1.0,
                                           help="Yield the loosest class must reach (its interval's lower end)."),
              samples: int = typer.Option(20_000, "--samples", min=100, help="Monte Carlo racks per class."),
              seed: int = typer.Option(1, "--seed", help="Seed of every Monte Carlo draw."),
              what_if: str | None = typer.Option(None, "--what-if",
                                               help="One characteristic at a class, the rest as the plant "
                                                    "makes them: helix=6, profile=7 or pitch=5."),
              multibody: int = typer.Option(10, "--multibody", min=0,
                                            help="Racks of the plant's scatter also judged with the multibody "
                                                 "model (about 1 s CPU each); 0: none."),
              as_json: bool = typer.Option(False, "--json", help="JSON on stdout (docs/tolerance.md)."),
              data: Path | None = DataOpt, db: str | None = DbOpt) -> None:
    """Predicted yield per ISO 1328-1 class 4..11 and for the plant's own scatter, with Monte Carlo
    intervals; the loosest class reaching --target; which characteristic drives the failures; exit 2
    when the store has no judged gear sets of the product."""
    from rackqc.config import Settings
    from rackqc.design.plant import NoPlantData, load_plant
    from rackqc.design.tolerance import parse_what_if, tolerance_report
    from rackqc.read.database import Store

    try:
        asked = parse_what_if(what_if) if what_if else None
    except ValueError as exc:
        say(str(exc), style="red")
        raise typer.Exit(EXIT_NO_DATA)
    store = Store(Settings.load(data_dir=data, db=db))
    try:
        if store.missing_tables():
            raise NoPlantData(f"the store ({store.describe()}) has no {', '.join(store.missing_tables())} yet: "
                              "run `rackqc nightly INBOX` first")
        with store.connect() as conn:
            plant = load_plant(conn, product)
        bar = progress()
        with bar:
            task = bar.add_task("tolerance", total=None)
            report = tolerance_report(plant, samples, seed, target, what_if=asked, multibody=multibody,
                                      on_plan=lambda n: bar.update(task, total=n),
                                      on_block=lambda n: bar.advance(task, n))
    except (NoPlantData, ValueError) as exc:
        say(str(exc), style="red")
        raise typer.Exit(EXIT_NO_DATA)
    finally:
        store.engine.dispose()
    if as_json:
        out.print_json(json.dumps(report))
        return
    print_report(report)


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _interval(row: dict) -> str:
    lo, hi = row["interval"]
    return "–" if lo is None else f"{100 * lo:.1f} … {100 * hi:.1f} %"


def print_report(report: dict) -> None:
    """The report as tables on stdout and its verdict lines on stderr; every cell plain text."""
    table = Table(title=Text(f"Predicted yield of {report['product']}: {report['samples']} racks each, "
                             f"seed {report['seed']}"))
    for column in ("racks made as", "yield", "95 % interval", "yoke clearance", "rack force", "pinion torque",
                   "rack roll"):
        table.add_column(Text(column))
    plant = report["plant"]
    for row in [*report["classes"], plant, *([report["what_if"]] if "what_if" in report else [])]:
        fails = row["fail_by_check"]
        label = "the plant's own scatter" if row is plant else row["label"]
        table.add_row(*(Text(c) for c in (label, _pct(row["yield"]), _interval(row),
                                          *(str(fails[c]) for c in ("yoke_clearance", "rack_force",
                                                                    "pinion_torque", "rack_roll")))))
    out.print(table)
    loosest = report["loosest_class"]
    say(f"loosest ISO 1328-1 class reaching {_pct(report['target'])}: "
        + (f"class {loosest}" if loosest else "none of the classes tried"), "target", "bold")
    made = report["scatter"]["classes"]
    say("the plant makes " + ", ".join(f"{name.replace('_', ' ')} class {c if c <= 11 else '>11'}"
                                       for name, c in made.items()), "scatter")
    stored, check = plant["stored"], plant["check"]
    if stored["judged"]:
        lo, hi = check["interval"]
        verdict = "agrees" if check["agrees"] else "does NOT agree"
        say(f"stored yield of the plant's {stored['judged']} judged gear sets {_pct(stored['yield'])}; "
            f"the prediction for {stored['judged']} gear sets is {_pct(lo)} … {_pct(hi)}: {verdict}",
            "plant", "green" if check["agrees"] else "yellow")
    from rackqc.design.tolerance import share_rows

    shares = share_rows(report)
    if shares:
        top = [f"{r['words']} {_pct(r['share'])}" for r in shares[:4] if r["share"] > 0]
        say("failures removed by making one characteristic perfect: " + "; ".join(top), "drivers")
    if "multibody" in report:
        mb = report["multibody"]
        say(f"multibody model on {mb['racks']} of the plant's racks: {mb['passed']} pass "
            f"({_pct(mb['yield'])}, {_interval(mb)}), the analytical model passes {mb['analytical_passed']}; "
            f"the same verdict on {mb['same_verdict']} of {mb['racks']}", "multibody")
    if "what_if" in report:
        w, month = report["what_if"], report["what_if"]["last_month"]
        say(f"{w['label']}: yield {_pct(w['yield'])} ({_interval(w)}); of {month['gear_sets']} gear sets tested "
            f"{month['from']} … {month['to']}, {month['stopped_at_cmm']} would have been stopped at the CMM: "
            f"{month['scrapped_at_cmm_instead_of_bench']} that failed at the bench, "
            f"{month['stopped_but_passed_bench']} that passed it", "what-if")
