"""The HTML match browser: the page generator, the ``view`` command, and the page itself in
a real headless Chromium (Debian's ``chromium`` and ``chromium-driver``, installed by
.ci/run). Without them the browser tests skip with a reason, unless
SEQSLAM_RS_REQUIRE_BROWSER=1 (CI) makes that a failure; SEQSLAM_RS_NO_BROWSER=1 skips them
explicitly."""

from __future__ import annotations

import base64
import csv
import json
import os
import re
import shutil

import cv2
import numpy as np
import pytest

from seqslam_rs import _core, groundtruth, match
from seqslam_rs.cli import main
from seqslam_rs.viewer import crop_half_width, write_html


def _data(page: str) -> dict:
    m = re.search(r'<script id="data" type="application/json">(.*?)</script>', page, re.S)
    assert m, "no data block"
    return json.loads(m.group(1))


@pytest.fixture(scope="module")
def run():
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 256, (90, 32, 64), dtype=np.uint8)
    qry = np.clip(ref.astype(int) + rng.integers(-60, 60, ref.shape), 0, 255).astype(np.uint8)
    qry[40:50] = rng.integers(0, 256, (10, 32, 64), dtype=np.uint8)  # lost: wrong matches
    r = match(ref, qry, ds=6, keep_matrices=True)
    return ref, qry, r, groundtruth.aligned(90, 90)


def test_page_content(run, tmp_path):
    ref, qry, r, gt = run
    p = write_html(tmp_path / "p.html", r, ref, qry, gt, tolerance=1, title="a run")
    page = p.read_text()
    d = _data(page)
    assert d["reference_index"] == r.reference_index.tolist()
    assert d["matched"] == r.matched.tolist()
    assert d["n_reference"] == 90 and d["n_query"] == 90
    ok = (r.reference_index >= 0) & (np.abs(r.reference_index - np.arange(90)) <= 1)
    assert d["correct"] == [bool(x) for x in ok]
    assert [m["name"] for m in d["matrices"]] == ["difference", "normalised"]
    values = np.frombuffer(base64.b64decode(d["matrices"][1]["values"]), "<f4").reshape(90, 90)
    np.testing.assert_array_equal(values, r.normalised)  # small: exact cells, no pooling
    h = crop_half_width(_core.trajectories(r.params.compiled))
    assert d["crop"]["half"] == h >= 6
    crop = np.frombuffer(base64.b64decode(d["crop"]["values"]), "<f4").reshape(90, 2 * h + 1, 6)
    j = 60
    k = r.reference_index[j]
    # rows = references k - h ..= k + h, columns = queries j - 5 ..= j (trailing window)
    np.testing.assert_array_equal(crop[j], r.normalised[k - h:k + h + 1, j - 5:j + 1])
    assert d["pr"] is not None and 0 <= d["pr"]["at"][0] <= 1
    for name in ("reference_frames", "query_frames", "reference_templates", "query_templates"):
        img = cv2.imread(str(tmp_path / d["sheets"][name]), cv2.IMREAD_UNCHANGED)
        assert img.shape == (2 * 32, 64 * 64)  # 90 frames in rows of 64
    sheet = cv2.imread(str(tmp_path / d["sheets"]["query_frames"]), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(sheet[32:64, 64 * 5:64 * 6], qry[64 + 5])


def test_large_matrices_are_pooled(tmp_path):
    rng = np.random.default_rng(1)
    ref = rng.integers(0, 256, (700, 16, 32), dtype=np.uint8)
    r = match(ref, ref, ds=5, keep_matrices=True)
    d = _data(write_html(tmp_path / "big.html", r, max_side=300).read_text())
    m = d["matrices"][0]
    assert (m["step_r"], m["step_c"]) == (3, 3) and m["shape"] == [234, 234]
    assert d["sheets"] == {}  # no frames given


def test_escaping_and_no_external_urls(run, tmp_path):
    ref, qry, r, gt = run
    evil = '</script><script>alert("x")</script> & <b>'
    p = write_html(tmp_path / "e.html", r, ref, qry, gt, title=evil,
                   query_names=[evil] * 90, reference_names=[f"r{i}" for i in range(90)])
    page = p.read_text()
    assert "<script>alert" not in page and "</script><script>" not in page
    assert _data(page)["names"]["query"][0] == evil  # intact once parsed
    assert "&lt;b&gt;" in page  # the title, escaped
    assert not re.search(r"\b(https?|ftp|wss?):", page, re.I)  # nothing fetched from elsewhere
    for target in re.findall(r"(?:src|href)\s*=\s*[\"']([^\"']*)", page):
        assert target.startswith("data:"), target  # no external script, style or image


def test_bad_arguments(run, tmp_path):
    ref, qry, r, gt = run
    with pytest.raises(ValueError, match="query: expected 90 frames"):
        write_html(tmp_path / "x.html", r, ref, qry[:5])
    with pytest.raises(ValueError, match="reference: expected grey uint8"):
        write_html(tmp_path / "x.html", r, ref.astype(np.float32), qry)
    with pytest.raises(ValueError, match="ground_truth: expected 90 queries"):
        write_html(tmp_path / "x.html", r, ref, qry, groundtruth.aligned(90, 80))


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """A small real run of the command line: frames on disk, match --html, and view."""
    t = tmp_path_factory.mktemp("view")
    rng = np.random.default_rng(2)
    ref = rng.integers(0, 256, (70, 32, 64), dtype=np.uint8)
    qry = np.clip(ref.astype(int) + rng.integers(-50, 50, ref.shape), 0, 255).astype(np.uint8)
    qry[30:38] = rng.integers(0, 256, (8, 32, 64), dtype=np.uint8)
    for name, frames in (("ref", ref), ("qry", qry)):
        (t / name).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(t / name / f"img{i}.png"), f)
    assert main(["match", str(t / "ref"), str(t / "qry"), "--gt", "aligned", "--out",
                 str(t / "run"), "--html", "-q", "--set", "ds=6"]) == 0
    assert main(["view", str(t / "run"), "--out", str(t / "viewed.html"), "-q"]) == 0
    with open(t / "run" / "matches.csv") as fh:
        rows = list(csv.DictReader(fh))
    return t, rows


def test_match_html_and_view_agree(outputs):
    t, rows = outputs
    a = _data((t / "run" / "index.html").read_text())
    b = _data((t / "viewed.html").read_text())
    for key in ("reference_index", "matched", "correct", "truth", "score"):
        assert a[key] == b[key], key
    assert a["reference_index"] == [int(r["reference"]) for r in rows]
    assert (t / "run" / "index_files" / "query_frames.png").is_file()
    assert json.loads((t / "run" / "summary.json").read_text())["files"].count("index.html") == 1
    assert a["names"]["query"][3] == "img3.png"


def test_view_errors_and_localise_output(outputs, tmp_path, capsys):
    t, _ = outputs
    assert main(["view", str(tmp_path / "missing")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["view", str(tmp_path / "empty")]) == 2
    assert "summary.json" in capsys.readouterr().err
    assert main(["learn", str(t / "ref"), "--out", str(tmp_path / "r.map"), "-q"]) == 0
    assert main(["localise", "--map", str(tmp_path / "r.map"), str(t / "qry"), "--out",
                 str(tmp_path / "loc"), "-q"]) == 0
    assert main(["view", str(tmp_path / "loc"), "-q"]) == 0
    d = _data((tmp_path / "loc" / "index.html").read_text())
    with open(tmp_path / "loc" / "matches.csv") as fh:
        assert d["reference_index"] == [int(r["reference"]) for r in csv.DictReader(fh)]
    # the stream's frames from its source, the map's templates for the references
    assert set(d["sheets"]) >= {"query_frames", "query_templates", "reference_templates"}


def test_view_of_a_localise_output_uses_its_ground_truth(outputs, tmp_path):
    t, _ = outputs
    # queries 40.. are said to be 20 references further on: their matches are wrong
    gt = tmp_path / "gt.csv"
    gt.write_text("query,reference\n" + "".join(f"{i},{i if i < 40 else i - 20}\n" for i in range(70)))
    assert main(["learn", str(t / "ref"), "--out", str(tmp_path / "r.map"), "-q"]) == 0
    assert main(["localise", "--map", str(tmp_path / "r.map"), str(t / "qry"), "--out",
                 str(tmp_path / "loc"), "--gt", str(gt), "--tolerance", "1", "-q"]) == 0
    m = json.loads((tmp_path / "loc" / "summary.json").read_text())["metrics"]
    assert main(["view", str(tmp_path / "loc"), "-q"]) == 0
    d = _data((tmp_path / "loc" / "index.html").read_text())
    assert len(d["correct"]) == 70 and all(c is not None for c in d["correct"])
    assert d["truth"][45] == 25
    accepted = [c for c, ok in zip(d["correct"], d["matched"], strict=True) if ok]
    # the page's correct / wrong counts are the run's
    assert sum(accepted) == m["correct_matches"]
    assert accepted.count(False) == m["matched"] - m["correct_matches"] > 0


def test_view_finds_relative_sources_from_elsewhere(outputs, tmp_path, monkeypatch):
    t, _ = outputs
    monkeypatch.chdir(t)
    assert main(["match", "ref", "qry", "--out", str(tmp_path / "rel"), "-q", "--set", "ds=6"]) == 0
    monkeypatch.chdir(tmp_path)
    assert main(["view", "rel", "-q"]) == 0
    d = _data((tmp_path / "rel" / "index.html").read_text())
    assert "reference_frames" in d["sheets"] and len(d["matrices"]) == 2
    assert d["title"] == "ref vs qry"


# --- lateral shifts (docs/algorithm.md, section 2c) ------------------------------------------

@pytest.fixture(scope="module")
def shifted():
    """Frames and the query seen 8 px to the left (query column x = reference column x + 8)."""
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 256, (60, 32, 64), dtype=np.uint8)
    return ref, np.roll(ref, -8, axis=2)


def test_page_shift(shifted, run, tmp_path):
    ref, qry = shifted
    r = match(ref, qry, max_shift=8, keep_matrices=True)
    assert (r.shift[r.reference_index >= 0] == 8).all()
    d = _data(write_html(tmp_path / "s.html", r, ref, qry).read_text())
    assert d["shift"] == r.shift.tolist() and d["params"]["max_shift"] == 8
    ref0, qry0, r0, gt = run
    d = _data(write_html(tmp_path / "u.html", r0, ref0, qry0, gt).read_text())
    assert d["shift"] is None and d["params"]["max_shift"] == 0


def test_view_shows_the_shift(shifted, tmp_path):
    """match --max-shift: its page and view's (from result.npz, with or without the matrices
    kept) give each match the shift of matches.csv."""
    ref, qry = shifted
    for name, frames in (("ref", ref), ("qry", qry)):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(tmp_path / name / f"img{i}.png"), f)
    for out, html in (("run", ["--html"]), ("bare", [])):
        assert main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--max-shift", "8",
                     "--out", str(tmp_path / out), "-q", *html]) == 0
    assert main(["view", str(tmp_path / "run"), "--out", str(tmp_path / "viewed.html"), "-q"]) == 0
    assert main(["view", str(tmp_path / "bare"), "-q"]) == 0
    with open(tmp_path / "run" / "matches.csv") as fh:
        want = [int(r["shift_px"] or 0) for r in csv.DictReader(fh)]
    assert want.count(8) > 40
    for page in (tmp_path / "run" / "index.html", tmp_path / "viewed.html",
                 tmp_path / "bare" / "index.html"):
        d = _data(page.read_text())
        assert d["shift"] == want and d["params"]["max_shift"] == 8, page
        assert len(d["matrices"]) == 2 and "query_frames" in d["sheets"], page


# --- in a real browser -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def browser():
    if os.environ.get("SEQSLAM_RS_NO_BROWSER") == "1":
        pytest.skip("SEQSLAM_RS_NO_BROWSER=1")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    if chromium is None or not os.path.exists(driver):
        why = ("the browser tests need Debian's chromium and chromium-driver "
               "(apt-get install chromium chromium-driver, as .ci/run does)")
        if os.environ.get("SEQSLAM_RS_REQUIRE_BROWSER") == "1":
            pytest.fail(why + "; SEQSLAM_RS_REQUIRE_BROWSER=1 requires them")
        pytest.skip(why)
    os.environ["SE_AVOID_STATS"] = "true"  # selenium's manager must not reach the internet
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,1000"):
        opts.add_argument(a)
    opts.binary_location = chromium
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(driver), options=opts)
    yield d
    d.quit()


def _selection(d) -> tuple[int, int, str]:
    from selenium.webdriver.common.by import By

    s = d.find_element(By.ID, "selection")
    return int(s.get_attribute("data-query")), int(s.get_attribute("data-reference")), \
        s.get_attribute("data-correct")


def test_browser_navigation(outputs, browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    t, rows = outputs
    ref_of = [int(r["reference"]) for r in rows]
    d = browser
    d.get((t / "run" / "index.html").as_uri() + "#q=12")
    assert _selection(d) == (12, ref_of[12], "true" if abs(ref_of[12] - 12) <= 2 else "false")
    body = d.find_element(By.TAG_NAME, "body")
    body.send_keys(Keys.ARROW_RIGHT)
    assert _selection(d)[:2] == (13, ref_of[13]) and d.current_url.endswith("#q=13")
    body.send_keys(Keys.ARROW_LEFT, Keys.ARROW_LEFT)
    assert _selection(d)[:2] == (11, ref_of[11])
    d.get((t / "run" / "index.html").as_uri() + "#q=45")
    assert _selection(d)[:2] == (45, ref_of[45])
    # n / p: the next and previous wrong matches (accepted, outside +-2 frames of the truth)
    data = _data((t / "run" / "index.html").read_text())
    wrong = [j for j in range(len(rows)) if data["matched"][j] and data["correct"][j] is False]
    assert wrong, "the run should have wrong matches"
    assert len(wrong) >= 2, "the run should have at least two wrong matches"
    d.get((t / "run" / "index.html").as_uri() + "#q=0")
    d.find_element(By.TAG_NAME, "body").send_keys("n")
    assert _selection(d)[0] == wrong[0] and _selection(d)[2] == "false"
    d.find_element(By.TAG_NAME, "body").send_keys("n")
    assert _selection(d)[0] == wrong[1]
    d.find_element(By.TAG_NAME, "body").send_keys("p")
    assert _selection(d)[0] == wrong[0]
    # the filter: with "not matched", right moves to the next unmatched query
    d.find_element(By.CSS_SELECTOR, "input[value=unmatched]").click()
    d.get((t / "run" / "index.html").as_uri() + "#q=0")
    d.find_element(By.TAG_NAME, "body").send_keys(Keys.ARROW_RIGHT)
    unmatched = [j for j in range(1, len(rows)) if rows[j]["matched"] in ("0", "False", "false")]
    assert unmatched and _selection(d)[0] == unmatched[0]
    errors = [e for e in d.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert not errors, errors
    shot = tmp_path / "shot.png"
    d.save_screenshot(str(shot))
    img = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    assert img is not None and img.std() > 20  # not blank: matrices, frames and text drawn
    # the frame sprites and matrices are drawn from the sibling folder and data URIs
    loaded = d.execute_script(
        "return Array.from(document.querySelectorAll('canvas')).map(c => c.width * c.height)")
    assert all(x > 0 for x in loaded)


_BOXES = """
const boxes = [];
const orig = CanvasRenderingContext2D.prototype.strokeRect;
CanvasRenderingContext2D.prototype.strokeRect = function (x, y, w, h) {
  if (this.canvas.id === "crop") boxes.push([x, y]);
  return orig.call(this, x, y, w, h);
};
window.__boxes = boxes;
"""


@pytest.mark.parametrize("preset,window", [("paper", "trailing"), ("paper", "centred"),
                                           ("openseqslam", "openseqslam")])
def test_browser_trajectory_lies_on_the_core_cells(run, browser, tmp_path, preset, window):
    """The boxes drawn on the zoom are exactly the cells the core's trajectory visits."""
    ref, qry, _, gt = run
    r = match(ref, qry, preset, ds=8, window=window, keep_matrices=True)
    traj = _core.trajectories(r.params.compiled)
    page = write_html(tmp_path / f"{preset}-{window}.html", r, ref, qry, gt, tolerance=2)
    d = browser
    d.get(page.as_uri())
    d.execute_script(_BOXES)
    h = crop_half_width(traj)
    checked = 0
    for j in np.flatnonzero(r.reference_index >= 0)[::7]:
        d.execute_script("window.__boxes.length = 0; go(arguments[0]);", int(j))
        boxes = d.execute_script("return window.__boxes")
        size = d.execute_script("return document.getElementById('crop').width") / len(
            traj["query_offsets"])
        # rows r - h ..= r + h from the bottom up, as the matrices (reference 0 at the bottom)
        cells = sorted((int(r.reference_index[j]) + h - round((y - 1) / size),
                        int(j) + traj["query_offsets"][round((x - 1) / size)]) for x, y in boxes)
        k = int(np.argmin(np.abs(np.asarray(traj["velocities"]) - r.velocity[j])))
        anchor = int(r.reference_index[j]) - traj["report_offset"]
        want = sorted((anchor + o, int(j) + t)
                      for o, t in zip(traj["reference_offsets"][k], traj["query_offsets"]))
        assert cells == want, (j, cells, want)
        checked += 1
    assert checked >= 5


def test_browser_sheets_load_under_any_page_name(run, browser, tmp_path):
    ref, qry, r, gt = run
    page = write_html(tmp_path / "it's a #1 run.html", r, ref, qry, gt)
    d = browser
    d.get(page.as_uri() + "#q=30")
    loaded = d.execute_script("""
        return new Promise(done => {
          const el = document.querySelector(".sprite");
          const url = getComputedStyle(el).backgroundImage.slice(5, -2);
          const img = new Image();
          img.onload = () => done(img.width);
          img.onerror = () => done(-1);
          img.src = url;
        });""")
    assert loaded == 64 * 64
    errors = [e for e in d.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert not errors, errors


def test_an_image_sheet_that_cannot_be_written_is_an_error(run, tmp_path, monkeypatch):
    # Issue 23, item 4: the page used to be written without its images.
    import seqslam_rs.viewer as viewer

    ref, qry, r, gt = run
    monkeypatch.setattr(viewer.cv2, "imwrite", lambda *a, **k: False)
    with pytest.raises(OSError, match="cannot write the image sheet .*reference_frames.png"):
        write_html(tmp_path / "p.html", r, ref, qry, gt, tolerance=1)


# --- what the page shows: issue 24, section 5 -------------------------------------------------

_COLOURS = {"correct": (0x1a, 0x98, 0x50), "wrong": (0xd7, 0x30, 0x27)}


def _loaded(d, url: str) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    d.get(url)
    WebDriverWait(d, 30).until(lambda drv: drv.execute_script("return window.seqslamReady"))


def _canvas_rgb(d, canvas_id: str) -> np.ndarray:
    """The pixels of a canvas as drawn, RGB ``[H, W, 3]``."""
    uri = d.execute_script(f"return document.getElementById('{canvas_id}').toDataURL()")
    png = np.frombuffer(base64.b64decode(uri.split(",", 1)[1]), np.uint8)
    return cv2.imdecode(png, cv2.IMREAD_COLOR)[:, :, ::-1]


def _rects(d, selector: str) -> list[dict]:
    """The text, and the bounding box of the text itself, of every element matching selector."""
    return d.execute_script("""
        return Array.from(document.querySelectorAll(arguments[0])).map(e => {
          const range = document.createRange(); range.selectNodeContents(e);
          const r = range.getBoundingClientRect();
          return {text: e.textContent, left: r.left, right: r.right, top: r.top,
                  bottom: r.bottom};
        });""", selector)


def _intersect(a: dict, b: dict, margin: float = 0) -> bool:
    """Whether two boxes, each grown by margin px, overlap."""
    return (a["left"] - margin < b["right"] and b["left"] - margin < a["right"]
            and a["top"] - margin < b["bottom"] and b["top"] - margin < a["bottom"])


def _check_matrix(d, mat: dict, data: dict, min_px: int) -> None:
    """One matrix as drawn: at least min_px CSS px, correct and wrong markers wider than a
    pixel where the data puts them, the image flipped so that reference 0 is at the bottom
    (as plots.plot_difference_matrix, origin="lower"), and axis numbers."""
    from seqslam_rs.plots import QUERY_LABEL, REFERENCE_LABEL

    cid = f"matrix-{mat['name']}"
    box = d.execute_script(f"const r = document.getElementById('{cid}').getBoundingClientRect();"
                           "return [r.width, r.height];")
    assert min(box) >= min_px, (cid, box)
    img = _canvas_rgb(d, cid)
    h, w = img.shape[:2]
    ref = np.asarray(data["reference_index"])
    marked = np.flatnonzero(ref >= 0)
    xy = np.column_stack([(marked + 0.5) * w / mat["cols"], h - (ref[marked] + 0.5) * h / mat["rows"]])
    matched = np.asarray(data["matched"])[marked]
    is_wrong = matched & np.array([data["correct"][j] is False for j in marked])
    is_correct = matched & np.array([data["correct"][j] is True for j in marked])
    assert is_wrong.any() and is_correct.any()

    def far_from(i, among, px=14):
        """Whether marker i is more than px from every other marker in among (a mask)."""
        others = among & (np.arange(len(marked)) != i)
        return not others.any() or np.abs(xy[others] - xy[i]).max(axis=1).min() > px

    # An isolated wrong match: a red square, several px wide, centred on its cell.
    seen = 0
    for i in np.flatnonzero(is_wrong):
        if not far_from(i, np.ones_like(is_wrong)):
            continue
        x, y = xy[i]
        x0, y0 = max(0, int(x) - 10), max(0, int(y) - 10)
        ys, xs = np.nonzero(np.all(img[y0:int(y) + 11, x0:int(x) + 11] == _COLOURS["wrong"], axis=2))
        assert len(xs), (cid, marked[i])
        assert np.ptp(xs) + 1 >= 4 and np.ptp(ys) + 1 >= 4, (cid, marked[i], xs, ys)
        assert abs(x0 + xs.mean() - x) <= 1.5 and abs(y0 + ys.mean() - y) <= 1.5, (cid, marked[i])
        seen += 1
    assert seen, f"{cid}: no isolated wrong match to look at"
    # Correct matches away from wrong ones (drawn on top) and the selection line: green.
    for i in np.flatnonzero(is_correct):
        x, y = xy[i]
        if far_from(i, is_wrong) and x > 8:
            patch = img[int(y) - 1:int(y) + 2, int(x) - 1:int(x) + 2]
            assert np.all(patch == _COLOURS["correct"]), (cid, marked[i], patch)
    # The matrix itself: cell (row, col) of its PNG drawn row cells above the bottom edge;
    # compared on cells away from every marker and from the selection line (query 0).
    grey = cv2.imdecode(np.frombuffer(base64.b64decode(mat["png"].split(",", 1)[1]), np.uint8),
                        cv2.IMREAD_GRAYSCALE)
    sr, sc = mat["shape"]
    rng = np.random.default_rng(0)
    compared = 0
    for rr, cc in zip(rng.integers(0, sr, 4000), rng.integers(0, sc, 4000), strict=True):
        x, y = (cc + 0.5) * w / sc, h - (rr + 0.5) * h / sr
        if x > 8 and np.abs(xy - (x, y)).max(axis=1).min() > 12:
            assert tuple(img[int(y), int(x)]) == (grey[rr, cc],) * 3, (cid, rr, cc)
            compared += 1
    assert compared >= 100
    # Axis numbers, reference 0 at the bottom and query 0 on the left; the figures' titles.
    axes = f".axes:has(> #{cid})"
    ys_ = {t["text"]: t for t in _rects(d, f"{axes} .yt")}
    xs_ = {t["text"]: t for t in _rects(d, f"{axes} .xt")}
    assert "0" in ys_ and "0" in xs_ and len(ys_) >= 3 and len(xs_) >= 3, (ys_, xs_)
    assert ys_["0"]["top"] == max(t["top"] for t in ys_.values())
    assert xs_["0"]["left"] == min(t["left"] for t in xs_.values())
    assert [t["text"] for t in _rects(d, f"{axes} .xl, {axes} .yl")] == [QUERY_LABEL, REFERENCE_LABEL]


def _check_pr_axes(d) -> None:
    """The PR panel: 0 to 1 on both axes, 0 at the bottom left, labels apart."""
    for cls in ("xt", "yt"):
        ticks = _rects(d, f"#praxes .{cls}")
        assert [t["text"] for t in ticks] == ["0", "0.2", "0.4", "0.6", "0.8", "1"]
        pos = [t["left"] if cls == "xt" else -t["bottom"] for t in ticks]
        assert pos == sorted(pos), (cls, pos)
        for a, b in zip(ticks, ticks[1:]):
            assert not _intersect(a, b), (a, b)
    assert [t["text"] for t in _rects(d, "#praxes .xl, #praxes .yl")] == ["recall", "precision"]


def _check_controls(d, n_query: int) -> None:
    """Buttons, radio labels, counts and legend never overlap, wrapped or not."""
    try:
        for width in (1400, 900, 600, 420):
            d.set_window_size(width, 1000)
            items = _rects(d, "#controls > *")
            assert any(t["text"].startswith(f"{n_query} queries") for t in items)
            for i, a in enumerate(items):
                for b in items[i + 1:]:
                    assert not _intersect(a, b, margin=6), (width, a, b)
    finally:
        d.set_window_size(1400, 1000)


def _check_page(d, url: str, data: dict, min_px: int) -> None:
    """What a reader must see, measured on the page as Chromium draws it."""
    _loaded(d, url + "#q=0")
    for mat in data["matrices"]:
        _check_matrix(d, mat, data, min_px)
    _check_pr_axes(d)
    _check_controls(d, data["n_query"])


@pytest.fixture(scope="module")
def route200(tmp_path_factory):
    """``seqslam-rs demo`` on 200 frames and its page by ``seqslam-rs view``."""
    t = tmp_path_factory.mktemp("route200") / "demo"
    assert main(["demo", "--frames", "200", "--out", str(t), "-q"]) == 0
    assert main(["view", str(t), "-q"]) == 0
    return t / "index.html"


def test_browser_short_route(route200, browser):
    """200 frames: the matrices are scaled up (they used to be 200 px with 1-px markers)."""
    data = _data(route200.read_text())
    assert data["matrices"][0]["shape"] == [200, 200]
    _check_page(browser, route200.as_uri(), data, min_px=500)


def test_browser_nordland(nordland, browser, tmp_path):
    """3576 frames: block means 1:1, the markers as visible as on a short route."""
    summer, winter = nordland
    r = match(summer, winter, keep_matrices=True)
    page = write_html(tmp_path / "nordland.html", r, summer, winter,
                      groundtruth.aligned(len(summer), len(winter)), tolerance=2)
    data = _data(page.read_text())
    assert data["matrices"][0]["step_r"] == 6
    _check_page(browser, page.as_uri(), data, min_px=590)


_HOVER = """
const c = document.getElementById(arguments[0]), rect = c.getBoundingClientRect();
const mat = D.matrices.find(m => "matrix-" + m.name === arguments[0]);
const j = arguments[1], r = D.reference_index[j];
c.dispatchEvent(new MouseEvent("mousemove", {bubbles: true,
  clientX: rect.left + (j + 0.5) / mat.cols * rect.width,
  clientY: rect.bottom - (r + 0.5) / mat.rows * rect.height}));
return document.getElementById("tip").textContent;
"""


@pytest.mark.parametrize("roll", [-8, 8])
def test_browser_shows_the_shift(shifted, browser, tmp_path, roll):
    """The selection line, the matrices' tooltip, the counts line and boxes on the query and
    matched frames: the columns compared, query x with reference x + shift."""
    from selenium.webdriver.common.by import By

    ref = shifted[0]
    qry = np.roll(ref, roll, axis=2)
    r = match(ref, qry, max_shift=8, keep_matrices=True)
    s = -roll
    assert r.shift[30] == s and r.reference_index[30] == 30
    page = write_html(tmp_path / "s.html", r, ref, qry, groundtruth.aligned(60, 60), tolerance=1)
    d = browser
    _loaded(d, page.as_uri() + "#q=30")
    sel = d.find_element(By.ID, "selection")
    text = f"shift {s:+d} px"
    assert text in sel.text and sel.get_attribute("data-shift") == str(s)
    assert "shifts up to \u00b18 px compared" in d.find_element(By.ID, "counts").text
    assert text in d.execute_script(_HOVER, "matrix-normalised", 30)
    # the boxes: the query's columns max(0, -s) .. 64 + min(0, -s), the reference's shifted by s
    boxes = d.execute_script("""
        return Array.from(document.querySelectorAll(".overlap")).map(o => {
          const a = o.getBoundingClientRect(), b = o.parentElement.getBoundingClientRect();
          return [o.parentElement.nextSibling.textContent, (a.left - b.left - 1) / 3,
                  (a.right - b.left - 1) / 3];
        });""")
    q0, r0 = max(0, -s), max(0, s)
    assert boxes == [["query 30", q0, q0 + 56], [f"matched reference 30, {text}", r0, r0 + 56],
                     ["query template 30", q0, q0 + 56],
                     [f"matched template 30, {text}", r0, r0 + 56]]
    # drawn: the yellow border along the compared columns of the matched reference, not beyond
    el = d.find_elements(By.CSS_SELECTOR, ".sprite")[1]
    img = cv2.imdecode(np.frombuffer(el.screenshot_as_png, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    yellow = np.all(img == (255, 255, 0), axis=2)
    cols = np.flatnonzero(yellow.sum(axis=0) > img.shape[0] // 2)
    assert cols.min() == 1 + 3 * r0 and cols.max() == 3 * (r0 + 56), cols
    _check_controls(d, 60)
    errors = [e for e in d.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert not errors, errors


def test_browser_without_shift_shows_none(run, browser, tmp_path):
    from selenium.webdriver.common.by import By

    ref, qry, r, gt = run
    page = write_html(tmp_path / "u.html", r, ref, qry, gt, tolerance=1)
    d = browser
    _loaded(d, page.as_uri() + "#q=30")
    assert "shift" not in d.find_element(By.TAG_NAME, "body").text.lower()
    assert "shift" not in d.execute_script(_HOVER, "matrix-normalised", 30)
    assert d.find_element(By.ID, "selection").get_attribute("data-shift") is None
    assert not d.find_elements(By.CSS_SELECTOR, ".overlap")
