"""`graspme-bench export ...` and `convert ...`: other tools' formats."""

from __future__ import annotations

import os
from pathlib import Path

import click

from graspme_bench.cli.core import (
    _dataset_above,
    _writable,
    cli,
    force_option,
)
from graspme_bench.dataset.layout import (
    open_subset,
)
from graspme_bench.errors import GraspmeError

# -- convert ---------------------------------------------------------------------------------


@cli.group()
def convert() -> None:
    """Other tools' prediction files into predictions `score` takes."""


@convert.command("ultralytics")
@click.argument("predictions", type=click.Path(dir_okay=False, path_type=Path), required=False)
@click.option("--seg", "seg_json", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="A `yolo segment val ... save_json=True` predictions.json of the same images: its masks "
                   "join the pose detections of the same category with box IoU >= 0.5.")
@click.option("--names", "data_yaml", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The data.yaml the model was trained with (its names map class indices to our "
                   "categories).")
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="The subset the predictions are of: a subset folder, or a dataset folder with --subset.")
@click.option("--subset", default=None, help="train, val or test (with a dataset folder).")
@click.option("--index-base", type=click.Choice(["auto", "0", "1"]), default="auto", show_default=True,
              help="Whether the file's category_id counts classes from 1 (Ultralytics 8.4 on a dataset that "
                   "is not COCO) or from 0 (older versions); auto: from 1 unless an id 0 shows 0, refused "
                   "when the ids fit neither.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The predictions file to write.")
@force_option
def convert_ultralytics(predictions, seg_json, data_yaml, data, subset, index_base, output, force) -> None:
    """Ultralytics' own predictions.json (`yolo pose val ... save_json=True`: PREDICTIONS; and/or a
    segment model's, --seg) into graspme-bench predictions: categories by name through the
    data.yaml, v = 2 for each type's keypoints and 0 for padding, masks merged per object."""

    from graspme_bench.convert.from_ultralytics import convert as run
    from graspme_bench.convert.from_ultralytics import read_names
    from graspme_bench.io import dumps, write_bytes_atomic

    if predictions is None and seg_json is None:
        raise click.UsageError("give a pose predictions.json, a --seg one, or both")
    sdir = open_subset(data, subset)
    _writable(output, (predictions, seg_json, data_yaml), force)
    from graspme_bench.dataset.layout import read_annotations

    coco = read_annotations(sdir)
    preds, counts = run(predictions, read_names(data_yaml), coco["categories"],
                        {im["id"] for im in coco["images"]}, seg_json, index_base)
    write_bytes_atomic(output, dumps(preds))
    click.echo(f"wrote {len(preds)} predictions to {output} ({counts['pose']} pose detections, "
               f"{counts['segment']} masks, {counts['merged']} merged); score with: graspme-bench "
               f"score {output} --data {sdir}", err=True)


# -- export ----------------------------------------------------------------------------------


@cli.group()
def export() -> None:
    """Export a generated dataset for other training tools."""


def _output_folder(out: Path) -> None:
    """Refuse, before any work, an output folder that cannot be made or written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise GraspmeError(f"{out} is a file; name a folder to write the export into")
    from graspme_bench.dataset.layout import is_dataset

    if is_dataset(out) or _dataset_above(out) is not None:
        raise GraspmeError(f"refusing to export into {out}: it is (or lies in) a dataset folder, whose "
                           f"files are the ground truth; name another folder")
    parent = next((p for p in [out, *out.parents] if p.exists()), Path("."))
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise GraspmeError(f"cannot write into {out}: {parent} is not a writable folder")
    # an export writes over an export of its own (data.yaml: Ultralytics; README.md with data/:
    # Hugging Face), never into an unrelated folder that holds other files
    ours = (out / "data.yaml").is_file() or ((out / "README.md").is_file() and (out / "data").is_dir())
    if out.is_dir() and any(out.iterdir()) and not ours:
        raise GraspmeError(f"{out} is not empty and holds no earlier export; name a new or empty folder")


@export.command("yolo-pose")
@click.argument("data", type=click.Path(file_okay=False, path_type=Path))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--keypoint-order", type=click.Choice(["as-labelled", "canonical"]), default="as-labelled",
              show_default=True,
              help="canonical: the reversible types (simple objects, can, apple) listed from the end further "
                   "left in the image, ties the upper one, for a pose loss without symmetry; the scorer "
                   "reads the labels' own order (docs/TRAINING.md).")
def export_yolo(data, out, keypoint_order) -> None:
    """An Ultralytics pose dataset (images, labels, data.yaml with kpt_oks_sigmas and kpt_names)
    from dataset folder DATA. Keypoints outside the image and padding are written 0 0 0, as
    Ultralytics expects (docs/FORMAT.md, "Exports"): it prints, and writes to OUT/export.json,
    how many real keypoints that drops per subset and the AP_kp the labels read back score.
    """
    from graspme_bench.export.yolo import export_yolo_pose

    _output_folder(out)
    path = export_yolo_pose(data, out, log=lambda m: click.echo(m, err=True), keypoint_order=keypoint_order)
    click.echo(f"wrote {path} (and export.json: what the labels cannot carry); train with: "
               f"yolo pose train data={out}/data.yaml")


@export.command("yolo-seg")
@click.argument("data", type=click.Path(file_okay=False, path_type=Path))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
def export_yolo_seg_cmd(data, out) -> None:
    """An Ultralytics segmentation dataset (images, polygon labels, data.yaml) from dataset
    folder DATA: each visible mask's outline; a mask in pieces joined into one polygon.
    """
    from graspme_bench.export.yolo import export_yolo_seg

    _output_folder(out)
    click.echo(f"wrote {export_yolo_seg(data, out)}; train with: yolo segment train data={out}/data.yaml")


@export.command("parquet")
@click.argument("data", type=click.Path(file_okay=False, path_type=Path))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
def export_parquet_cmd(data, out) -> None:
    """Parquet shards with image bytes and all labels (Hugging Face datasets, pandas, DuckDB)."""
    from graspme_bench.export.parquet_export import export_parquet

    _output_folder(out)
    paths = export_parquet(data, out)
    click.echo(f"wrote {len(paths)} shard(s) under {out}")
