"""report.html: one self-contained page per run folder, built from the files the command
wrote there.

`write_report_page(folder)` reads, generically:

- the folder's record: summary.json, or the study file of a folder of runs (design.json,
  pareto.json, sweep.csv);
- verify.json, which `climbot verify` writes beside a trajectory file it replayed;
- every markdown report (*.md), whose headings, lists, paragraphs and tables are rendered
  (markdown-it-py, raw HTML escaped);
- every small CSV table but the trajectory (sweep.csv, pareto.csv), with a link from a
  cell that names a sub-folder to that sub-folder's page;
- every PNG and GIF, embedded as a base64 data: URI;
- the folder's file list, each file a relative link.

From these it writes the verdicts (the record's status, the solver's status and
climbot's checks, whether it verified, whether it was flown), the key numbers, the
record's tables (per step, per candidate, per case, ...), the figures, the reports and
the files.  A folder that holds runs of its own (a sweep's or a Pareto front's points/, a
design's start/ and design/ cases, the manipulation study's controllers) gets an index
of them, and each of them its own page first.  The page has no external reference and
no time stamp but those of the record, and lists everything sorted, so the same files
give the same page.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import logging
from pathlib import Path
from urllib.parse import quote

from climbot.runtime.errors import InputError
from climbot.runtime.reading import read_json_file, read_text_file
from climbot.runtime.store import atomic_write_text

log = logging.getLogger("climbot")
"""Warnings (a page that could not be rebuilt), as the rest of the library gives them."""

PAGE = "report.html"
"""The page's file name, in every run folder."""

RECORDS = ("summary.json", "design.json", "pareto.json", "sweep.csv")
"""The files that make a folder a run folder: a run's summary, or the study file of a
folder of runs (a design, a Pareto front, a sweep)."""

RECORD_FOLDERS = frozenset({"candidates", "records", "solves", "research"})
"""Sub-folders of resumable records: listed and linked, never searched for runs."""

GOOD = frozenset({"ok", "climbed", "Solve_Succeeded"})
"""Statuses that are a success (a run's, a sweep point's, IPOPT's)."""

PICTURES = {".png": "image/png", ".gif": "image/gif"}

MAX_TABLE_BYTES = 4 * 2**20
"""A CSV larger than this is linked, not drawn as a table."""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 72em; color: #222;
       padding: 0 1em; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; vertical-align: top;
         white-space: nowrap; }
th { background: #f2f2f2; }
.scroll { overflow-x: auto; } .verdicts td, .report td { white-space: normal; }
.pass { color: #116611; } .fail { color: #aa1111; font-weight: bold; } .warn { color: #995500; }
.overall { font-size: 1.2em; padding: 0.4em 0.8em; border: 2px solid; display: inline-block; }
.fault { background: #fff0e0; border-left: 4px solid #e08000; padding: 0.3em 0.6em; }
figure { margin: 1em 0; } img { max-width: 100%; border: 1px solid #ddd; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""


# -- reading the folder -------------------------------------------------------------------


def is_run_folder(folder: Path) -> bool:
    """Whether `folder` holds one of RECORDS (a page can be built there)."""
    return any((Path(folder) / name).is_file() for name in RECORDS)


def sub_runs(folder: Path, depth: int = 3) -> list[Path]:
    """The run folders below `folder` (not itself), sorted: every folder with one of
    RECORDS, found within `depth` levels, neither searched below (a run's own runs are its
    page's business) nor in RECORD_FOLDERS or hidden folders."""
    found = []
    for child in sorted(p for p in Path(folder).iterdir() if p.is_dir()):
        if child.name in RECORD_FOLDERS or child.name.startswith("."):
            continue
        if is_run_folder(child):
            found.append(child)
        elif depth > 1:
            found += sub_runs(child, depth - 1)
    return found


def _kind(folder: Path) -> str:
    """What the folder's record is: "run" (summary.json), "design", "pareto", "sweep"
    (their study files) or "runs" (none: a folder that only holds runs)."""
    for name, kind in (("summary.json", "run"), ("design.json", "design"),
                       ("pareto.json", "pareto"), ("sweep.csv", "sweep")):
        if (folder / name).is_file():
            return kind
    return "runs"


def _record(folder: Path) -> tuple[str, dict | None]:
    """(the folder's command, its JSON record, or None for a sweep: its sweep.csv is
    read where needed)."""
    kind = _kind(folder)
    if kind == "run":
        data = read_json_file(folder / "summary.json", "the summary.json of a climbot run")
        # a plan's sequence is optimised by `optimise`, whose name its summary keeps
        return ("plan" if isinstance(data.get("plan"), dict) else
                str(data.get("command", "run"))), data
    if kind in ("design", "pareto"):
        return kind, read_json_file(folder / f"{kind}.json",
                                    f"the {kind}.json of a climbot {kind}")
    return kind, None


def _csv_rows(path: Path) -> list[dict]:
    """The rows of the CSV table at `path`, as dicts by its header."""
    return list(csv.DictReader(io.StringIO(read_text_file(path, "a climbot CSV table"))))


def _verify(folder: Path) -> dict | None:
    """The folder's verify.json (`climbot verify`'s record), or None."""
    path = folder / "verify.json"
    return read_json_file(path, "climbot verify's verify.json") if path.is_file() else None


# -- formatting ---------------------------------------------------------------------------


def _esc(value) -> str:
    """`value` as HTML text, quotes included (safe in an attribute too)."""
    return html.escape(str(value), quote=True)


def _fmt(value) -> str:
    """A cell's text: floats to 6 significant digits, booleans yes/no, None empty, a list
    of scalars joined by commas."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list) and all(not isinstance(v, (dict, list)) for v in value):
        return ", ".join(_fmt(v) for v in value)
    return str(value)


def _number(text: str) -> str:
    """A CSV cell as shown: a float's repr to 6 significant digits, anything else as is."""
    if any(ch in text for ch in ".eE") and text.lstrip("+-")[:1].isdigit():
        try:
            return f"{float(text):.6g}"
        except ValueError:
            pass
    return text


def _scalar(value) -> bool:
    """Whether `value` fits one cell: not a dict, and a list only of scalars."""
    return not isinstance(value, (dict, list)) or (
        isinstance(value, list) and all(not isinstance(v, (dict, list)) for v in value))


def _table(header: list, rows: list[list], raw_columns: frozenset = frozenset()) -> str:
    """An HTML table; every cell escaped, except those of `raw_columns` (indices), which
    hold HTML this module wrote."""
    head = "".join(f"<th>{_esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(
        f"<td>{c if i in raw_columns else _esc(_fmt(c))}</td>" for i, c in enumerate(row))
        + "</tr>\n" for row in rows)
    return (f'<div class="scroll"><table><thead><tr>{head}</tr></thead>\n'
            f"<tbody>\n{body}</tbody></table></div>\n")


def _link(href: str, text: str | None = None) -> str:
    """A relative link to `href` (a path, URL-quoted) showing `text` (default the path)."""
    return f'<a href="{_esc(quote(href))}">{_esc(text if text is not None else href)}</a>'


def flatten(data: dict, prefix: str = "") -> dict:
    """{dotted key: scalar} of every scalar leaf of nested dicts (lists of scalars are
    leaves; lists of dicts are left out: they are tables of their own)."""
    out = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif _scalar(value):
            out[name] = value
    return out


# -- verdicts -----------------------------------------------------------------------------


def _state(good: bool) -> str:
    """A verdict's state (its CSS class) from whether it holds."""
    return "pass" if good else "fail"


def _run_verdicts(data: dict) -> list[tuple[str, str, str]]:
    """(what, verdict, state) of a run's record: its status, the solver's status and
    climbot's checks of the best solve, the limbs' clearance, the actuators' limits."""
    out = []
    if isinstance(data.get("status"), str):
        reason = data.get("reason") or ""
        out.append(("status", data["status"] + (f": {reason}" if reason else ""),
                    _state(data["status"] in GOOD)))
    best = data.get("best")
    if isinstance(best, dict) and "status" in best:
        ok = bool(best["success"]) if "success" in best else best["status"] in GOOD
        out.append(("solver status", f"{best['status']}, {_fmt(best.get('iterations'))} "
                                     f"iterations", _state(ok)))
        if "valid" in best:
            out.append(("climbot's checks of the solve",
                        "passed" if best["valid"] else "failed", _state(bool(best["valid"]))))
    clearance = data.get("clearance")
    if isinstance(clearance, dict) and "capsules_overlap" in clearance:
        from climbot.io.clearance import clearance_lines
        kept = ((data.get("params") or {}).get("collision") or {}).get("enabled", True)
        overlap = clearance["capsules_overlap"]
        words = clearance_lines(clearance, kept) if "required_limb_limb_m" in clearance \
            else []
        out.append(("limbs apart", ("no" if overlap else "yes")
                    + (f": {'; '.join(words)}" if words else ""),
                    _state(not overlap) if kept else "warn" if overlap else "pass"))
    acts = (data.get("actuators") or {}).get("actuators")
    if isinstance(acts, dict):
        over = sorted(n for n, a in acts.items() if a.get("over_limit"))
        out.append(("actuators within their limits",
                    "yes" if not over else "no: " + ", ".join(over), _state(not over)))
    res = data.get("resolution")
    if isinstance(res, dict) and res.get("steps"):
        from climbot.model.resolution import resolution_line
        out.append(("motion resolved between the samples",
                    ("yes" if res["resolved"] else "NO") + ": " + resolution_line(res),
                    _state(bool(res["resolved"]))))
    return out


def _study_verdicts(kind: str, data: dict | None, rows: list[dict]) -> list:
    """(what, verdict, state) of a folder of runs: a design's status and checks, a Pareto
    front's valid points, a sweep's points by status."""
    out = []
    if kind == "design" and data is not None:
        status = str(data.get("status", "unknown"))
        note = {"ok": "", "running": " (the run did not finish)"}.get(
            status, " (the command exits 1)")
        out.append(("design status", status + note, _state(status == "ok")))
        if "reproduced" in data:
            out.append(("design reproduced by its fixed-design solve",
                        _fmt(data["reproduced"]), _state(bool(data["reproduced"]))))
        if isinstance(data.get("flight"), dict):  # design --fly: {case: its flight}
            flies = {case: bool(f["flies"]) for case, f in data["flight"].items()}
            grounded = [case for case, ok in flies.items() if not ok]
            out.append(("cases flown on MuJoCo",
                        f"{len(flies) - len(grounded)} of {len(flies)} fly"
                        + (f" (not: {', '.join(grounded)})" if grounded else ""),
                        _state(not grounded)))
    if kind == "pareto" and data is not None:
        points = data.get("points") or []
        valid = sum(1 for p in points if p.get("valid"))
        out.append(("valid points", f"{valid} of {len(points)}", _state(valid == len(points))))
        if "monotone" in data:
            out.append(("front monotone", _fmt(data["monotone"]),
                        "pass" if data["monotone"] else "warn"))
    if kind == "sweep":
        statuses = [r.get("status", "") for r in rows]
        good = sum(s in GOOD for s in statuses)
        counts = ", ".join(f"{statuses.count(s)} {s}" for s in sorted(set(statuses)))
        # a tracking sweep's failed climbs are its findings; an optimisation sweep fails
        # (exit 1) when no point solved
        flights = bool(rows) and "targets_reached" in rows[0]
        out.append(("points", f"{good} of {len(statuses)} "
                              f"{'climbed' if flights else 'solved'} ({counts})",
                    "pass" if good == len(statuses) else "warn" if good or flights
                    else "fail"))
    return out


def verify_verdict(folder: Path) -> tuple[str, str] | None:
    """(verdict, state) of `climbot verify` on the folder's trajectory, from the
    verify.json beside it: passed or FAILED, "not run", or "out of date" when the
    trajectory was written after it; None for a folder with neither."""
    folder = Path(folder)
    ver = _verify(folder)
    trajectory = folder / "trajectory.csv"
    if ver is None:
        return ("not run (climbot verify replays it)", "info") if trajectory.is_file() else None
    if trajectory.is_file() and ((folder / "verify.json").stat().st_mtime_ns
                                 < trajectory.stat().st_mtime_ns):
        return ("out of date: verify.json is older than trajectory.csv (climbot verify "
                "again)", "warn")
    return (f"{'passed' if ver.get('passed') else 'FAILED'}: max relative difference "
            f"{_fmt(ver.get('max_relative'))} (tol {_fmt(ver.get('tol'))}), "
            f"{_fmt(ver.get('samples'))} samples", _state(bool(ver.get("passed"))))


def _other_verdicts(folder: Path, data: dict | None) -> list:
    """(what, verdict, state): verify's verdict (`verify_verdict`), and whether the motion
    was flown."""
    out = []
    verified = verify_verdict(folder)
    if verified is not None:
        out.append(("verify (MuJoCo replay)", *verified))
        if data is not None and isinstance(data.get("flight"), dict):  # --fly
            from climbot.io.reports import flight_line
            record = data["flight"]
            out.append(("flown", flight_line(record) + f" ({record['folder']}/)",
                        _state(bool(record["flies"]))))
        elif data is not None and "climbed" in data:
            engine = {"mujoco": "MuJoCo"}.get(data.get("engine"), "climbot")
            out.append(("flown", f"yes, in closed loop on {engine}'s plant ("
                                 f"{data.get('controller', '')} controller): "
                                 + ("climbed" if data["climbed"] else "did not climb"),
                        _state(bool(data["climbed"]))))
        else:
            out.append(("flown", "no: a planned motion (climbot track trajectory.csv "
                                 "flies it)", "info"))
    return out


def verdicts(folder: Path) -> list[tuple[str, str, str]]:
    """Every verdict of the run folder, as (what, verdict, state), state one of pass,
    fail, warn, info: from its record, its CSV study table and its verify.json."""
    folder = Path(folder)
    kind, data = _kind(folder), _record(folder)[1]
    rows = _csv_rows(folder / "sweep.csv") if kind == "sweep" else []
    out = _study_verdicts(kind, data, rows)
    if kind == "run":
        out += _run_verdicts(data)
    return out + _other_verdicts(folder, data)


# -- the page's sections ------------------------------------------------------------------


def _units() -> dict:
    """The unit of each measure (climbot.model.measures)."""
    from climbot.model.measures import UNITS
    return UNITS


def _key_numbers(data: dict | None) -> str:
    """J, the four measures with their units and the record's other top-level scalars."""
    if data is None:
        return ""
    rows = []
    cycle = data.get("cycle")
    if isinstance(cycle, dict) and "J" in cycle:
        rows.append(["J (effort, ∫Σ(u/u_ref)² dt)", cycle["J"], _units().get("effort", "")])
        if "work" in cycle:
            rows.append(["mechanical work", cycle["work"], "J"])
    units = _units()
    for name, value in (data.get("measures") or {}).items():
        rows.append([f"measure: {name}", value, units.get(name, "")])
    for name, value in sorted(flatten({k: v for k, v in data.items()
                                       if k == "design"}).items()):  # a design's values
        rows.append([name, value, ""])
    top = [[k, v, ""] for k, v in data.items()
           if _scalar(v) and v != [] and k not in ("status", "reason")]
    if not rows and not top:
        return ""
    return "<h2>Key numbers</h2>\n" + _table(["what", "value", "unit"], rows + top)


def _list_tables(data: dict | None) -> str:
    """A table per list of dicts in the record (steps, candidates, cases, points, ...):
    its scalar columns, then one folded table per nested dict column (peak_abs, solver,
    tracking), its rows named by the first column."""
    if data is None:
        return ""
    parts = []
    for key, value in sorted(data.items(), key=lambda kv: kv[0] != "steps"):  # steps first
        if not (isinstance(value, list) and value
                               and all(isinstance(v, dict) for v in value)):
            continue
        columns = list(dict.fromkeys(k for v in value for k, x in v.items() if _scalar(x)))
        parts.append(f"<h3>{_esc(key)}</h3>\n" + _table(
            columns, [[v.get(c) for c in columns] for v in value]))
        nested = list(dict.fromkeys(k for v in value for k, x in v.items()
                                    if isinstance(x, dict)))
        for name in nested:
            flat = [flatten(v.get(name) or {}) for v in value]
            sub = list(dict.fromkeys(k for f in flat for k in f))
            first = columns[0] if columns else None
            rows = [[v.get(first) if first else i + 1, *(f.get(c) for c in sub)]
                    for i, (v, f) in enumerate(zip(value, flat))]
            shown = " open" if name == "peak_abs" else ""  # the per-step peaks
            parts.append(f"<details{shown}><summary>{_esc(key)}: {_esc(name)}</summary>\n"
                         + _table([first or "#", *sub], rows) + "</details>\n")
    return ("<h2>Tables of the record</h2>\n" + "".join(parts)) if parts else ""


def _settings(data: dict | None) -> str:
    """Every other scalar of the record (parameters, options, versions, ...), folded."""
    if data is None:
        return ""
    flat = flatten({k: v for k, v in data.items() if isinstance(v, dict)})
    if not flat:
        return ""
    return ("<details><summary>Everything else in the record (parameters, options, "
            "versions)</summary>\n" + _table(["key", "value"], [[k, v] for k, v in
                                                                 flat.items()])
            + "</details>\n")


def _markdown():
    """The markdown renderer: CommonMark with GitHub's tables, raw HTML escaped, and no
    images or links (nothing on the page refers outside it)."""
    from markdown_it import MarkdownIt
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    return md.disable(["image", "link", "autolink"])


def table_faults(text: str) -> list[tuple[int, int]]:
    """(cells, header cells) of every markdown table row of `text` whose count of cells
    (`climbot.io.markdown.table_columns`: an escaped \\| is inside a cell) is not its
    header's: a cell with a bare | in it."""
    from climbot.io.markdown import table_columns, tables
    faults = []
    for table in tables(text):
        try:
            counts = [table_columns(line) for line in table]
        except ValueError:  # a line that starts with | but does not end with one
            counts = [-1] * len(table)
        faults += [(c, counts[0]) for c in counts[2:] if c != counts[0]]
    return faults


def _reports(folder: Path) -> str:
    """Each markdown report, its headings moved under the page's, with a note above a
    table whose rows do not match its header."""
    parts = []
    md = _markdown()
    for path in sorted(folder.glob("*.md")):
        text = read_text_file(path, "a climbot markdown report")
        tokens = md.parse(text)
        for t in tokens:
            if t.type in ("heading_open", "heading_close"):
                t.tag = f"h{min(6, int(t.tag[1]) + 2)}"
        faults = table_faults(text)
        notes = (f'<p class="fault">{_esc(path.name)}: {len(faults)} table row(s) whose '
                 f"count of cells is not their header's (a | inside a cell that is not "
                 f"escaped as \\|): they are shown cut or padded to the header</p>\n"
                 ) if faults else ""
        parts.append(f'<section class="report"><h3>{_link(path.name)}</h3>\n{notes}'
                     f'<div class="scroll">{md.renderer.render(tokens, md.options, {})}'
                     f"</div></section>\n")
    return ("<h2>Reports</h2>\n" + "".join(parts)) if parts else ""


def _csv_tables(folder: Path, runs: dict) -> str:
    """Each CSV but the trajectory and those with a markdown twin, as a table, its floats
    to 6 digits; a cell that names a sub-run folder links to its page (those columns
    first)."""
    parts = []
    for path in sorted(folder.glob("*.csv")):
        if (path.name == "trajectory.csv" or path.with_suffix(".md").is_file()
                or path.stat().st_size > MAX_TABLE_BYTES):
            continue
        rows = list(csv.reader(io.StringIO(read_text_file(path, "a climbot CSV table"))))
        if not rows:
            continue
        header, body = rows[0], rows[1:]
        linked = [i for i in range(len(header)) if any(r[i:i + 1] and r[i] in runs
                                                       for r in body)]
        order = linked + [i for i in range(len(header)) if i not in linked]  # links first
        header = [header[i] for i in order]
        cells = [[_link(runs[c], c) if c in runs else _esc(_number(c))
                  for c in (row[i] if i < len(row) else "" for i in order)] for row in body]
        parts.append(f"<h3>{_link(path.name)}</h3>\n"
                     + _table(header, cells, frozenset(range(len(header)))))
    return "".join(parts)


def _summary_of_run(folder: Path) -> tuple[str, str, object]:
    """(command, status, J) of a run folder for an index row."""
    command, data = _record(folder)
    if _kind(folder) == "sweep":
        rows = _csv_rows(folder / "sweep.csv")
        good = sum(r.get("status") in GOOD for r in rows)
        return command, f"{good} of {len(rows)} points succeeded", None
    if data is None:
        return command, "", None
    status = data.get("status")
    if status is None and isinstance(data.get("best"), dict):
        best = data["best"]
        status = best.get("status", "") + ("" if best.get("valid", True) else " (invalid)")
    cycle = data.get("cycle") if isinstance(data.get("cycle"), dict) else {}
    return command, "" if status is None else str(status), cycle.get("J")


def _index(folder: Path, runs: list[Path], broken: dict) -> str:
    """The runs below the folder: a row each with its status, J and measures, linked to
    its page, and a row for each run whose record could not be read (`broken`: run ->
    why); then the folder's CSV tables, a cell that names a run linked to its page."""
    names = {run.name: f"{run.relative_to(folder).as_posix()}/{PAGE}" for run in runs}
    tables = _csv_tables(folder, names)
    if not runs and not broken:
        return ("<h2>Tables</h2>\n" + tables) if tables else ""
    rows = [[_esc(run.relative_to(folder).as_posix()), "", f'<span class="fail">'
             f"{_esc(why)}</span>", "", "", ""] for run, why in sorted(broken.items())]
    for run in runs:
        rel = run.relative_to(folder).as_posix()
        command, status, J = _summary_of_run(run)
        data = _record(run)[1] or {}
        measures = data.get("measures") or {}
        verified = verify_verdict(run)
        rows.append([_link(f"{rel}/{PAGE}", rel), _esc(command), _esc(status), _esc(_fmt(J)),
                     _esc(", ".join(f"{k} {_fmt(v)}" for k, v in measures.items())),
                     "" if verified is None else
                     f'<span class="{verified[1]}">'  # its first words: passed, not run, ...
                     f'{_esc(verified[0].split(":")[0].split(" (")[0])}</span>'])
    return "<h2>Index</h2>\n" + _table(["run", "command", "status", "J", "measures", "verify"],
                                       rows, frozenset(range(6))) + tables


def _figures(folder: Path) -> str:
    """Every PNG and GIF of the folder, sorted, embedded as a base64 data: URI and
    captioned with a link to its file."""
    parts = []
    for path in sorted(p for p in folder.iterdir() if p.suffix.lower() in PICTURES):
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(f'<figure><img src="data:{PICTURES[path.suffix.lower()]};base64,{data}" '
                     f'alt="{_esc(path.name)}"><figcaption>{_link(path.name)}</figcaption>'
                     f"</figure>\n")
    return ("<h2>Figures</h2>\n" + "".join(parts)) if parts else ""


def _files(folder: Path) -> str:
    """Every file and folder of the run folder (but the page and temporary files), each a
    relative link, with its size (files) or its count of entries (folders)."""
    rows = []
    for path in sorted(folder.iterdir()):
        if path.name == PAGE or path.name.startswith("."):
            continue
        if path.is_dir():
            size = f"{sum(not p.name.startswith('.') for p in path.iterdir())} entries"
            rows.append([_link(path.name + "/"), size])
        else:
            rows.append([_link(path.name), f"{path.stat().st_size:,} bytes"])
    return "<h2>Files</h2>\n" + _table(["file", "size"], rows, frozenset({0}))


def _up_link(folder: Path, up: str | None) -> str:
    """A link to the page of the run folder this one belongs to (`up`, else the nearest
    of the two folders above that has a page)."""
    if up is None:
        for rel, parent in (("..", folder.parent), ("../..", folder.parent.parent)):
            if is_run_folder(parent) and (parent / PAGE).is_file():
                up = f"{rel}/{PAGE}"
                break
    return f"<p>Part of {_link(up, 'the run above')}.</p>\n" if up else ""


def page_html(folder: Path, runs: list[Path], up: str | None = None,
              broken: dict | None = None) -> str:
    """The page of run folder `folder` (see the module doc), with an index of `runs` and
    of the runs whose record could not be read (`broken`: run -> why)."""
    folder = Path(folder)
    command, data = _record(folder)
    checks = verdicts(folder)
    failed = [what for what, _, state in checks if state == "fail"]
    warned = [what for what, _, state in checks if state == "warn"]
    overall = (f'<p class="overall fail">FAILED: {_esc(", ".join(failed))}</p>' if failed else
               f'<p class="overall warn">PASSED, with warnings: {_esc(", ".join(warned))}</p>'
               if warned else
               '<p class="overall pass">PASSED: every verdict below holds</p>' if checks else
               '<p class="overall">No verdict: the record holds no status</p>')
    rows = [[_esc(what), f'<span class="{state}">{_esc(text)}</span>']
            for what, text, state in checks]
    title = f"climbot {command}: {folder.name}"
    return "".join([
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n'
        f"<title>{_esc(title)}</title>\n<style>{STYLE}</style></head><body>\n",
        f"<h1>{_esc(title)}</h1>\n", _up_link(folder, up), overall, "\n<h2>Verdicts</h2>\n",
        ('<div class="verdicts">' + _table(["what", "verdict"], rows, frozenset({0, 1}))
         + "</div>") if rows else "",
        _key_numbers(data), _index(folder, runs, broken or {}), _figures(folder),
        _reports(folder), _list_tables(data), _settings(data), _files(folder),
        "</body></html>\n"])


def write_report_page(folder: Path, up: str | None = None) -> Path:
    """Write `folder`/report.html from the files in `folder` (module doc), after the
    pages of the run folders below it (`sub_runs`), which its index links; returns its
    path.  `up` is the link to the page of the folder above, for those.

    Raises:
        InputError: the folder's own record cannot be read (the message names it).
    """
    folder = Path(folder)
    runs, broken = [], {}
    for run in sub_runs(folder):
        depth = len(run.relative_to(folder).parts)
        try:
            write_report_page(run, "/".join([".."] * depth) + f"/{PAGE}")
            runs.append(run)
        except InputError as exc:  # its record cannot be read: the index says so
            broken[run] = f"unreadable: {exc}"
    path = folder / PAGE
    atomic_write_text(path, page_html(folder, runs, up, broken))
    return path


def refresh_verified(target: Path, files: list[Path]) -> list[Path]:
    """Rebuild the pages that show the verdicts of `climbot verify TARGET` on `files`:
    for each file, the topmost run folder that holds it at or below `target` (a folder;
    its index shows every run's verdict), or the file's own folder (a file target), if
    that is a run folder; returns the pages written."""
    top = Path(target).resolve()
    roots: list[Path] = []
    for file in files:
        folder = Path(file).resolve().parent
        chain = [folder, *folder.parents]
        if top.is_dir() and top in chain:
            chain = chain[:chain.index(top) + 1]
        else:
            chain = chain[:1]
        runs = [f for f in chain if is_run_folder(f)]
        if runs and runs[-1] not in roots:
            roots.append(runs[-1])
    pages = []
    for root in roots:
        try:
            pages.append(write_report_page(root))
        except InputError as exc:  # verify has said what is wrong with the file's summary
            log.warning("report.html not rebuilt in %s: %s", root, exc)
    return pages
