"""`graspme-bench score`."""

from __future__ import annotations

from pathlib import Path

import click

from graspme_bench.cli.core import (
    _resumable,
    _writable,
    cli,
    force_option,
)

# -- score -----------------------------------------------------------------------------------


@cli.command()
@click.argument("preds", type=click.Path(path_type=Path))
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Ground truth: a subset folder made by generate, or a dataset folder with --subset.")
@click.option("--subset", default=None, help="train, val or test.")
@click.option("--split", default=None, help="Score against the official split NAME (generated into "
              "the cache if not there yet); also read from a predictions object.")
@click.option("--seed", type=click.IntRange(0), default=None,
              help="Seed of --split (default 0, the official one).")
@click.option("--class-agnostic", is_flag=True,
              help="Map every category to one 'object' (the paper's M models) for every figure but "
                   "the ranking's AP_manifold, which the report gives both ways.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the full report (JSON) here.")
@click.option("--per-category", is_flag=True, help="Also print the metrics of each category.")
@click.option("--max-size-mb", type=float, default=512, show_default=True,
              help="Refuse larger predictions files.")
@click.option("--score-min", type=click.FloatRange(0.0, 1.0), default=0.5, show_default=True,
              help="The operating point: the manifold figures (matched, IoU, mDist) are reported again "
                   "for the detections scoring at least this (recorded in the report).")
@force_option
def score(preds, data, subset, split, seed, class_agnostic, json_out, per_category, max_size_mb,
          score_min, force) -> None:
    """Score a predictions file PREDS: AP_manifold (the headline, given class-agnostic and per
    class whichever mode is asked for; the leaderboard ranks the class-agnostic one), COCO AP
    (boxes, masks, keypoints), AP_kp_sym, grasp-manifold IoU and keypoint distances, over all
    detections and at the --score-min operating point (docs/METRICS.md).

    PREDS is a COCO results list [{image_id, category_id, score, bbox?, segmentation?, keypoints?}]
    or an object {"split", "subset", "seed", "predictions": [...]}.
    """
    from graspme_bench.io import dumps, write_bytes_atomic
    from graspme_bench.score.api import score_file
    from graspme_bench.score.report import table

    if json_out:
        _writable(json_out, (preds,), force)

    def log(m: str) -> None:
        if "is not cached: generating" in m:  # the official ground truth is made: that resumes
            _resumable()
        click.echo(m, err=True)

    report = score_file(preds, data=data, subset=subset, split=split, seed=seed,
                        class_agnostic=class_agnostic, max_mb=max_size_mb, log=log, progress=True,
                        score_min=score_min)
    click.echo(table(report, per_category))
    if json_out:
        write_bytes_atomic(json_out, dumps(report))
        click.echo(f"wrote {json_out}", err=True)
