"""`leaderboard site`: a static site that asks no other host for anything, whose links resolve, whose
tables sort, and where a hostile entry is text. The browser tests drive Debian's chromium (started
by the test through chromedriver); they skip, saying why, where it is not installed (.ci/run
installs it where it can)."""

import functools
import hashlib
import http.server
import io
import json
import shutil
import threading
import urllib.request
import warnings
from html.parser import HTMLParser
from pathlib import Path

import pytest
from click.testing import CliRunner
from hostile_strings import ACCEPTED, REFUSED

from graspme_bench import leaderboard as lb
from graspme_bench.baselines import registry
from graspme_bench.baselines.oracle import plugin as oracle
from graspme_bench.baselines.random_keypoints import plugin as random_baseline
from graspme_bench.board_site import build_site
from graspme_bench.cli import cli
from graspme_bench.errors import GraspmeError
from graspme_bench.score.api import score_file

# What a stranger might put in a method's name: markup, script, Markdown, a table's pipe.
HOSTILE = ('<img src=x onerror="window.__pwned=1"><script>window.__pwned=2</script>'
           '| **bold** [a](javascript:alert(1))')


@pytest.fixture(scope="module")
def board(tmp_path_factory, part_ds):
    """A leaderboard on the tiny part/test fixture: oracle, random, a hostile-named entry, and a
    raw entry file with a javascript: url (which `add` would refuse); the predictions kept."""
    tmp = tmp_path_factory.mktemp("site-board")
    root = tmp / "board"
    (root / "entries").mkdir(parents=True)
    digest = hashlib.sha256((part_ds / "annotations.json").read_bytes()).hexdigest()
    (root / "official.json").write_text(json.dumps({"part/test": digest}))
    preds = tmp / "preds"
    preds.mkdir()
    runner = CliRunner()
    for plugin, method in ((oracle, "Oracle"), (random_baseline, "Random"), (random_baseline, HOSTILE)):
        p = preds / f"{plugin.name}.json"
        p.write_text(json.dumps(registry.run(plugin, part_ds)))
        r = tmp / f"{plugin.name}-report.json"
        r.write_text(json.dumps(score_file(p, data=part_ds, log=lambda m: None)))
        res = runner.invoke(cli, ["leaderboard", "add", str(r), "--predictions", str(p), "--method", method,
                                  "--root", str(root),
                                  "--url", "https://example.org/x?a=1&b=2"])
        assert res.exit_code == 0, res.output
    bad = json.loads(next((root / "entries").glob("*random.json")).read_text())
    bad.update(method="Bad url", url="javascript:alert(1)")
    bad["entry_sha256"] = lb._digest(bad)  # its digest made again: the url rule must refuse it
    (root / "entries" / "part-test-bad-url.json").write_text(json.dumps(bad))
    data = tmp / "data"
    data.mkdir()
    shutil.copytree(part_ds.parent, data / "part")
    out = tmp / "site"
    build_site(out, root, data=data, predictions=preds, images=2)
    return root, data, preds, out


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.scripts, self.texts = [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("href", "src"):
            if key in a:
                self.refs.append((tag, a[key]))
        if tag == "script":
            self.scripts.append(a.get("src"))

    def handle_data(self, data):
        self.texts.append(data)


def _parse(path: Path) -> _Links:
    p = _Links()
    p.feed(path.read_text())
    return p


def test_every_link_resolves_inside_the_site_and_nothing_is_fetched_from_elsewhere(board):
    from PIL import Image

    _, _, _, out = board
    pages = sorted(out.rglob("*.html"))
    assert {p.name for p in pages} >= {"index.html", "simple.html", "complex.html", "part.html",
                                       "unseen.html", "submit.html"}
    assert len(list((out / "entries").glob("*.html"))) == 3  # the bad-url entry is left out
    for page in pages:
        parsed = _parse(page)
        assert parsed.scripts == [parsed.scripts[0]] and parsed.scripts[0].endswith("site.js")
        for tag, ref in parsed.refs:
            if ref.startswith(("https://", "http://")):
                # the only outside address: an entry's checked url, as a link, never as a resource
                assert tag == "a" and ref == "https://example.org/x?a=1&b=2", (page.name, ref)
                continue
            assert ":" not in ref.split("/")[0], (page.name, ref)  # no javascript:, data:, file:
            assert (page.parent / ref).resolve().is_file(), (page.name, ref)
            assert (page.parent / ref).resolve().is_relative_to(out.resolve())
            if tag == "img":
                with Image.open(page.parent / ref) as img:
                    img.load()  # the whole image: a truncated PNG still shows in a browser


def test_each_entry_page_draws_its_predictions_beside_the_truth(board):
    from PIL import Image

    _, _, _, out = board
    oracle_page = next((out / "entries").glob("*oracle.html")).read_text()
    assert "the ground truth (left) and the predictions (right)" in oracle_page
    assert "predictions oracle.json" in oracle_page  # found by its SHA-256 in --predictions
    for png in (out / "entries").glob("*oracle-scene-*.png"):
        img = Image.open(png)
        img.load()
        assert img.width > 2 * img.height - 20  # two cells side by side: truth | predictions
    assert len(list((out / "entries").glob("*oracle-scene-*.png"))) == 2
    for needle in ("predictions_sha256", "dataset_sha256", "entry_sha256", "Per category", "Config"):
        assert needle in oracle_page


def test_the_hostile_name_is_text_and_the_bad_url_entry_is_left_out_by_name(board):
    _, _, _, out = board
    part = (out / "part.html").read_text()
    assert "<script>window" not in part and "<img src=x" not in part
    assert "&lt;img src=x onerror=&quot;window.__pwned=1&quot;&gt;" in part
    assert 'href="javascript' not in part and "Bad url" not in part
    index = (out / "index.html").read_text()
    assert "part-test-bad-url.json: url must be an https:// or http:// address" in index
    assert not any("bad-url" in p.name for p in (out / "entries").iterdir())


def test_the_same_entries_give_the_same_site_bytes(board, tmp_path):
    root, data, preds, out = board
    again = tmp_path / "again"
    build_site(again, root, data=data, predictions=preds, images=2)

    def tree(d):
        return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}
    assert tree(again) == tree(out)


def test_out_is_replaced_only_when_it_is_an_earlier_site(board, tmp_path):
    root, _, _, _ = board
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me")
    with pytest.raises(GraspmeError, match="exists and is not a site"):
        build_site(mine, root)
    assert (mine / "thesis.tex").read_text() == "keep me"
    with pytest.raises(GraspmeError, match="is or holds the leaderboard"):
        build_site(root, root)
    with pytest.raises(GraspmeError, match="is or holds the leaderboard"):
        build_site(root / "entries", root)
    site = tmp_path / "site"
    build_site(site, root, images=0)
    (site / "stale.html").write_text("old")
    build_site(site, root, images=0)  # an earlier site is replaced whole
    assert not (site / "stale.html").exists() and (site / "index.html").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_the_cli_writes_the_site_and_refuses_a_foreign_folder_in_one_line(board, tmp_path):
    root, _, _, _ = board
    r = CliRunner().invoke(cli, ["leaderboard", "site", str(tmp_path / "s"), "--root", str(root),
                                 "--images", "0"])
    assert r.exit_code == 0 and "index.html" in r.output, r.output
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "a.txt").write_text("")
    r = CliRunner().invoke(cli, ["leaderboard", "site", str(tmp_path / "x"), "--root", str(root)])
    assert r.exit_code != 0 and "Traceback" not in r.output and "is not a site" in r.output


def test_the_shipped_leaderboard_builds_without_data():
    """The committed entries (no --data: no images) give a site with a page for every entry."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        build_site(Path(tmp) / "s", images=0)
        n = len(lb.load_entries()) + len(list((lb.board_dir() / "planners").glob("*.json")))
        assert len(list((Path(tmp) / "s" / "entries").glob("*.html"))) == n


class _Texts(HTMLParser):
    """The text of each element with an id or of each table cell, and every tag seen."""

    def __init__(self):
        super().__init__()
        self.tags, self.cells, self.pre, self._cell, self._in_pre = [], [], [], None, False

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag == "td":
            self._cell = []
        self._in_pre = self._in_pre or tag == "pre"

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.cells.append("".join(self._cell))
            self._cell = None
        if tag == "pre":
            self._in_pre = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_pre:
            self.pre.append(data)


@pytest.fixture(scope="module")
def plain_board(tmp_path_factory, part_ds):
    tmp = tmp_path_factory.mktemp("hostile")
    (tmp / "entries").mkdir()
    digest = hashlib.sha256((part_ds / "annotations.json").read_bytes()).hexdigest()
    (tmp / "official.json").write_text(json.dumps({"part/test": digest}))
    p = tmp / "oracle.json"
    p.write_text(json.dumps(registry.run(oracle, part_ds)))
    r = tmp / "report.json"
    r.write_text(json.dumps(score_file(p, data=part_ds, log=lambda m: None)))
    return tmp, r


@pytest.mark.parametrize("text", ACCEPTED)
def test_a_hostile_string_is_text_on_every_page_of_the_site(plain_board, tmp_path, text):
    """Parsed as a browser parses it: the name and config come out as the same characters, and no
    tag, attribute or link of theirs reaches the page."""
    tmp, report = plain_board
    root = tmp_path / "board"
    shutil.copytree(tmp, root)
    path = lb.add(report, text, url="https://example.org/a_(b)", config=text, root=root,
                  predictions_path=tmp / "oracle.json")
    out = build_site(tmp_path / "site", root, images=0)
    own = out.parent / "entries" / f"method-{path.stem}.html"
    for page, stem in ((out.parent / "part.html", None), (own, 1)):
        t = _Texts()
        t.feed(page.read_text())
        assert [tag for tag, a in t.tags if tag == "script"] == ["script"]
        assert all(not k.startswith("on") for _, a in t.tags for k in a)  # no event handler attribute
        assert not any(tag == "img" and a.get("src") == "x" for tag, a in t.tags)
        hrefs = [a["href"] for tag, a in t.tags if tag == "a"]
        assert all(h == "https://example.org/a_(b)" or "://" not in h and ":" not in h.split("/")[0]
                   for h in hrefs), hrefs
        if stem is None:
            assert text in t.cells  # the method's cell reads as the name
        else:
            assert text in t.pre  # the config, verbatim


@pytest.mark.parametrize("field, text", REFUSED)
def test_a_committed_entry_that_breaks_the_rules_is_left_out_and_named(plain_board, tmp_path, field, text):
    tmp, report = plain_board
    root = tmp_path / "board"
    shutil.copytree(tmp, root)
    path = lb.add(report, "Fine", root=root, predictions_path=tmp / "oracle.json")
    entry = json.loads(path.read_text())
    entry[field] = text
    entry["entry_sha256"] = lb._digest(entry)  # its digest made again: the text rule must refuse it
    path.write_text(json.dumps(entry))
    out = build_site(tmp_path / "site", root, images=0)
    index = out.read_text()
    assert f"{path.name}: {field}" in index and len(index) < 20_000
    assert list((out.parent / "entries").iterdir()) == []


def test_render_and_site_publish_exactly_what_check_accepts(plain_board, tmp_path):
    """A hand-edited entry (its number raised, its digest left) is refused by `check`, and so left
    out, by name, of both the README `render` writes and the site; the site's folders can be served
    (not mkdtemp's 0700)."""
    tmp, report = plain_board
    root = tmp_path / "board"
    shutil.copytree(tmp, root)
    fine = lb.add(report, "Fine", root=root, predictions_path=tmp / "oracle.json")
    edited = lb.add(report, "Edited", root=root, predictions_path=tmp / "oracle.json")
    entry = json.loads(edited.read_text())
    entry["report"]["ranking"]["AP_manifold_class_agnostic"] = 101.0
    edited.write_text(json.dumps(entry))
    problems = lb.check(root)
    assert [p for p in problems if p.startswith(edited.name)]
    assert not [p for p in problems if p.startswith(fine.name)]
    said = []
    readme = lb.render(root, log=said.append).read_text()
    assert "Fine" in readme and "Edited" not in readme and "101" not in readme
    assert any(edited.name in m for m in said)
    out = build_site(tmp_path / "site", root, images=0)
    pages = {p.name for p in (out.parent / "entries").iterdir()}
    assert f"method-{fine.stem}.html" in pages and f"method-{edited.stem}.html" not in pages
    assert f"{edited.name}: its content does not match" in out.read_text()
    assert "Edited" not in (out.parent / "part.html").read_text()
    for d in (out.parent, out.parent / "entries"):
        assert d.stat().st_mode & 0o755 == 0o755, oct(d.stat().st_mode)


# -- in a real browser ------------------------------------------------------------------------

def _driver():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is in the test extra")
    chromium, chromedriver = shutil.which("chromium"), shutil.which("chromedriver")
    if not chromium or not chromedriver:
        pytest.skip("Debian's chromium and chromium-driver are not installed (.ci/run installs them "
                    "where apt-get can)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1400,1000"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(chromedriver), options=opts)


@pytest.fixture(scope="module")
def browser():
    d = _driver()
    yield d
    d.quit()


@pytest.fixture(scope="module")
def served(board):
    _, _, _, out = board
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    handler = functools.partial(Quiet, directory=str(out))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


def _errors(browser) -> list[str]:
    return [e["message"] for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]


PAGE_CHECK = """
const imgs = Array.from(document.images).map(i => [i.getAttribute('src'), i.complete && i.naturalWidth > 0]);
const origin = location.origin;
const foreign = performance.getEntriesByType('resource').map(r => r.name)
  .filter(n => !(origin !== 'null' && n.startsWith(origin + '/')) && !n.startsWith('file://'));
return {imgs: imgs, foreign: foreign, scripts: document.scripts.length, pwned: window.__pwned || null,
        links: Array.from(document.querySelectorAll('a[href]')).map(a => a.href)};
"""


# Each image's decode() promise: it settles when the image has arrived and decoded, or rejects
# with the browser's reason (a broken image logs nothing to the console).
DECODE_CHECK = """
const done = arguments[arguments.length - 1];
Promise.all(Array.from(document.images).map(i => i.decode().then(
    () => [i.getAttribute('src'), 'ok', i.naturalWidth],
    e => [i.getAttribute('src'), String(e), i.complete]))).then(done);
"""


def _undecoded(browser, served: str, out: Path, rel: str) -> list:
    """The page's images the browser could not decode, each with the browser's reason and what the
    server sent for it (so that a failure says whether the site or the browser is at fault)."""
    from PIL import Image

    bad = [r for r in browser.execute_async_script(DECODE_CHECK) if r[1] != "ok"]
    for r in bad:
        ref = (out / rel).parent / r[0]
        with urllib.request.urlopen(f"{served}/{ref.relative_to(out).as_posix()}") as resp:
            body = resp.read()
        r.append("served bytes are the file's" if body == ref.read_bytes() else "served bytes differ")
        img = Image.open(io.BytesIO(body))
        img.load()  # raises if the site's file is not a whole image
        r.append(img.size)
    return bad


def test_every_page_loads_cleanly_its_images_decode_and_its_links_resolve(board, browser, served):
    _, _, _, out = board
    browser.set_script_timeout(60)
    for page in sorted(out.rglob("*.html")):
        rel = page.relative_to(out).as_posix()
        browser.get(f"{served}/{rel}")
        state = browser.execute_script(PAGE_CHECK)
        assert _errors(browser) == [], rel
        assert state["foreign"] == [] and state["scripts"] == 1 and state["pwned"] is None, (rel, state)
        bad = _undecoded(browser, served, out, rel)
        if bad:
            # One CI run saw an entry page's second image undecoded, with no console message, and
            # its bytes could not be asked for then; the served bytes are checked above, and the
            # page is loaded once more so that a browser's passing failure is told from the site's.
            warnings.warn(f"{rel}: the browser did not decode {bad}; loading the page again", stacklevel=1)
            browser.get(f"{served}/{rel}")
            assert _undecoded(browser, served, out, rel) == [], rel
        for href in state["links"]:
            if not href.startswith(served):
                assert href == "https://example.org/x?a=1&b=2", (rel, href)
                continue
            # the address as the browser resolved it, asked for outside it (the page's policy
            # forbids the page itself any request beyond its own resources)
            with urllib.request.urlopen(href) as r:
                assert r.status == 200, (rel, href)


def test_sorting_a_column_reorders_the_rows(board, browser, served):
    from selenium.webdriver.common.by import By

    root, _, _, _ = board
    browser.get(f"{served}/part.html")
    table = browser.find_element(By.ID, "methods")
    heads = table.find_elements(By.CSS_SELECTOR, "thead th")
    col = next(i for i, h in enumerate(heads) if h.text.startswith("mDist (px)"))

    def names():
        rows = table.find_elements(By.CSS_SELECTOR, "tbody tr")
        return [r.find_elements(By.TAG_NAME, "td")[1].text for r in rows]  # after the rank
    # the expected orders from the entries themselves, not from the page
    by_method = {e["method"]: e["report"]["metrics"]["mDist"] for _, e in lb.load_entries(root)
                 if e["method"] != "Bad url"}
    down = sorted(by_method, key=lambda m: -by_method[m])
    before = names()
    assert before[0] == "Oracle"  # ranked first by AP_manifold, and the nearest (mDist 0)
    heads[col].click()
    after = names()
    assert [by_method[n] for n in after] == [by_method[n] for n in down] and after != before
    heads[col].click()
    assert [by_method[n] for n in names()] == [by_method[n] for n in reversed(down)]
    assert sorted(names()) == sorted(before)  # the same rows, reordered
    assert heads[col].get_attribute("aria-sort") == "ascending"
    heads[1].click()  # a text column (the method) sorts as text
    assert names() == sorted(by_method, key=str.lower, reverse=True)
    assert _errors(browser) == []


def test_the_hostile_entry_renders_as_text(board, browser, served):
    from selenium.webdriver.common.by import By

    browser.get(f"{served}/part.html")
    cells = [r.find_elements(By.TAG_NAME, "td")[1].text
             for r in browser.find_elements(By.CSS_SELECTOR, "#methods tbody tr")]
    assert HOSTILE in cells
    assert browser.execute_script("return window.__pwned || null") is None
    assert browser.find_elements(By.CSS_SELECTOR, "img[src=x]") == []
    link = browser.find_element(By.LINK_TEXT, HOSTILE)
    link.click()  # its own page: the name is its heading, as text
    assert browser.find_element(By.TAG_NAME, "h1").text == HOSTILE
    assert browser.execute_script("return window.__pwned || null") is None
    assert _errors(browser) == []


def test_the_site_works_from_file_urls(board, browser):
    from selenium.webdriver.common.by import By

    _, _, _, out = board
    browser.get((out / "part.html").resolve().as_uri())
    browser.set_script_timeout(60)
    state = browser.execute_script(PAGE_CHECK)
    assert _errors(browser) == [] and state["foreign"] == []
    assert all(r[1] == "ok" for r in browser.execute_async_script(DECODE_CHECK))
    head = browser.find_elements(By.CSS_SELECTOR, "#methods thead th")[2]
    head.click()
    assert head.get_attribute("aria-sort") == "descending"  # the script ran from file://
    browser.get(next((out / "entries").glob("*oracle.html")).resolve().as_uri())
    decoded = browser.execute_async_script(DECODE_CHECK)
    assert _errors(browser) == [] and decoded and all(r[1] == "ok" for r in decoded), decoded


def test_every_command_on_the_submit_page_parses(tmp_path, monkeypatch):
    """Each command the submit page gives a newcomer is one the CLI accepts as written (its options
    exist, its files named): parsed by click down to the command, not run."""
    import shlex

    import click

    from graspme_bench.board_site import SUBMIT_STEPS
    from graspme_bench.cli import cli

    monkeypatch.chdir(tmp_path)
    (tmp_path / "data" / "part" / "test").mkdir(parents=True)
    for name in ("preds.json", "report.json", "grasps.json"):
        (tmp_path / name).write_text("[]")
    commands = [c.strip() for _, line in SUBMIT_STEPS for c in line.split("&&")]
    assert len(commands) >= 5
    for line in commands:
        words = shlex.split(line)
        assert words[0] == "graspme-bench", line
        cmd, args, parent = cli, words[1:], None
        while isinstance(cmd, click.Group):
            ctx = cmd.make_context(cmd.name, list(args), parent=parent, resilient_parsing=True)
            with warnings.catch_warnings():  # click 8.2+: protected_args deprecated, still where the name is
                warnings.simplefilter("ignore", DeprecationWarning)
                rest = ctx.protected_args + ctx.args
            name, cmd, args = cmd.resolve_command(ctx, rest)
            assert cmd is not None, line
            parent = ctx
        cmd.make_context(cmd.name, list(args), parent=parent)  # click's UsageError if it does not parse


def test_the_pages_fit_a_1400_px_window_and_explain_their_columns(board, browser, served):
    """In chromium at 1400 px: no page scrolls sideways (long names are cut, the full name on
    hover), every header of the method table has its definition as a tooltip, the same text as
    the legend under it and as docs/METRICS.md's list."""
    from selenium.webdriver.common.by import By

    from graspme_bench.board_shared import COLUMN_DEFINITIONS

    browser.set_window_size(1400, 1000)
    for page in ("index.html", "part.html", "simple.html", "submit.html"):
        browser.get(f"{served}/{page}")
        width = browser.execute_script("return document.documentElement.clientWidth")
        scroll = browser.execute_script("return document.documentElement.scrollWidth")
        assert scroll <= width, (page, scroll, width)
    browser.get(f"{served}/part.html")
    heads = browser.find_elements(By.CSS_SELECTOR, "#methods thead th")
    titles = [h.get_attribute("title") for h in heads]
    explained = [t for t in titles if t]
    assert len(explained) >= 18 and set(explained) <= set(COLUMN_DEFINITIONS.values())
    assert heads[0].text == "#" and heads[0].get_attribute("title") == COLUMN_DEFINITIONS["rank"]
    names = browser.find_elements(By.CSS_SELECTOR, "#methods a.name")
    assert all(n.get_attribute("title") == n.get_attribute("textContent") for n in names)
    legend = browser.find_element(By.CSS_SELECTOR, "details.legend").get_attribute("textContent")
    assert all(d in legend for d in explained)
    ranks = [int(r.find_elements(By.TAG_NAME, "td")[0].text)
             for r in browser.find_elements(By.CSS_SELECTOR, "#methods tbody tr")]
    assert ranks[0] == 1 and ranks == sorted(ranks)
    assert _errors(browser) == []


def test_metrics_md_lists_the_columns_as_the_site_defines_them():
    from graspme_bench.board_shared import columns_markdown

    assert columns_markdown() in (Path(__file__).resolve().parent.parent / "docs" / "METRICS.md").read_text()


def test_the_site_files_can_be_served(board):
    _, _, _, out = board
    for p in out.rglob("*"):
        want = 0o755 if p.is_dir() else 0o644
        assert p.stat().st_mode & want == want, (p, oct(p.stat().st_mode))
