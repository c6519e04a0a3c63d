"""What the leaderboard's two kinds of entry (leaderboard.py: methods scored on the images;
planner_board.py: grasp planners) share: entry file names, finding official data, the grasp
track's columns."""

from __future__ import annotations

import json
import re
from pathlib import Path


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "method"


def find_subset(data: Path, split: str, subset: str) -> Path | None:
    """<data>/<split>/<subset>, or <data>/<subset> when data is a dataset folder of `split`."""
    from graspme_bench.dataset.layout import DATASET_FILE, is_dataset, is_subset

    for ds in (data / split, data):
        if is_dataset(ds) and is_subset(ds / subset):
            if json.loads((ds / DATASET_FILE).read_bytes()).get("split") == split:
                return ds / subset
    return None


# What each column of the leaderboard means: the site's header tooltips and the legend under each
# table, and docs/METRICS.md's "The leaderboard's columns" (tests/test_site.py keeps them equal).
COLUMN_DEFINITIONS = {
    "rank": "Place by AP_manifold class-agnostic; equal figures share a place.",
    "AP_manifold_class_agnostic": "The headline, what the table ranks by: each detection's object is "
                                  "the one it overlaps most (by mask, else box, else OKS; at least 0.5; "
                                  "any category), and the grasp-manifold IoU of each object's best-scored "
                                  "detection decides true or false positive at thresholds 0.50:0.05:0.95, "
                                  "averaged as COCO's AP (0-100).",
    "AP_manifold_per_class": "AP_manifold with a detection's category required to be its object's.",
    "AP_bb": "COCO box AP (pycocotools' definition), in the entry's scored mode.",
    "AP_segm": "COCO mask AP; no masks: not reported.",
    "AP_kp": "COCO keypoint AP (OKS, sigma 0.05 for every keypoint).",
    "AP_kp_sym": "AP_kp with each symmetric type's keypoints taken in whichever order fits best.",
    "IoU_clip": "Mean grasp-manifold IoU of the matched objects, the regions clipped to the image "
                "(mean and standard deviation).",
    "IoU_full": "The same IoU over the whole manifold, out of view included.",
    "mDist": "Mean distance in pixels between the matched keypoints (lower is better).",
    "mDist_sym": "mDist in each symmetric type's best order.",
    "mDist_paper": "The paper's distance: each true keypoint to the nearest predicted one.",
    "matched": "Objects with a matched detection, % of all objects.",
    "held_all": "Grasp track: % of grasps that held over every object in view (an object without a "
                "prediction counts as failed grasps), with its 95 % interval.",
    "held_matched": "The same over the objects the method matched.",
    "ceiling_all": "Grasps along the true manifolds on the same objects: what the protocol allows.",
    "floor_all": "Grasps at random points in the true boxes on the same objects.",
    "scored": "The mode the other columns were scored in (class-agnostic or per class).",
}


def columns_markdown() -> str:
    """docs/METRICS.md's list of the leaderboard's columns, from COLUMN_DEFINITIONS."""
    return "\n".join(f"- `{k}`: {v}" for k, v in COLUMN_DEFINITIONS.items()) + "\n"


# The grasp track (grasp/official.py): held % with its 95 % interval over objects.
GRASP_COLUMNS = [("held_all", "grasps held % (all objects)"), ("held_matched", "held % (matched)"),
                 ("ceiling_all", "ceiling % (truth)"), ("floor_all", "floor % (random)")]


def grasp_cells(e: dict) -> list[str]:
    figures = (e.get("grasps") or {}).get("figures") or {}
    out = []
    for k, _ in GRASP_COLUMNS:
        f = figures.get(k)
        out.append("–" if not f else f"{f['held']:.1f} ({f['ci95'][0]:.1f}-{f['ci95'][1]:.1f})")
    return out


# Clearing the table (grasp/clutter_official.py): GSR and DR in %, attempts per object, each with
# its 95 % interval over scenes.
CLUTTER_COLUMNS = [("gsr", "GSR % (grasps that took an object)"), ("dr", "DR % (objects taken)"),
                   ("attempts_per_object", "attempts per object")]


def clutter_cells(e: dict) -> list[str]:
    from graspme_bench.grasp.clutter_official import figure_ok

    figures = (e.get("clutter") or {}).get("figures") or {}
    out = []
    for k, _ in CLUTTER_COLUMNS:
        f = figures.get(k) if isinstance(figures, dict) else None
        f = f if figure_ok(f) else None  # a hand-edited entry: shown as missing, never run as code
        digits = 2 if k == "attempts_per_object" else 1
        out.append("–" if not f else
                   f"{f['value']:.{digits}f} ({f['ci95'][0]:.{digits}f}-{f['ci95'][1]:.{digits}f})")
    return out


def clutter_rows(entries: list[dict], text=lambda s: s) -> list[list[str]]:
    """The split's entries with clutter figures, best DR first: [method, scenes, objects, cells...]."""
    rows = sorted((e for e in entries if e.get("clutter")),
                  key=lambda e: (-(((e["clutter"].get("figures") or {}).get("dr") or {}).get("value") or -1),
                                 e["method"]))
    return [[text(e["method"]), str(e["clutter"].get("scenes")), str(e["clutter"].get("objects")),
             *clutter_cells(e)] for e in rows]


# An entry's strings are a stranger's input (issue 44): checked on add and check, escaped where
# they are rendered. Limits in characters.
TEXT_LIMITS = {"method": 120, "config": 2000, "url": 500}


def _bad_character(text: str) -> str | None:
    import unicodedata

    for ch in text:
        if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp"):  # controls, bidi overrides, line breaks
            return f"U+{ord(ch):04X}"
    return None


def text_problems(entry: dict) -> list[str]:
    """What is wrong with an entry's free-text fields (method, config, url)."""
    out = []
    for key, limit in TEXT_LIMITS.items():
        v = entry.get(key, "")
        if not isinstance(v, str):
            out.append(f"{key} must be text")
            continue
        if len(v) > limit:
            out.append(f"{key} is {len(v):,} characters, more than {limit}")
            continue
        bad = _bad_character(v)
        if bad:
            out.append(f"{key} holds a control or direction character ({bad})")
    url = entry.get("url", "")
    if isinstance(url, str) and url and not out:
        if not re.fullmatch(r"https?://[^\s<>\"'`\\]+", url):
            out.append("url must be an https:// or http:// address without spaces, quotes or angle brackets")
    return out


_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]()|~])")


def md_text(text: str) -> str:
    """Text as Markdown shows it literally in a table cell: HTML escaped (no raw HTML), Markdown's
    punctuation (the table's | included) backslash-escaped."""
    import html

    return _MD_SPECIAL.sub(r"\\\1", html.escape(text, quote=True))


def md_name(method: str, url: str) -> str:
    """The method's name, linked to its url when it has one (checked: http(s) only)."""
    if not url:
        return md_text(method)
    from urllib.parse import quote

    return f"[{md_text(method)}](<{quote(url, safe=':/?#[]@!$&*+,;=%~.-_')}>)"
