"""The HTML report (``pkmstiff report``): content against the library, self-containedness, the
command line, errors, and rendering in a real headless Chromium (the ``slow`` browser tests).

The browser tests need Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them) and
``selenium`` (the ``test`` extra). Without them they are skipped with the reason -- unless the
environment variable ``PKMSTIFF_REQUIRE_BROWSER=1`` is set (``.ci/run`` sets it), then they fail.
"""

from __future__ import annotations

import base64
import math
import os
import re
import shutil
import struct
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.report import (DEFAULT_DISPLACEMENT, ORTHOGLIDE_POINTS, build_report,
                             characteristic_points, format_number, write_report)

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
PRPAR = ROOT / "examples" / "orthoglide_3prpar.yaml"
STEWART = ROOT / "examples" / "gough_stewart_6ups.yaml"

BLOCKS = {"tran": (slice(0, 3), 1e4), "rot": (slice(3, 6), 1e7)}


# -- a small HTML reader ----------------------------------------------------------------------------
class Page(HTMLParser):
    """Collects every tag's attributes, the text, <img> sources, and the numeric cells of the
    report's matrices (table.mat) and vectors (table.vec) with their data- attributes."""

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.tags = []          # (tag, attrs dict)
        self.text = []
        self.tables = []        # (attrs of table.mat / table.vec, [[(cell text, data-value)]])
        self._table = None
        self._cell = None
        self.title = ""
        self._in_title = False
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        cls = a.get("class", "").split()
        if tag == "table" and ("mat" in cls or "vec" in cls):
            self._table = (a, [])
            self.tables.append(self._table)
        elif tag == "tr" and self._table is not None:
            self._table[1].append([])
        elif tag == "td" and self._table is not None:
            self._cell = [[], a.get("data-value")]
        elif tag == "title":
            self._in_title = True

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self._table[1][-1].append(("".join(self._cell[0]).strip(), self._cell[1]))
            self._cell = None
        elif tag == "table":
            self._table = None
        elif tag == "title":
            self._in_title = False

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell[0].append(data)
        if self._in_title:
            self.title += data

    def matrix(self, **data):
        """The cells (3x3 or 1x3) of the one table whose data- attributes match ``data``."""
        found = [rows for a, rows in self.tables
                 if all(a.get(f"data-{k}") == str(v) for k, v in data.items())]
        assert len(found) == 1, f"{len(found)} tables match {data}"
        return found[0]


def check_printed(text, value, scale, digits, block_max):
    """``text`` is ``value * scale`` rounded as the report prints it (or 0 for round-off)."""
    shown = float(text)
    v = value * scale
    # the report prints entries below report.ROUNDOFF = 1e-10 of the block's largest as 0: zeros
    # by symmetry come out at ~ 1e-16 of it (round-off), true couplings far above 1e-10; the
    # rounding check allows the printed half-ulp plus 1e-12 relative for the float's own error
    if abs(value) < 1e-10 * block_max:
        assert shown == 0.0, (text, value)
        return
    e = math.floor(math.log10(abs(v)))
    if -4 <= e < 6:
        ulp = 10.0 ** -max(digits - 1 - e, 0)
    else:
        ulp = 10.0 ** (e - digits + 1)
    assert abs(shown - v) <= 0.5 * ulp * (1 + 1e-9) + 1e-12 * abs(v), (text, v)


def png_size(data: bytes):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


# -- reports built once per module ----------------------------------------------------------------
@pytest.fixture(scope="module", autouse=True)
def _one_backend():
    """The report and the library values it is checked against on one backend (numpy): the
    dispatcher moves to the compiled kernels once the numpy time reaches their compilation's,
    which may fall between building a report and the test's own call (the two backends agree to
    ~1e-12 relative, above the repr round trip these tests compare at)."""
    from pkmstiff import _backends

    with _backends.backend("numpy"):
        yield


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    d = tmp_path_factory.mktemp("reports")
    one = write_report(d / "puu.html", [PUU], map_n=15)
    two = write_report(d / "compare.html", [PUU, PRPAR], map_n=15)
    return {"one": one, "two": two}


@pytest.fixture(scope="module")
def robots():
    return {"puu": pkmstiff.load(PUU), "prpar": pkmstiff.load(PRPAR)}


# -- numbers ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("v, digits, text", [
    (2.779322, 3, "2.78"), (-35.0, 3, "-35.0"), (1807.264, 4, "1807"), (0.0093333, 3, "0.00933"),
    (66.175, 3, "66.2"), (0.0, 3, "0"), (1.234e-7, 3, "1.23e-07"), (2.5e7, 3, "2.50e+07"),
    (-0.00004, 1, "-4e-05"), (123456.0, 3, "123456")])
def test_format_number(v, digits, text):
    assert format_number(v, digits) == text
    # rounding to `digits` significant digits: at most half a unit of the last digit
    assert float(format_number(v, digits)) == pytest.approx(v, rel=0.5 * 10 ** (1 - digits))


# -- content ----------------------------------------------------------------------------------------
def test_default_points_are_the_papers(robots):
    pts = characteristic_points([robots["puu"], robots["prpar"]])
    assert [label for label, _ in pts] == ["Q0", "Q1", "Q2"]
    np.testing.assert_array_equal(np.array([p for _, p in pts]),
                                  np.array([p for _, p in ORTHOGLIDE_POINTS]))


def test_points_from_the_workspace_when_the_defaults_are_unreachable():
    robot = pkmstiff.load(STEWART)
    defaults = np.array([p for _, p in ORTHOGLIDE_POINTS])
    reach = robot.posture(defaults, on_unreachable="mark").reachable
    assert not reach.all() or robot.stiffness(robot.posture(defaults)).singular.any()
    pts = characteristic_points([robot])
    # the home pose and one point along each of x, y, z (the 6-UPS translates along all three)
    assert [label for label, _ in pts] == ["Q0", "Q1", "Q2", "Q3"]
    P = np.array([p for _, p in pts])
    posture = robot.posture(P)  # raises if one is unreachable
    assert not robot.stiffness(posture).singular.any()
    assert len({tuple(p) for p in P}) == 4


@pytest.mark.parametrize("which", ["one", "two"])
def test_page_is_self_contained(reports, which):
    text = reports[which].read_text(encoding="utf-8")
    page = Page(text)
    assert page.title.startswith("Stiffness")
    n_img = 0
    for tag, a in page.tags:
        assert tag not in ("script", "link", "iframe", "object", "embed", "base"), tag
        for key in ("src", "href", "srcset", "data", "poster", "action"):
            if key in a:
                ref = a[key].strip()
                assert ref.startswith(("data:", "#")), f"<{tag} {key}={ref[:60]!r}>"
        if tag == "img":
            n_img += 1
            assert a["src"].startswith("data:image/png;base64,")
            w, h = png_size(base64.b64decode(a["src"].split(",", 1)[1]))
            assert w > 100 and h > 100
            assert a.get("alt")
    # no external reference anywhere outside the images' base64 (CSS url(), @import, fonts)
    stripped = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", stripped, re.I)
    assert "@import" not in stripped and "url(" not in stripped
    # bar chart, 2 plane maps (or 2 comparisons), the ellipsoids
    assert n_img == 4


@pytest.mark.parametrize("which", ["one", "two"])
def test_tables_equal_the_library(reports, robots, which):
    page = Page(reports[which].read_text(encoding="utf-8"))
    models = [robots["puu"]] + ([robots["prpar"]] if which == "two" else [])
    n_checked = 0
    for rid, robot in enumerate(models):
        for label, pos in ORTHOGLIDE_POINTS:
            posture = robot.posture(np.array(pos))
            C0 = robot.stiffness(posture).compliance
            C1 = robot.loaded(posture, displacement=DEFAULT_DISPLACEMENT).compliance
            for mode, C in (("unloaded", C0), ("loaded", C1)):
                for block, (b, scale) in BLOCKS.items():
                    cells = page.matrix(robot=rid, point=label, mode=mode, block=block)
                    B = C[b, b]
                    assert np.array(cells).shape == (3, 3, 2)
                    for i in range(3):
                        for j in range(3):
                            text, value = cells[i][j]
                            check_printed(text, B[i, j], scale, 3, np.abs(B).max())
                            # the full-precision value in the page: the same library call on the
                            # same posture, identical in practice; 1e-12 bounds the repr round trip
                            assert float(value) == pytest.approx(B[i, j], rel=1e-12,
                                                                 abs=1e-12 * np.abs(B).max())
                            n_checked += 1
    assert n_checked == len(models) * 3 * 2 * 2 * 9


@pytest.mark.parametrize("which", ["one", "two"])
def test_loaded_wrench_equals_the_library(reports, robots, which):
    page = Page(reports[which].read_text(encoding="utf-8"))
    models = [robots["puu"]] + ([robots["prpar"]] if which == "two" else [])
    for rid, robot in enumerate(models):
        for label, pos in ORTHOGLIDE_POINTS:
            W = robot.loaded(robot.posture(np.array(pos)), displacement=DEFAULT_DISPLACEMENT).wrench
            for quantity, part in (("F", W[:3]), ("M", W[3:])):
                (row,) = page.matrix(robot=rid, point=label, quantity=quantity)
                assert len(row) == 3
                for (text, value), v in zip(row, part):
                    # as for the matrices: identical calls, repr round trip; abs 1e-9 N (N mm)
                    # for the moments that vanish by symmetry (round-off ~ 1e-10)
                    assert float(value) == pytest.approx(v, rel=1e-12, abs=1e-9)
                    check_printed(text, v, 1.0, 4, np.abs(part).max())
    text = "".join(page.text)
    assert "Table 1" in text and ("Table 3" if which == "two" else "Table 2") in text


def test_model_summary(reports):
    text = "".join(Page(reports["two"].read_text(encoding="utf-8")).text)
    # the actuator's virtual spring as the file gives it, to four significant digits, in the file's
    # force / length units (read with plain yaml)
    data = yaml.safe_load(PUU.read_text())
    k = data["chains"][0]["elements"][0]["stiffness"]
    actuator = f"{k:.4g} {data['units']['force']}/{data['units']['length']}"
    for needle in ("Orthoglide 3-PUU", "Orthoglide 3-PRPaR", "length mm, force N", "x, y, z",
                   "parallelogram", actuator, "actuator tx", "Comparison", "ratio A/B"):
        assert needle in text, needle


def test_custom_points_unreachable_point_and_no_loaded(robots):
    text = build_report([PUU], points=[("P", (10.0, -20.0, 30.0)), (5000.0, 0.0, 0.0)],
                        displacement=None, maps=False)
    page = Page(text)
    robot = robots["puu"]
    C = robot.stiffness(robot.posture(np.array([10.0, -20.0, 30.0]))).compliance
    cells = page.matrix(robot=0, point="P", mode="unloaded", block="rot")
    for i in range(3):
        for j in range(3):
            check_printed(cells[i][j][0], C[3 + i, 3 + j], 1e7, 3, np.abs(C[3:, 3:]).max())
    body = "".join(page.text)
    assert "Point Q1" in body and "unreachable" in body  # labelled by position in the list
    assert "Loaded mode" not in body and not any(a.get("data-mode") == "loaded" for _, a in page.tags)
    assert not any(t == "img" and "map" in a.get("alt", "") for t, a in page.tags)


# -- command line -----------------------------------------------------------------------------------
def test_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "cmp.html"
    pts = tmp_path / "points.txt"
    pts.write_text("# label x y z\nQ0 0 0 0\nQ2, 126.35, 126.35, 126.35\n")
    rc = main(["report", str(PUU), str(PRPAR), "-o", str(out), "--points", str(pts),
               "--point", "-73.65", "-73.65", "-73.65", "--displacement", "0.2", "0", "0", "0", "0", "0",
               "--no-maps", "--digits", "4", "--title", "My comparison"])
    assert rc == 0
    assert re.fullmatch(rf"wrote {re.escape(str(out))} \(\d+ kB\)\n", capsys.readouterr().out)
    page = Page(out.read_text(encoding="utf-8"))
    assert page.title == "My comparison"
    robot = pkmstiff.load(PRPAR)
    posture = robot.posture(np.full(3, -73.65))
    W = robot.loaded(posture, displacement=[0.2, 0, 0, 0, 0, 0]).wrench
    (row,) = page.matrix(robot=1, point="Q1", quantity="F")  # the --point takes the free label
    for (text, value), v in zip(row, W[:3]):
        # identical calls (see above)
        assert float(value) == pytest.approx(v, rel=1e-12)
        check_printed(text, v, 1.0, 5, np.abs(W[:3]).max())
    cells = page.matrix(robot=0, point="Q0", mode="unloaded", block="tran")
    # C_xx of the 3-PUU at Q0 from the library's stiffness, printed in units of 1e-4 mm/N to four
    # significant digits (--digits 4): e.g. "2.780", trailing zeros kept
    puu = pkmstiff.load(PUU)
    C = puu.stiffness(puu.posture(np.zeros(3))).compliance[:3, :3]
    text = cells[0][0][0]
    check_printed(text, C[0, 0], 1e4, 4, np.abs(C).max())
    assert 1 <= C[0, 0] * 1e4 < 10 and re.fullmatch(r"\d\.\d{3}", text), text


def test_cli_installed_script(tmp_path):
    exe = shutil.which("pkmstiff")
    if exe is None:
        pytest.skip("the pkmstiff script is not on PATH")
    out = tmp_path / "r.html"
    res = subprocess.run([exe, "report", str(PUU), "-o", str(out), "--no-maps", "--no-loaded"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    # stderr: only the note on how the default points were chosen
    assert out.stat().st_size > 1000
    assert res.stderr == ("pkmstiff: note: characteristic points: the paper's Orthoglide points "
                          "Q0-Q2 (the robot is translational with its home point at Q0 and "
                          "reaches them), rotation 0\n"), res.stderr


@pytest.mark.parametrize("args, message", [
    (["missing.yaml"], r"missing\.yaml: cannot read robot file"),
    ([str(PUU), "missing2.yaml"], r"missing2\.yaml: cannot read robot file"),
    ([str(PUU), "-o", "no/such/dir/r.html"], r"directory no/such/dir does not exist"),
    ([str(PUU), "--points", "nofile.txt"], r"nofile\.txt: cannot read points file"),
    ([str(PUU), "--map-n", "2"], r"--map-n must be at least 3"),
    ([str(PUU), "--digits", "0"], r"digits must be between 1 and 12"),
])
def test_cli_errors_one_line(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    rc = main(["report"] + args)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("pkmstiff: error: "), err
    assert re.search(message, err), err
    assert not (tmp_path / "report.html").exists()


def test_cli_bad_points_file(tmp_path, capsys):
    pts = tmp_path / "p.txt"
    pts.write_text("1 2\n")
    assert main(["report", str(PUU), "--points", str(pts), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 1: expected 'X Y Z' or 'LABEL X Y Z'" in err


def test_cli_usage_error_exit_status(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["report", str(PUU), "--point", "1", "2"])
    assert exc.value.code == 2


def test_duplicate_point_labels_refused():
    with pytest.raises(pkmstiff.PkmstiffError, match="repeated: A"):
        characteristic_points([PUU], [("A", (0, 0, 0)), ("A", (1, 1, 1))])


def test_more_than_two_robots_refused():
    with pytest.raises(pkmstiff.PkmstiffError, match="one or two robots"):
        build_report([PUU, PUU, PUU])


# -- the browser ------------------------------------------------------------------------------------
CHROME_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--disable-extensions", "--disable-default-apps",
                "--hide-scrollbars", "--window-size=1280,900", "--lang=en-US")


def _browser_or_reason():
    """(chromium path, chromedriver path) or the reason why the browser cannot run."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return None, "selenium is not installed (pip install -e '.[test]')"
    chrome = os.environ.get("CHROME_BIN") or next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
    driver = os.environ.get("CHROMEDRIVER") or shutil.which("chromedriver")
    if not chrome or not driver:
        return None, ("headless Chromium is not installed (Debian: apt-get install chromium "
                      "chromium-driver; or set CHROME_BIN and CHROMEDRIVER)")
    return (chrome, driver), None


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium driven by chromedriver (selenium), fresh profile, no network use."""
    paths, reason = _browser_or_reason()
    if paths is None:
        if os.environ.get("PKMSTIFF_REQUIRE_BROWSER") == "1":
            pytest.fail(f"browser test required (PKMSTIFF_REQUIRE_BROWSER=1) but {reason}")
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chrome, driver_path = paths
    profile = tempfile.mkdtemp(prefix="pkmstiff-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = chrome
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # an explicit chromedriver path: selenium's driver manager (which would use the network) is not run
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    driver.set_page_load_timeout(120)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _open(browser, path):
    browser.get(path.resolve().as_uri())
    browser.execute_script("return document.readyState")
    # wait until every image finished decoding (data: URIs load synchronously, but be safe)
    browser.execute_async_script("""
        const done = arguments[arguments.length - 1];
        Promise.all(Array.from(document.images).map(i => i.decode().catch(() => null)))
               .then(() => done(true));""")
    return browser.get_log("browser")


@pytest.mark.slow
@pytest.mark.parametrize("which", ["one", "two"])
def test_report_renders_in_chromium(browser, reports, which, tmp_path):
    logs = _open(browser, reports[which])
    errors = [e for e in logs if e.get("level") == "SEVERE"]
    assert not errors, errors
    title = browser.title
    assert title.startswith("Stiffness report" if which == "one" else "Stiffness comparison")
    body = browser.find_element("tag name", "body").text
    for needle in ("Models", "Compliance tables", "Point Q0", "Point Q2", "Loaded mode",
                   "Orthoglide 3-PUU", "Figures"):
        assert needle in body, needle
    if which == "two":
        assert "Orthoglide 3-PRPaR" in body and "Comparison" in body
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight,"
        " i.getBoundingClientRect().width, i.alt])")
    assert len(images) >= 4
    for complete, nw, nh, shown, alt in images:
        assert complete and nw > 0 and nh > 0 and shown > 100, (alt, nw, nh, shown)
    # nothing was fetched but the page itself (images are data: URIs, not resources)
    resources = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name)")
    assert all(r.startswith(("file:", "data:")) for r in resources), resources
    # the tables are laid out, visible, and the page does not overflow sideways at 1280 px
    mats = browser.execute_script(
        "return Array.from(document.querySelectorAll('table.mat')).map(t => {"
        " const r = t.getBoundingClientRect(); return [r.width, r.height]; })")
    assert len(mats) == (12 if which == "one" else 24)
    assert all(w > 60 and h > 30 for w, h in mats), mats
    overflow = browser.execute_script(
        "return document.documentElement.scrollWidth - document.documentElement.clientWidth")
    assert overflow <= 1
    # a screenshot of the top of the page, for a human look (kept with --basetemp)
    shot = tmp_path / f"report-{which}.png"
    assert browser.save_screenshot(str(shot))
    w, h = png_size(shot.read_bytes())
    assert w >= 1000 and h >= 600
    keep = os.environ.get("PKMSTIFF_SCREENSHOT_DIR")
    if keep:
        height = browser.execute_script("return document.documentElement.scrollHeight")
        browser.set_window_size(1280, min(int(height) + 100, 16000))
        browser.save_screenshot(str(Path(keep) / f"report-{which}-full.png"))
        browser.set_window_size(1280, 900)


@pytest.mark.slow
def test_browser_reports_console_errors(browser, tmp_path):
    """The check itself works: a page with a failing image and a console error is caught."""
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><title>bad</title><img src='missing.png'>"
                   "<script>console.error('boom')</script>")
    logs = _open(browser, bad)
    assert any("boom" in e["message"] for e in logs if e["level"] == "SEVERE")
    assert browser.execute_script("return document.images[0].naturalWidth") == 0

