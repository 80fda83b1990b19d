"""Shared helpers: random states of the grasped robot that satisfy the grasps exactly."""

from __future__ import annotations

import os

import numpy as np
import pytest

from climbot import home_pose, model_for
from climbot.model.closure import (UnreachableError, close_chain_closed_form, close_chain_newton,
                                   dependent_indices)
from climbot.model.dynamics import PAIRS
from climbot.model.kinematics import MOTOR_OF
from climbot.model.params import Params

# The suite builds many small NLPs of different structures.  Compiling each (the "auto"
# backend's choice where gcc exists) would cost more than interpreting it, so the suite
# interprets them, commands run in subprocesses included; the compiled backend has tests
# of its own, which name it.
os.environ.setdefault("CLIMBOT_BACKEND", "sx")

PASSIVE_CHOICES = {pair: tuple(MOTOR_OF[k] for k in pair) for pair in PAIRS}
"""The paper's design space: one of the two grasping motors is passive."""


@pytest.fixture(scope="session")
def model():
    return model_for()


@pytest.fixture(scope="session")
def paper_baselines():
    """{variant: the paper's baseline cycle} for the default robot, truss and options
    (201 samples per step), planned once for every module that compares with it.  The
    trajectories are shared: copy an array before changing it."""
    from climbot.sim.baseline import BaselineOptions, plan_baseline
    return {v: plan_baseline(Params(), BaselineOptions(variant=v))
            for v in ("literal", "consistent")}


@pytest.fixture(scope="session")
def baseline_command_files(tmp_path_factory):
    """The folder that `climbot baseline --samples 41` writes, made once for the modules
    that read its files.  Leave it as it is: a module that writes beside the files (or
    changes them) works on a copy (`shutil.copytree`)."""
    from climbot.cli import main
    out = tmp_path_factory.mktemp("baseline-command") / "base"
    assert main(["baseline", "--out", str(out), "--samples", "41", "-q"]) == 0
    return out


def random_configuration(model, pair: str, rng: np.random.Generator):
    """A random reachable configuration of `pair` and its anchors.

    A random pose near home (any chassis angle, jacks within stroke) fixes the
    anchors; the active coordinates are then perturbed and the chain closed
    again, so the returned q is a closure solution, not the sample itself.
    """
    passive = PASSIVE_CHOICES[pair][int(rng.integers(2))]
    while True:
        q = home_pose()
        q[0:2] += rng.uniform(-0.3, 0.3, 2)
        q[2] = rng.uniform(-np.pi, np.pi)
        q[3:6] = rng.uniform(0.0, 0.1, 3)
        q[6:9] += rng.uniform(-0.6, 0.6, 3)
        anchors = np.asarray(model.grippers(q))[:, ["abc".index(k) for k in pair]].T.ravel()
        trial = q.copy()
        for i in (3, 4, 5, 6, 7, 8):
            trial[i] += rng.uniform(-0.01, 0.01)
        try:
            q = close_chain_closed_form(model, pair, anchors, trial, passive)
        except UnreachableError:
            continue
        a_dep = np.asarray(model.grasp(pair).jacobian(q))[:, dependent_indices(passive)]
        if np.linalg.svd(a_dep, compute_uv=False).min() > 0.03:  # clear of singular poses
            return q, anchors, passive


def random_state(model, pair: str, rng: np.random.Generator):
    """(q, qd, qdd, anchors, passive) with q, qd and qdd all consistent with the grasps."""
    q, anchors, passive = random_configuration(model, pair, rng)
    grasp = model.grasp(pair)
    a = np.asarray(grasp.jacobian(q))
    null = np.linalg.svd(a)[2][4:].T
    qd = null @ rng.normal(size=5)
    drift = np.asarray(grasp.drift(q, qd)).ravel()
    qdd = -np.linalg.pinv(a) @ drift + null @ rng.normal(size=5)
    return q, qd, qdd, anchors, passive


def newton_close(model, pair, anchors, q, passive):
    return close_chain_newton(model, pair, anchors, q, passive)


def assert_picture(path, min_px: int = 300) -> None:
    """`path` is a PNG that decodes to at least `min_px` pixels a side with data drawn on
    it: at least 1 % of its pixels differ from the corner's colour, and at least 100 are in
    colour (channels 40 of 255 apart).  A file that is not a PNG, a blank canvas, or axes
    with their frames, ticks and labels but no curve (all grey) fail; climbot's figures
    have 400 (a sweep of one point: five dots) to 70 000 pixels in colour."""
    import matplotlib.image as mpimg
    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) >= min_px, (path, img.shape)
    rgb = np.round(img[..., :3] * 255).astype(np.int16).reshape(-1, 3)
    drawn = np.any(rgb != rgb[0], axis=1).mean()
    coloured = int(np.count_nonzero(np.ptp(rgb, axis=1) > 40))
    assert drawn > 0.01 and coloured >= 100, (path, drawn, coloured)


def assert_tables(folder, at_least: int = 1) -> int:
    """Every markdown table of every `*.md` under `folder` has, in each row, as many cells
    as its header (a `|` inside a cell that is not escaped adds one), and a rule row of
    as many; at least `at_least` tables in all.  Returns how many there were."""
    from pathlib import Path

    from climbot.io.markdown import table_columns, tables
    count = 0
    for path in sorted(Path(folder).rglob("*.md")):
        for table in tables(path.read_text()):
            width = table_columns(table[0])
            assert set(table[1].strip().strip("|").split("|")) == {"---"}, (path, table[1])
            for line in table:
                assert table_columns(line) == width, (path, table[0], line)
            count += 1
    assert count >= at_least, (folder, count)
    return count


def rk4_misses(seg, params, substeps=40):
    """Per interval of a collocated segment: the largest |q| and |q̇| miss at the next
    node, and the held grippers' largest drift from the next node's (m), by fixed-step
    RK4 (`substeps` per interval) on the bound forward dynamics from each node, with
    Hermite-Simpson's quadratic effort interpolant: the independent replay that
    climbot.model.resolution's CVODES estimate is checked against."""
    model = model_for(params)
    fd = model.forward_dynamics_function(seg.grasping)
    held = ["abc".index(k) for k in seg.grasping]
    out = []
    for i in range((len(seg.t) - 1) // 2):
        t0, h = seg.t[2 * i], seg.t[2 * i + 2] - seg.t[2 * i]
        u0, um, u1 = seg.u[2 * i], seg.u[2 * i + 1], seg.u[2 * i + 2]

        def f(x, t):
            s = (t - t0) / h
            u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
            qdd = np.asarray(fd(x[:9], x[9:], u, np.zeros(3))[0]).ravel()
            return np.concatenate([x[9:], qdd])

        x, t, dt = np.concatenate([seg.q[2 * i], seg.qd[2 * i]]), t0, h / substeps
        for _ in range(substeps):
            k1 = f(x, t)
            k2 = f(x + dt / 2 * k1, t + dt / 2)
            k3 = f(x + dt / 2 * k2, t + dt / 2)
            k4 = f(x + dt * k3, t + dt)
            x, t = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
        end = seg.q[2 * i + 2]
        drift = (np.asarray(model.grippers(x[:9])) - np.asarray(model.grippers(end)))[:, held]
        out.append((np.abs(x[:9] - end).max(), np.abs(x[9:] - seg.qd[2 * i + 2]).max(),
                    np.linalg.norm(drift, axis=0).max()))
    return np.array(out)


# -- report.html: the page's own checks, and headless Chromium -------------------------

CHROMIUM = "/usr/bin/chromium"
"""Debian's Chromium (`apt-get install chromium`; .ci/run installs it)."""

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def _parse_page(text: str) -> dict:
    """The parts of a report.html the checks read: every src and href, every table as
    rows of cell counts, and the verdict rows {what: (verdict, state)}."""
    from html.parser import HTMLParser

    class Page(HTMLParser):
        def __init__(self):
            super().__init__()
            self.refs, self.tables, self.verdicts, self.overall = [], [], {}, None
            self.row, self.cell, self.state, self.tags = None, None, None, []
            self.verdict_table = None

        def handle_starttag(self, tag, attrs):
            attrs = dict(attrs)
            self.tags.append(tag)
            for name in ("src", "href"):
                if name in attrs:
                    self.refs.append((tag, name, attrs[name]))
            if tag == "table":
                self.tables.append([])
            elif tag == "tr":
                self.row = []
                self.tables[-1].append(self.row)
            elif tag in ("td", "th"):
                self.cell = ""
            elif tag == "span" and self.cell is not None:
                self.state = attrs.get("class")
            elif tag == "p" and "overall" in attrs.get("class", ""):
                self.overall = attrs["class"].split()[-1]
            elif tag == "div" and attrs.get("class") == "verdicts":
                self.verdict_table = len(self.tables)  # the next table

        def handle_endtag(self, tag):
            if tag in ("td", "th") and self.row is not None:
                self.row.append((self.cell, self.state))
                self.cell, self.state = None, None

        def handle_data(self, data):
            if self.cell is not None:
                self.cell += data

    parser = Page()
    parser.feed(text)
    rows = [] if parser.verdict_table is None else parser.tables[parser.verdict_table][1:]
    parser.verdicts = {row[0][0]: (row[1][0], row[1][1]) for row in rows}
    return {"refs": parser.refs, "tables": [[len(r) for r in t] for t in parser.tables],
            "verdicts": parser.verdicts, "overall": parser.overall, "tags": parser.tags}


SUCCESS = ("ok", "climbed", "Solve_Succeeded")
"""The statuses a page may show as a success: a run's, a sweep point's, IPOPT's."""


def assert_verdicts_match(page, parsed: dict) -> None:
    """The verdicts of report.html `page` (parsed) are those of the files beside it: the
    summary's status (and reason), the best solve's IPOPT status and climbot's checks, a
    flight's climb, verify.json's verdict, a sweep's count of points per status in
    sweep.csv, a design's status, a Pareto front's valid points; the page says FAILED
    exactly when one of them failed."""
    import csv
    import json
    folder = page.parent
    verdicts, failed = parsed["verdicts"], []

    def expect(what, good, starts=None):
        text, state = verdicts[what]
        assert state == ("pass" if good else "fail"), (page, what, text, state)
        assert starts is None or text.startswith(starts), (page, what, text, starts)
        failed.extend([] if good else [what])

    if (folder / "summary.json").is_file():
        summary = json.loads((folder / "summary.json").read_text())
        if "status" in summary:
            expect("status", summary["status"] in SUCCESS, summary["status"])
            assert summary.get("reason", "") in verdicts["status"][0]
        if "status" in summary.get("best", {}):
            best = summary["best"]  # IPOPT's own success flag, where recorded
            expect("solver status", best.get("success", best["status"] in SUCCESS),
                   best["status"])
            expect("climbot's checks of the solve", summary["best"]["valid"])
        if "climbed" in summary:
            expect("flown", summary["climbed"], "yes")
        elif isinstance(summary.get("flight"), dict):  # --fly: the flight's own verdict
            expect("flown", summary["flight"]["flies"], "flown on MuJoCo")
        if "capsules_overlap" in summary.get("clearance", {}):
            overlap = summary["clearance"]["capsules_overlap"]
            if summary["params"]["collision"]["enabled"]:
                expect("limbs apart", not overlap)
            else:  # the run let them overlap: said, not a failure
                assert verdicts["limbs apart"][1] == ("warn" if overlap else "pass")
        if summary.get("resolution", {}).get("steps"):  # integrated from sample to sample
            expect("motion resolved between the samples", summary["resolution"]["resolved"])
        if "actuators" in summary.get("actuators", {}):
            expect("actuators within their limits", not any(
                a["over_limit"] for a in summary["actuators"]["actuators"].values()))
    verified, trajectory = folder / "verify.json", folder / "trajectory.csv"
    if verified.is_file() and trajectory.is_file() and (
            verified.stat().st_mtime_ns < trajectory.stat().st_mtime_ns):
        assert verdicts["verify (MuJoCo replay)"][1] == "warn"  # of an earlier trajectory
    elif verified.is_file():
        passed = json.loads(verified.read_text())["passed"]
        expect("verify (MuJoCo replay)", passed, "passed" if passed else "FAILED")
    if (folder / "sweep.csv").is_file() and not (folder / "summary.json").is_file():
        rows = list(csv.DictReader((folder / "sweep.csv").open()))
        text, state = verdicts["points"]
        good = sum(r["status"] in SUCCESS for r in rows)
        assert text.startswith(f"{good} of {len(rows)} "), (page, text)
        for status in {r["status"] for r in rows}:
            assert f"{sum(r['status'] == status for r in rows)} {status}" in text
        assert state == ("pass" if good == len(rows) else "warn" if good else "fail")
        failed.extend([] if good else ["points"])
    if (folder / "design.json").is_file():
        design = json.loads((folder / "design.json").read_text())
        expect("design status", design["status"] == "ok", design["status"])
        if "reproduced" in design:
            expect("design reproduced by its fixed-design solve", design["reproduced"])
        if "flight" in design:  # design --fly
            flies = [f["flies"] for f in design["flight"].values()]
            expect("cases flown on MuJoCo", all(flies), f"{sum(flies)} of {len(flies)} fly")
    if (folder / "pareto.json").is_file():
        front = json.loads((folder / "pareto.json").read_text())
        expect("valid points", all(p["valid"] for p in front["points"]))
    assert (parsed["overall"] == "fail") == bool(failed), (page, parsed["overall"], failed)


def check_report_page(page) -> dict:
    """`page` (a report.html) is self-contained and whole: no src or href leaves the
    folder (no scheme, no absolute path) but the images' data: URIs, each of which
    decodes to a valid PNG or GIF of its own type; every link names a file or folder
    that exists; every table's rows have as many cells as its header; it has no <script>
    and no external style; the markdown reports it renders have consistent tables
    (`assert_tables`); and its verdicts are the files' (`assert_verdicts_match`).  Returns
    the parsed page (`_parse_page`)."""
    import base64
    import io
    from pathlib import Path
    from urllib.parse import unquote

    from PIL import Image
    page = Path(page)
    parsed = _parse_page(page.read_text())
    for tag, _, value in parsed["refs"]:
        if tag == "img":
            head, _, data = value.partition(",")
            assert head in ("data:image/png;base64", "data:image/gif;base64"), (page, head)
            img = Image.open(io.BytesIO(base64.b64decode(data, validate=True)))
            img.verify()
            assert img.format == head[len("data:image/"):-len(";base64")].upper()
            continue
        assert ":" not in value and not value.startswith(("/", "\\")), (page, tag, value)
        assert (page.parent / unquote(value)).exists(), (page, value)
    assert not {"script", "link", "iframe", "object"} & set(parsed["tags"]), page
    for table in parsed["tables"]:
        assert len(set(table)) == 1, (page, table)
    if list(page.parent.glob("*.md")):
        assert_tables(page.parent)
    assert_verdicts_match(page, parsed)
    return parsed


def check_in_browser(folder) -> int:
    """Open every report.html at or below `folder` in headless Chromium (Playwright,
    Debian's /usr/bin/chromium): after `check_report_page`, the page loads with no console
    error and no page error, requests nothing but itself, every image is complete with a
    natural width, and its screenshot (the top SHOT_HEIGHT px) is not blank
    (`assert_picture`).  Skips when Chromium or Playwright is missing, and fails instead
    when CI is set.  Returns how many pages it opened."""
    import tempfile
    from pathlib import Path
    pages = sorted(Path(folder).rglob("report.html"))
    assert pages, f"no report.html in {folder}"
    for page in pages:
        check_report_page(page)
    missing = None
    if not Path(CHROMIUM).is_file():
        missing = f"{CHROMIUM} is not installed (apt-get install chromium)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            missing = "the playwright package is missing (pip install '.[test]')"
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI needs the browser check: {missing}")
        pytest.skip(missing)
    from playwright.sync_api import sync_playwright
    # one browser per call, closed before it returns: no process outlives the check
    with sync_playwright() as pw, tempfile.TemporaryDirectory() as shots:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            for k, page in enumerate(pages):
                _open_in(browser, page, Path(shots) / f"{k}.png")
        finally:
            browser.close()
    return len(pages)


SHOT_HEIGHT = 2400
"""The screenshot's height at most, px: the verdicts, numbers and first figures (a
whole page of figures is many times this, and slow to decode)."""


def _open_in(browser, path, shot) -> None:
    url = path.resolve().as_uri()
    tab = browser.new_page(viewport={"width": 1200, "height": 900})
    errors, elsewhere = [], []
    tab.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    tab.on("pageerror", lambda exc: errors.append(str(exc)))

    def only_the_page(route):
        if route.request.url == url:
            route.continue_()
        else:
            elsewhere.append(route.request.url)
            route.abort()

    tab.route("**/*", only_the_page)
    tab.goto(url, wait_until="load")
    images = tab.evaluate("Array.from(document.images, i => [i.alt, i.complete, "
                          "i.naturalWidth])")
    broken = [alt for alt, complete, width in images if not (complete and width > 0)]
    height = min(SHOT_HEIGHT, tab.evaluate("document.documentElement.scrollHeight"))
    tab.screenshot(path=str(shot), full_page=True,
                   clip={"x": 0, "y": 0, "width": 1200, "height": height})
    tab.close()
    assert not broken, (path, broken)
    assert not errors, (path, errors)
    assert not elsewhere, (path, elsewhere)
    assert_picture(shot)
