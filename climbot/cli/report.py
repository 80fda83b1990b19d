"""`climbot report`: rebuild a run folder's report.html (and the pages of the runs in it)."""

from __future__ import annotations

from pathlib import Path

from climbot.cli.common import command, info
from climbot.runtime.errors import InputError


def add_parser(sub) -> None:
    p = command(sub, "report", "rebuild a run folder's report.html from its files (for a "
                               "sweep, Pareto or design folder, its index and each run's page)")
    p.add_argument("folder", metavar="DIR",
                   help="a folder a command wrote: one with summary.json, or a sweep's "
                        "sweep.csv, a Pareto front's pareto.json, a design's design.json")
    p.set_defaults(run=run)


def run(args) -> int:
    from climbot.io.files import writable_folder
    from climbot.io.report_page import RECORDS, is_run_folder, sub_runs, write_report_page
    folder = Path(args.folder)
    records = ", ".join(RECORDS[:-1]) + f" or {RECORDS[-1]}"
    if not folder.is_dir():
        raise InputError(f"DIR {folder}: " + ("is a file" if folder.exists() else
                                              "no such folder")
                         + f"; give a folder that a climbot command wrote (with {records})")
    if not is_run_folder(folder):
        raise InputError(f"DIR {folder}: no {records} in it; give a folder that a climbot "
                         f"command wrote")
    writable_folder(folder, "DIR")  # the page is written there
    page = write_report_page(folder)
    runs = len(sub_runs(folder))
    info(f"wrote {page}" + (f" and the pages of the {runs} run(s) in it" if runs else ""))
    return 0
