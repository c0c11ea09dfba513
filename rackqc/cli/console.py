"""Where the command line prints, and how: text from files, serials and messages is never markup.

A file's header may hold ``[unit]`` or ``[/]``; printed as Rich markup the first
vanishes and the second raises. Every message is therefore a :class:`rich.text.Text`
with the style given separately: :func:`say` is the only way the CLI prints a line.
"""

from __future__ import annotations

from rich.console import Console
from rich.text import Text

#: Progress, summaries and messages: stderr, so that stdout carries only --json and tables.
err = Console(stderr=True, highlight=False)
#: Tables and JSON: stdout.
out = Console(highlight=False)


def say(message: str, label: str | None = None, style: str = "", console: Console = err) -> None:
    """One line: ``label`` in ``style`` (e.g. 'quarantined' in red), then ``message`` as plain text."""
    text = Text()
    if label:
        text.append(label, style=style or "bold")
        text.append(" ")
    text.append(str(message), style="" if label else style)
    console.print(text, soft_wrap=True)


def print_summary(summary) -> None:
    """A stage's summary as the lines an engineer reads after it: what went wrong, then one count line."""
    from rackqc.pipeline.compute.run import ComputeSummary
    from rackqc.pipeline.diagnose.run import DiagnoseSummary
    from rackqc.pipeline.ingest.run import IngestSummary
    from rackqc.pipeline.quality.run import QualitySummary

    if isinstance(summary, IngestSummary):
        for _path, message in summary.errors:
            say(message, "quarantined", "red")
        for path in summary.waiting:
            say(f"{path}: companion file whose report has not arrived", "waiting", "yellow")
        for path in summary.settling:
            say(f"{path}: changed within the settle time, still being written? The next run takes it", "settling",
                "yellow")
        for message in summary.warnings:
            say(message, "warning", "yellow")
        counts = ", ".join(f"{n} {what}" for what, n in sorted(summary.counts.items())) or "no files"
        say(f"ingest: {counts}")
    elif isinstance(summary, ComputeSummary):
        for reason in summary.unavailable.values():
            say(reason, "skipped", "yellow")
        for serial in summary.unknown_serials:
            say(f"gear set {serial}: no bench run in the store", "unknown", "yellow")
        for message in summary.errors:
            say(message, "error", "red")
        for message in summary.pending:
            say(message, "pending", "yellow")
        done = ", ".join(f"{n} {name}" for name, n in sorted(summary.computed.items())) or "0"
        cpu = "".join(f", {name} {s:.1f} s" for name, s in sorted(summary.cpu_s.items()))
        say(f"compute: {summary.gear_sets} gear sets, runs predicted {done}, {len(summary.errors)} errors, "
            f"{summary.unchanged} unchanged, {len(summary.pending)} pending (no CMM report before the run)"
            + (f"; CPU by model{cpu}" if cpu else ""))
    elif isinstance(summary, QualitySummary):
        for message in summary.pending:
            say(message, "pending", "yellow")
        say(f"quality: {summary.reports} CMM reports graded, {summary.gear_sets} gear sets judged, "
            f"{summary.unchanged} unchanged, {len(summary.pending)} pending (no product file)")
    elif isinstance(summary, DiagnoseSummary):
        for message in summary.errors:
            say(message, "error", "red")
        for message in summary.waiting:
            say(message, "waiting", "yellow")
        done = ", ".join(f"{n} against {name}" for name, n in sorted(summary.diagnosed.items())) or "0"
        say(f"diagnose: {summary.gear_sets} gear sets, diagnosed {done}, {len(summary.errors)} errors, "
            f"{summary.unchanged} unchanged, {len(summary.waiting)} waiting (no stored baseline)")
