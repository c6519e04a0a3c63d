"""`graspme-bench leaderboard site OUT/`: the leaderboard as a static, self-contained site.

One page per split (the table, sortable by any column, and the chart), one page per entry (its
full config, digests, floor, per-category and grasp figures, and a few test images with its
predictions beside the truth, drawn as `show` draws them), a page on how to submit. Nothing on
a page asks another host for anything (a Content-Security-Policy says so to the browser too), so
it works from file:// and from any static host. Every string of an entry is a stranger's and is
HTML-escaped where it is written; its url is a link only when it passes the entries' rules
(board_shared.text_problems). The same entries give the same bytes (no build date).
"""

from __future__ import annotations

import hashlib
import html
import json
import os
import shutil
import tempfile
from pathlib import Path

from graspme_bench.board_shared import (
    CLUTTER_COLUMNS,
    COLUMN_DEFINITIONS,
    GRASP_COLUMNS,
    TEXT_LIMITS,
    find_subset,
    text_problems,
)
from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_bytes_atomic
from graspme_bench.specs.registry import SPLITS

MARKER = ".graspme-site"  # a folder holding this was written by `leaderboard site` (safe to replace)
CSP = ("default-src 'none'; img-src 'self'; style-src 'self'; script-src 'self'; "
       "base-uri 'none'; form-action 'none'")

CSS = """body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:84em;padding:0 1em;color:#222}
nav a{margin-right:1.2em}table{border-collapse:collapse;margin:1em 0;font-size:.9em}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th.sortable{cursor:pointer;background:#f3f3f3}th[aria-sort=ascending]::after{content:" \\25B2"}
th[aria-sort=descending]::after{content:" \\25BC"}td.num{text-align:right;white-space:nowrap}
pre{white-space:pre-wrap;word-break:break-all;background:#f7f7f7;padding:.5em;max-width:80em}
img{max-width:100%;height:auto}.note{color:#555}code{background:#f3f3f3;padding:0 .2em}
#methods{font-size:.78em}#methods th{font-weight:600;vertical-align:bottom}
#methods td,#methods th{padding:.2em .3em}
a.name{display:inline-block;max-width:11em;overflow:hidden;text-overflow:ellipsis;white-space:nowrap;
vertical-align:bottom}.std{display:block;color:#666;font-size:.85em}
.legend dt{font-weight:600;margin-top:.3em}.legend dd{margin:0 0 0 1.5em}.lead{max-width:60em}
"""

# Sorting: a click (or Enter) on a header orders the rows by that column, descending first, again
# ascending; a number cell sorts by its data-sort value, an empty one last either way.
JS = """"use strict";
function sortKey(cell) {
  var v = cell.getAttribute("data-sort");
  if (v === null) return {text: cell.textContent.trim().toLowerCase()};
  return {num: v === "" ? null : parseFloat(v)};
}
function compare(a, b, desc) {
  if ("num" in a) {
    if (a.num === null || b.num === null) return (a.num === null) - (b.num === null);
    return desc ? b.num - a.num : a.num - b.num;
  }
  return desc ? b.text.localeCompare(a.text) : a.text.localeCompare(b.text);
}
function sortTable(table, col) {
  var th = table.tHead.rows[0].cells[col];
  var desc = th.getAttribute("aria-sort") !== "descending";
  Array.prototype.forEach.call(table.tHead.rows[0].cells, function (h) { h.removeAttribute("aria-sort"); });
  th.setAttribute("aria-sort", desc ? "descending" : "ascending");
  var body = table.tBodies[0];
  var rows = Array.prototype.slice.call(body.rows);
  rows.sort(function (r, s) { return compare(sortKey(r.cells[col]), sortKey(s.cells[col]), desc); });
  rows.forEach(function (r) { body.appendChild(r); });
}
document.querySelectorAll("table.sortable").forEach(function (table) {
  Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
    th.classList.add("sortable");
    th.tabIndex = 0;
    th.addEventListener("click", function () { sortTable(table, col); });
    th.addEventListener("keydown", function (e) { if (e.key === "Enter") sortTable(table, col); });
  });
});
"""


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def _page(title: str, body: list[str], depth: int = 0) -> bytes:
    up = "../" * depth
    nav = " ".join([f'<a href="{up}index.html">leaderboard</a>']
                   + [f'<a href="{up}{s}.html">{s}</a>' for s in SPLITS]
                   + [f'<a href="{up}submit.html">submit</a>'])
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>", f'<link rel="stylesheet" href="{up}site.css">',
        f'<link rel="icon" href="{up}favicon.png">', "</head>",
        "<body>", f"<nav>{nav}</nav>", *body, f'<script src="{up}site.js"></script>', "</body>",
        "</html>", "",
    ]).encode()


def _num_cell(v, std=None) -> str:
    if v is None:
        return '<td class="num" data-sort="">–</td>'
    shown = f'{v:.1f}<span class="std">± {std:.1f}</span>' if std is not None else f"{v:.1f}"
    return f'<td class="num" data-sort="{float(v):.4f}">{shown}</td>'


def _grasp_cell(figures: dict, key: str) -> str:
    f = figures.get(key)
    if not f:
        return '<td class="num" data-sort="">–</td>'
    lo, hi = f["ci95"]
    return (f'<td class="num" data-sort="{float(f["held"]):.4f}">{f["held"]:.1f}'
            f'<span class="std">{lo:.1f}-{hi:.1f}</span></td>')


def _name(e: dict, href: str) -> str:
    """The method's name linking to its own page (its url is a link there, when it passes the rules)."""
    name = esc(e.get("method", ""))
    return f'<a class="name" href="{esc(href)}" title="{name}">{name}</a>'


def _url_link(e: dict) -> str:
    url = e.get("url") or ""
    if not url:
        return "–"
    if text_problems({"url": url}):
        return f"{esc(url)} (not a link: {esc(text_problems({'url': url})[0])})"
    return f'<a href="{esc(url)}" rel="nofollow noopener noreferrer">{esc(url)}</a>'


# -- the figures of an entry ------------------------------------------------------------------

def _metrics_rows(report_like: dict) -> list[str]:
    from graspme_bench.leaderboard import COLUMNS, RANK_COLUMNS

    rank = report_like.get("ranking") or {}
    m = report_like.get("metrics") or {}
    out = [f"<tr><th>{c}</th>{_num_cell(rank.get(k))}</tr>" for k, c in RANK_COLUMNS]
    out += [f"<tr><th>{c}</th>{_num_cell(m.get(k), m.get(f'{k}_std'))}</tr>" for k, c in COLUMNS]
    return out


def _per_category(report: dict) -> list[str]:
    from graspme_bench.leaderboard import COLUMNS

    per = report.get("per_category") or {}
    if not per:
        return ['<p class="note">No per-category figures in this report.</p>']
    columns = [("AP_manifold", "AP<sup>manifold</sup>"), *COLUMNS]
    head = "<th>category</th>" + "".join(f"<th>{c}</th>" for _, c in columns)
    rows = []
    for cat in sorted(per):
        m = per[cat] or {}
        cells = "".join(_num_cell(m.get(k), m.get(f"{k}_std")) for k, _ in columns)
        rows.append(f"<tr><td>{esc(cat)}</td>{cells}</tr>")
    return ['<table class="sortable" id="per-category">', f"<thead><tr>{head}</tr></thead>", "<tbody>",
            *rows, "</tbody>", "</table>"]


def _grasp_section(e: dict) -> list[str]:
    g = e.get("grasps")
    if not g:
        return ["<h2>Grasp track</h2>", '<p class="note">No grasp run recorded for this entry.</p>']
    figures = g.get("figures") or {}
    rows = []
    for key in ("held_all", "held_matched", "ceiling_all", "ceiling_matched", "floor_all", "floor_matched"):
        f = figures.get(key)
        if f:
            lo, hi = f["ci95"]
            rows.append(f"<tr><th>{esc(key)}</th><td class=num>{f['held']:.1f}</td>"
                        f"<td class=num>{lo:.1f}-{hi:.1f}</td><td class=num>{f['collided']:.1f}</td>"
                        f"<td class=num>{f['objects']}</td></tr>")
    return ["<h2>Grasp track</h2>",
            f"<p>Protocol {esc(g.get('grasp_eval_version', ''))}: the first {esc(g.get('scenes', ''))} test "
            f"scenes; {esc(g.get('matched', ''))} of {esc(g.get('objects', ''))} objects matched by a "
            "prediction.</p>",
            "<table><thead><tr><th>figure</th><th>held %</th><th>95 % interval</th><th>collided %</th>"
            "<th>objects</th></tr></thead><tbody>", *rows, "</tbody></table>",
            "<details><summary>settings</summary>",
            f"<pre>{esc(json.dumps(g.get('settings', {}), indent=1, sort_keys=True))}</pre></details>"]


DIGEST_KEYS = ("dataset_sha256", "split_spec_sha256", "predictions_sha256", "entry_sha256")


def _facts(e: dict, kind: str) -> list[str]:
    from graspme_bench.leaderboard import scored_mode

    rows = [("split", e.get("split")), ("subset", e.get("subset")), ("seed", e.get("seed", "–")),
            ("date", e.get("date")), ("metric version", e.get("metric_version", "–"))]
    if kind == "method" and "report" in e:
        rows.append(("scored", scored_mode(e)))
    rep = e.get("reproduce")
    if rep:
        opts = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in sorted((rep.get("options") or {}).items()))
        rows.append(("reproduce", f"graspme-bench baseline run {rep.get('baseline')} {opts}".strip()))
    rows += [(k, e.get(k, "–")) for k in DIGEST_KEYS]
    out = ["<table><tbody>", f"<tr><th>url</th><td>{_url_link(e)}</td></tr>"]
    out += [f"<tr><th>{esc(k)}</th><td><code>{esc(v)}</code></td></tr>" for k, v in rows]
    out += ["</tbody></table>", "<h2>Config</h2>", f"<pre>{esc(e.get('config') or '–')}</pre>"]
    return out


# -- images: the truth beside the entry's predictions ----------------------------------------

class _Sources:
    """What the images are drawn from. An entry's predictions: a file in --predictions whose SHA-256
    is the one the entry scored, or, for a reproducible entry, the baseline run again on the data
    (kept only when it gives the same bytes). Each subset's digest and image ids, read once a
    build (its entries share them)."""

    def __init__(self, folder: Path | None, log):
        self.by_digest: dict[str, Path] = {}
        self.log = log
        self._subsets: dict[Path, tuple[str, dict[int, int]]] = {}
        for p in sorted(Path(folder).glob("*.json")) if folder else []:
            self.by_digest.setdefault(hashlib.sha256(p.read_bytes()).hexdigest(), p)

    def subset(self, subset_dir: Path) -> tuple[str, dict[int, int]]:
        """The SHA-256 of its annotations and its image ids by scene index."""
        if subset_dir not in self._subsets:
            from graspme_bench.dataset.layout import annotations_sha256, read_annotations, scene_index

            ids = {scene_index(im["id"]): im["id"] for im in read_annotations(subset_dir)["images"]}
            self._subsets[subset_dir] = (annotations_sha256(subset_dir), ids)
        return self._subsets[subset_dir]

    def of(self, e: dict, subset_dir: Path) -> tuple[bytes | None, str]:
        digest = e.get("predictions_sha256")
        if digest in self.by_digest:
            return self.by_digest[digest].read_bytes(), f"predictions {self.by_digest[digest].name}"
        rep = e.get("reproduce")
        if rep:
            from graspme_bench.leaderboard import baseline_predictions

            self.log(f"making {e.get('method')!r}'s predictions again ({rep.get('baseline')})")
            data = baseline_predictions(rep["baseline"], rep.get("options") or {}, subset_dir)
            if hashlib.sha256(data).hexdigest() == digest:
                return data, "predictions made again by its baseline (the same bytes it scored)"
            return None, "its baseline made other predictions than those it scored: not shown"
        return None, "its predictions are not kept (no file in --predictions has their SHA-256)"


def _draw(subset_dir: Path, scenes: list[int], ids: dict[int, int], preds: bytes | None, folder: Path,
          stem: str) -> list[str]:
    """PNG files of the truth (and the predictions) on each scene (image `ids` by scene); their names."""
    import io

    from graspme_bench.viz.show import show

    names = []
    with tempfile.TemporaryDirectory() as tmp:
        preds_path = None
        if preds is not None:  # only the records of these scenes: show reads and checks the file whole
            records = json.loads(preds)
            if isinstance(records, list):
                keep = {ids[n] for n in scenes}
                records = [r for r in records if isinstance(r, dict) and r.get("image_id") in keep]
            preds_path = Path(tmp) / "predictions.json"
            preds_path.write_text(json.dumps(records))
        for n in scenes:
            name = f"{stem}-scene-{n}.png"
            img = show(subset_dir, [n], preds_path, columns=2)
            buf = io.BytesIO()
            img.save(buf, format="PNG", optimize=True)
            write_bytes_atomic(folder / name, buf.getvalue(), durable=False)
            names.append(name)
    return names


def _images_section(e: dict, data: Path | None, sources: _Sources, folder: Path, stem: str,
                    count: int) -> list[str]:
    out = ["<h2>Test images</h2>"]
    if data is None or count == 0:
        return out + ['<p class="note">No images: the site was built without --data.</p>']
    subset_dir = find_subset(data, e.get("split", ""), e.get("subset", ""))
    digest, ids = sources.subset(subset_dir) if subset_dir is not None else (None, {})
    if digest is None or digest != e.get("dataset_sha256"):
        return out + [f'<p class="note">No images: {esc(data)} holds no {esc(e.get("split"))}/'
                      f'{esc(e.get("subset"))} with the ground truth this entry was scored on.</p>']
    scenes = sorted(ids)[:count]
    no_manifolds = (None, "a grasp planner: no manifolds")
    data_bytes, source = sources.of(e, subset_dir) if "report" in e else no_manifolds
    names = _draw(subset_dir, scenes, ids, data_bytes, folder, stem)
    what = "the ground truth (left) and the predictions (right)" if data_bytes else "the ground truth"
    out.append(f'<p class="note">Scenes {scenes[0]} to {scenes[-1]}: {what}; {esc(source)}.</p>')
    return out + [f'<p><img src="{esc(n)}" alt="scene {i}: {what}"></p>'
                  for i, n in zip(scenes, names, strict=True)]


# -- pages ------------------------------------------------------------------------------------

def _head(key: str, label: str) -> str:
    """A column header with its definition as the tooltip (COLUMN_DEFINITIONS)."""
    d = COLUMN_DEFINITIONS.get(key)
    return f'<th title="{esc(d)}">{label}</th>' if d else f"<th>{label}</th>"


def _legend(keys: list[tuple[str, str]]) -> list[str]:
    """The definitions of a table's columns, under it (the same text as the tooltips)."""
    items = [f"<dt>{label}</dt><dd>{esc(COLUMN_DEFINITIONS[k])}</dd>" for k, label in keys
             if k in COLUMN_DEFINITIONS]
    return ['<details class="legend"><summary>What the columns mean</summary><dl>', *items, "</dl></details>"]


def _ranks(rows: list[tuple[str, dict]]) -> list[int]:
    """Competition ranks by the ranked figure (1, 2, 2, 4); rows are in table order already."""
    from graspme_bench.leaderboard import ranked

    out, prev = [], None
    for n, (_, e) in enumerate(rows, start=1):
        v = ranked(e["report"])
        out.append(out[-1] if out and v == prev else n)
        prev = v
    return out


def _method_table(rows: list[tuple[str, dict]]) -> list[str]:
    from graspme_bench.leaderboard import COLUMNS, RANK_COLUMNS, scored_mode

    # (no subset column: every entry is on the official test subset, the site's heading says so)
    keys = [("rank", "#"), ("method", "method"), *RANK_COLUMNS, *COLUMNS, *GRASP_COLUMNS,
            ("scored", "scored"), ("date", "date")]
    out = ['<table class="sortable" id="methods">', "<thead><tr>" + "".join(_head(k, c) for k, c in keys)
           + "</tr></thead>", "<tbody>"]
    for place, (href, e) in zip(_ranks(rows), rows, strict=True):
        rank = e["report"].get("ranking") or {}
        m = e["report"]["metrics"]
        figures = (e.get("grasps") or {}).get("figures") or {}
        cells = [f'<td class="num" data-sort="{-place}">{place}</td>', f"<td>{_name(e, href)}</td>"]
        cells += [_num_cell(rank.get(k)) for k, _ in RANK_COLUMNS]
        cells += [_num_cell(m.get(k), m.get(f"{k}_std")) for k, _ in COLUMNS]
        cells += [_grasp_cell(figures, k) for k, _ in GRASP_COLUMNS]
        cells += [f"<td>{esc(scored_mode(e))}</td>", f"<td>{esc(e.get('date'))}</td>"]
        out.append("<tr>" + "".join(cells) + "</tr>")
    return out + ["</tbody>", "</table>", *_legend(keys)]


def _clutter_cell(figures: dict, key: str) -> str:
    from graspme_bench.grasp.clutter_official import figure_ok

    f = figures.get(key) if isinstance(figures, dict) else None
    if not f or not figure_ok(f):
        return '<td class="num" data-sort="">–</td>'
    d = 2 if key == "attempts_per_object" else 1
    lo, hi = f["ci95"]
    shown = f'{f["value"]:.{d}f} ({lo:.{d}f}-{hi:.{d}f})'
    return f'<td class="num" data-sort="{float(f["value"]):.4f}">{shown}</td>'


def _clutter_table(rows: list[tuple[str, dict]]) -> list[str]:
    heads = ["method", "scenes", "objects"] + [c for _, c in CLUTTER_COLUMNS]
    out = ['<p class="note">The first 50 test scenes cleared one grasp at a time (docs/GRASPING.md, '
           '"Clearing the table"); 95 % intervals over scenes.</p>',
           '<table class="sortable" id="clutter">', "<thead><tr>" + "".join(f"<th>{h}</th>" for h in heads)
           + "</tr></thead>", "<tbody>"]
    for href, e in rows:
        c = e.get("clutter")
        if not c:
            continue
        figures = c.get("figures") or {}
        cells = [f"<td>{_name(e, href)}</td>", f'<td class="num">{esc(c.get("scenes"))}</td>',
                 f'<td class="num">{esc(c.get("objects"))}</td>']
        cells += [_clutter_cell(figures, k) for k, _ in CLUTTER_COLUMNS]
        out.append("<tr>" + "".join(cells) + "</tr>")
    return out + ["</tbody>", "</table>"]


def _clutter_section(e: dict) -> list[str]:
    c = e.get("clutter")
    if not c:
        return ["<h2>Clearing the table</h2>", '<p class="note">No clutter run recorded for this entry.</p>']
    figures = c.get("figures") or {}
    rows = [f"<tr><th>{col}</th>{_clutter_cell(figures, k)}</tr>" for k, col in CLUTTER_COLUMNS]
    plugin = c.get("plugin") if isinstance(c.get("plugin"), dict) else {}
    made = {"settings": c.get("settings"), "plugin": plugin}
    return ["<h2>Clearing the table</h2>",
            f"<p>Protocol {esc(c.get('clutter_version', ''))}: the first {esc(c.get('scenes', ''))} test "
            f"scenes, {esc(c.get('objects', ''))} objects, {esc(c.get('attempts', ''))} attempts; plugin "
            f"<code>{esc(plugin.get('name', ''))}</code>.</p>",
            "<table><tbody>", *rows, "</tbody></table>",
            "<details><summary>settings, plugin options and model files</summary>",
            f"<pre>{esc(json.dumps(made, indent=1, sort_keys=True))}</pre></details>"]


def _planner_table(rows: list[tuple[str, dict]]) -> list[str]:
    heads = ["method", "subset", "grasps"] + [c for _, c in GRASP_COLUMNS] + ["date"]
    out = ['<table class="sortable" id="planners">', "<thead><tr>" + "".join(f"<th>{h}</th>" for h in heads)
           + "</tr></thead>", "<tbody>"]
    for href, e in rows:
        figures = e["grasps"].get("figures") or {}
        cells = [f"<td>{_name(e, href)}</td>", f"<td>{esc(e.get('subset'))}</td>",
                 f"<td>{esc(e['grasps'].get('kind', ''))}</td>"]
        cells += [_grasp_cell(figures, k) for k, _ in GRASP_COLUMNS] + [f"<td>{esc(e.get('date'))}</td>"]
        out.append("<tr>" + "".join(cells) + "</tr>")
    return out + ["</tbody>", "</table>"]


def _learning_curve(split: str) -> Path | None:
    """The reference model's learning curve on this split (docs/learning_curve_<split>.png), if any."""
    from graspme_bench.resources import data_dir

    try:
        p = data_dir("docs") / f"learning_curve_{split}.png"
    except FileNotFoundError:
        return None
    return p if p.is_file() else None


def _split_page(split: str, links: list, plinks: list, curve: str | None = None) -> bytes:
    """A split's page: the methods' table and chart, clearing the table, the grasp planners."""
    body = [f"<h1>{split}</h1>",
            f'<p class="lead">{esc(SPLIT_TEXT.get(split, ""))}. Ranked by AP<sup>manifold</sup> '
            "class-agnostic (the # column); every other column is in the mode the entry was scored in "
            "(scored). The grasp columns try each method's manifolds as grasps in simulation on the first "
            "100 test scenes: the ceiling is the same protocol on the true manifolds (about 80 % hold: "
            "what the gripper and the scenes allow), the floor random points in the true boxes; a useful "
            "method lies between them. A row's floor in its own boxes is on its page.</p>"]
    if links:
        body += _method_table(links)
        body.append(f'<p><img src="{split}.png" alt="the {split} entries\' figures"></p>')
    else:
        body.append('<p class="note">No entries yet.</p>')
    if curve:
        body += [f"<h2>The reference model's learning curve on {split}</h2>",
                 '<p class="lead">AP<sup>manifold</sup>, the other APs, IoU<sub>clip</sub> and mDist of its '
                 "kept weights on held-out val scenes, against training iterations: where the headline "
                 "leaves zero as the model learns (docs/TRAINING.md).</p>",
                 f'<p><img src="{esc(curve)}" alt="learning curve, {split}"></p>']
    if any(e.get("clutter") for _, e in links):
        body += [f"<h2>Clearing the table on {split}</h2>", *_clutter_table(links)]
    if plinks:
        body += [f"<h2>Grasp planners on {split}</h2>", *_planner_table(plinks)]
    return _page(f"graspme-bench leaderboard: {split}", body)


def _entry_page(e: dict, kind: str, stem: str, images: list[str]) -> bytes:
    body = [f"<h1>{esc(e.get('method'))}</h1>",
            f'<p><a href="{esc(stem)}.json">the entry file</a> (what <code>leaderboard check</code> '
            "validates)</p>",
            *_facts(e, kind)]
    if kind == "method":
        body += ["<h2>Metrics</h2>", "<table><tbody>", *_metrics_rows(e["report"]), "</tbody></table>"]
        if "floor" in e:
            body += ["<h2>Floor: random keypoints in its own boxes</h2>",
                     f"<p>predictions_sha256 <code>{esc(e['floor'].get('predictions_sha256', '–'))}"
                     "</code></p>",
                     "<table><tbody>", *_metrics_rows(e["floor"]), "</tbody></table>"]
        else:
            body += ["<h2>Floor</h2>", '<p class="note">No floor in its own boxes recorded.</p>']
        body += ["<h2>Per category</h2>", *_per_category(e["report"])]
    body += _grasp_section(e)
    if kind == "method":
        body += _clutter_section(e)
    body += images
    return _page(f"{e.get('method')} ({e.get('split')})", body, depth=1)


# What each split holds (docs/DATASHEET.md), for the index
SPLIT_TEXT = {
    "simple": "three primitive shapes (cuboid, cylinder, capsule), a 2-keypoint line each",
    "complex": "11 household types (apple, banana, bottle, camera, can, grenade, guitar, gun, maglite, "
               "mug, pliers), up to 10 keypoints: lines, rings and surfaces",
    "part": "8 of the Complex types: the split the paper trains its reference model on",
    "unseen": "the 3 Complex types Part leaves out (apple, guitar, maglite): generalisation of models "
              "trained on Part",
}
CITATION = ("J. Hager, R. Bauer, M. Toussaint, J. Mainprice. GraspME - Grasp Manifold Estimator. "
            "Cite the benchmark as its CITATION.cff says, naming the metric, grasp protocol and benchmark "
            "versions of the figures.")


def _latest(methods: list[tuple[str, dict]], n: int = 5) -> list[str]:
    rows = sorted(methods, key=lambda pe: (str(pe[1].get("date")), str(pe[1].get("method"))), reverse=True)
    return [f'<li>{esc(e.get("date"))}: <a href="{esc(href)}">{esc(e.get("method"))}</a> on '
            f'{esc(e.get("split"))}</li>' for href, e in rows[:n]]


def _index_page(counts: dict[str, tuple[int, int]], skipped: list[str],
                latest: list[tuple[str, dict]] = ()) -> bytes:
    from graspme_bench.grasp.evaluate import REPORT_VERSION
    from graspme_bench.score.report import METRIC_VERSION

    items = [f'<li><a href="{s}.html">{s}</a> ({esc(SPLIT_TEXT.get(s, ""))}): {n} method(s), {p} grasp '
             f"planner(s)</li>" for s, (n, p) in counts.items()]
    body = ["<h1>graspme-bench leaderboard</h1>",
            '<p class="lead"><b>Grasp manifold estimation</b>: from one RGB image of a table top, find for '
            "each object the keypoints that span the region where a parallel gripper can close on it "
            "(its grasp manifold: a line, a ring or a surface). graspme-bench generates the benchmark's "
            "fixed splits in a deterministic simulator (pybullet; the same bytes from any fresh install), "
            "scores any predictions file as untrusted input, and tries the predicted manifolds as real "
            "grasps in simulation. Every entry below was scored on the official test subsets (seed 0, "
            f"512 x 512, 4,000 scenes) under metric version {esc(METRIC_VERSION)} and grasp protocol "
            f"{esc(REPORT_VERSION)}, and keeps its predictions, so that a later metric scores it again.</p>",
            '<p class="lead">Each table is ranked by AP<sup>manifold</sup> class-agnostic: does the '
            "predicted manifold of each object overlap the true one (IoU at thresholds 0.5 to 0.95), "
            "averaged as COCO's AP; no score threshold and no added detection can raise it. Hover a "
            "column's header for its definition, or open the legend under the table; click a header to "
            "sort.</p>",
            "<h2>Splits</h2>", "<ul>", *items, "</ul>"]
    if latest:
        body += ["<h2>Latest entries</h2>", "<ul>", *_latest(list(latest)), "</ul>"]
    body += ["<h2>Submit, cite</h2>",
             '<p><a href="submit.html">How to submit an entry</a>: generate the test subset, score, '
             "optionally run the grasp track, add.</p>",
             f'<p class="lead">The paper the benchmark comes from: {esc(CITATION)}</p>']
    if skipped:
        body += ["<p class=note>Left out (they break the entries' rules; <code>leaderboard check</code> "
                 "names them):</p>",
                 "<ul>", *[f"<li>{esc(s)}</li>" for s in skipped], "</ul>"]
    return _page("graspme-bench leaderboard", body)


# The submit page's commands, in order (tests/test_site.py parses each with the CLI itself).
SUBMIT_STEPS = (
    ("Make the official test subset (4,000 scenes, about 0.3 GB)",
     "graspme-bench generate --split part --subset test --seed 0"),
    ("Predict on it with your method (a COCO results list) and score the predictions",
     "graspme-bench score preds.json --data data/part/test --json report.json"),
    ("Run the grasp track on the same predictions (optional, about 4 minutes on 2 cores)",
     "graspme-bench grasp-eval preds.json --data data/part/test --official --json grasps.json"),
    ("Add the entry in your fork of the repository (the predictions are kept, compressed, so that "
     "the entry can be scored again under a later metric)",
     'graspme-bench leaderboard add report.json --predictions preds.json --method "My model" '
     '--url https://example.org/paper --config "what it is" --grasps grasps.json'),
    ("Check and render", "graspme-bench leaderboard check && graspme-bench leaderboard render"),
)


def _submit_page() -> bytes:
    steps = SUBMIT_STEPS
    body = ["<h1>Submit an entry</h1>", "<ol>"]
    body += [f"<li>{esc(t)}:<pre>{esc(c)}</pre></li>" for t, c in steps]
    body += ["<li>Open a pull request with the new file in <code>leaderboard/entries/</code> (and the "
             "rendered README.md and chart).</li>", "</ol>",
             "<h2>Rules an entry must follow</h2>", "<ul>",
             "<li>Scored on the official ground truth (its SHA-256 is in "
             "<code>leaderboard/official.json</code>) with the current metric version; the entry's own "
             "digest covers every field.</li>",
             *[f"<li>{esc(k)}: at most {n:,} characters, no control or direction characters</li>"
               for k, n in TEXT_LIMITS.items()],
             "<li>url: an https:// or http:// address (no other scheme), without spaces, quotes or angle "
             "brackets.</li>",
             "<li>Every string is shown as text: HTML and Markdown in it are not interpreted.</li>", "</ul>",
             "<p>A grasp planner (rectangles or 6-DoF poses, no manifolds) is added with "
             "<code>graspme-bench leaderboard add-planner grasps.json --method ...</code> "
             "(docs/GRASPING.md).</p>"]
    return _page("Submit an entry", body)


def _favicon() -> bytes:
    """Two jaws around a red bar: the browser asks for an icon, and a 404 is a console error."""
    import io

    from PIL import Image, ImageDraw

    img = Image.new("RGB", (32, 32), (255, 255, 255))
    d = ImageDraw.Draw(img)
    d.rectangle((4, 4, 9, 27), fill=(60, 60, 60))
    d.rectangle((22, 4, 27, 27), fill=(60, 60, 60))
    d.rectangle((11, 13, 20, 18), fill=(214, 39, 40))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def _check_out(out: Path, root: Path, data: Path | None) -> None:
    """OUT is replaced whole: refuse anything that is not empty and not an earlier site, and the
    folders the site is made from."""
    out_r = out.resolve()
    for name, p in (("the leaderboard", root), ("--data", data)):
        if p is not None:
            p_r = Path(p).resolve()
            if out_r == p_r or p_r.is_relative_to(out_r) or out_r.is_relative_to(p_r):
                raise GraspmeError(f"OUT {out} is or holds {name} ({p}); write the site elsewhere")
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / MARKER).exists())):
        raise GraspmeError(f"{out} exists and is not a site `leaderboard site` wrote; "
                           "name a new or empty folder")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def build_site(out: Path, root: Path | None = None, data: Path | None = None,
               predictions: Path | None = None, images: int = 3, log=lambda m: None) -> Path:
    """Write the site to OUT (replaced whole, atomically: a failed build leaves the old site)."""
    from graspme_bench.leaderboard import bar_chart, board_dir, published, ranked_rows

    root = Path(root) if root is not None else board_dir()
    out = Path(out)
    _check_out(out, root, data)
    sources = _Sources(predictions, log)
    # exactly what `leaderboard check` accepts (and `render` publishes); the rest named on the index
    methods, planners, skipped = published(root)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    tmp.chmod(0o755 & ~_umask())  # mkdtemp's 0700 would keep a web server out
    try:
        (tmp / "entries").mkdir()
        for name, text in ((MARKER, "written by graspme-bench leaderboard site\n"), ("site.css", CSS),
                           ("site.js", JS)):
            (tmp / name).write_text(text)
        (tmp / "submit.html").write_bytes(_submit_page())
        (tmp / "favicon.png").write_bytes(_favicon())
        counts, every = {}, []
        for split in SPLITS:
            mine = {id(e): p for p, e in methods if e.get("split") == split}
            rows = ranked_rows([e for p, e in methods if e.get("split") == split])
            prow = [(p, e) for p, e in planners if e.get("split") == split]
            counts[split] = (len(rows), len(prow))
            links, plinks = [], []
            for kind, pairs, into in (("method", [(mine[id(e)], e) for e in rows], links),
                                      ("planner", prow, plinks)):
                for p, e in pairs:
                    stem = f"{kind}-{p.stem}"
                    log(f"{split}: {e.get('method')}")
                    shutil.copyfile(p, tmp / "entries" / f"{stem}.json")
                    imgs = _images_section(e, data, sources, tmp / "entries", stem, images)
                    (tmp / "entries" / f"{stem}.html").write_bytes(_entry_page(e, kind, stem, imgs))
                    into.append((f"entries/{stem}.html", e))
            every += links
            if links:
                (tmp / f"{split}.png").write_bytes(bar_chart(rows))
            curve = _learning_curve(split)
            if curve is not None:
                shutil.copyfile(curve, tmp / curve.name)
            (tmp / f"{split}.html").write_bytes(_split_page(split, links, plinks,
                                                            curve.name if curve else None))
        (tmp / "index.html").write_bytes(_index_page(counts, skipped, every))
        if out.exists():
            old = out.with_name(f".{out.name}-old")
            shutil.rmtree(old, ignore_errors=True)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / "index.html"
