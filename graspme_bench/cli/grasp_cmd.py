"""`graspme-bench grasp-eval` and `show`: grasps tried, scenes drawn."""

from __future__ import annotations

from pathlib import Path

import click

from graspme_bench.cli.core import (
    IMAGE_FORMATS,
    _cores,
    _writable,
    cli,
    force_option,
)
from graspme_bench.dataset.layout import (
    open_subset,
    scene_index,
)
from graspme_bench.errors import GraspmeError

# -- grasp-eval ------------------------------------------------------------------------------


@cli.command("grasp-eval")
@click.argument("preds", type=click.Path(path_type=Path))
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="A subset folder made by generate, or a dataset folder with --subset.")
@click.option("--subset", default=None, help="Subset of a dataset folder given with --data.")
@click.option("--grasps-per-object", default=5, show_default=True, type=click.IntRange(1, 1000),
              help="Grasps sampled along each matched object's manifold, per method.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Seed of the sampling.")
@click.option("--approach", type=click.Choice(["camera", "top"]), default="top", show_default=True,
              help="camera: along the view ray, from the camera's side; top: straight down.")
@click.option("--scenes", type=click.IntRange(1), default=None,
              help="Only the first N images of the subset (default: all).")
@click.option("--class-agnostic", is_flag=True, help="Match predictions to objects of any category.")
@click.option("--workers", type=click.IntRange(1, 512), default=None,
              help="Processes (default: every core); the report does not depend on it.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the full report (summary and every trial) here.")
@click.option("--quiet", is_flag=True, help="No progress line.")
@force_option
@click.option("--official", is_flag=True,
              help="The leaderboard's grasp protocol: the first 100 scenes, 2 grasps an object, seed 0, "
                   "top approach, class-agnostic matching (what `leaderboard add --grasps` takes); "
                   "other values of those options are refused.")
@click.pass_context
def grasp_eval_cmd(ctx, preds, data, subset, grasps_per_object, seed, approach, scenes, class_agnostic,
                   workers, json_out, quiet, force, official) -> None:
    """Do the predicted manifolds give grasps that hold? Rebuild each scene in pybullet, sample
    grasps along the manifold of every object in view (and along the ground truth's and random
    ones, the ceiling and the floor), and try each with a parallel gripper: approach, close, lift
    10 cm, hold 1 s. An object no prediction matches gets failed grasps; rates are given over all
    objects and over the matched ones (docs/GRASPING.md).

    PREDS is manifold predictions (what `score` takes) or a grasp planner's file {"format": F,
    "grasps": [...]} with F one of rectangles (center, angle, opening, jaw), cornell (four
    corners, read as ggcnn reads Cornell's files), poses (translation, rotation, width, optional
    depth, camera frame) or graspnet (graspnetAPI's 17-number rows); docs/GRASPING.md, "Any
    grasp planner"."""
    from graspme_bench.grasp.evaluate import OFFICIAL, grasp_eval, table, write_report

    if official:
        given = {"scenes": scenes, "grasps_per_object": grasps_per_object, "seed": seed, "approach": approach,
                 "class_agnostic": class_agnostic}
        for k, v in given.items():
            explicit = ctx.get_parameter_source(k) is not click.core.ParameterSource.DEFAULT
            if explicit and v != OFFICIAL[k]:
                raise GraspmeError(f"--official fixes --{k.replace('_', '-')} to {OFFICIAL[k]}; leave it out")
        scenes, grasps_per_object, seed = OFFICIAL["scenes"], OFFICIAL["grasps_per_object"], OFFICIAL["seed"]
        approach, class_agnostic = OFFICIAL["approach"], OFFICIAL["class_agnostic"]
    sdir = open_subset(data, subset)
    if not Path(preds).is_file():
        raise GraspmeError(f"no predictions file {preds}")
    if json_out:
        _writable(json_out, (preds,), force)
    report = grasp_eval(preds, sdir, grasps_per_object=grasps_per_object, seed=seed, approach=approach,
                        scenes=scenes, class_agnostic=class_agnostic, workers=_cores(workers),
                        progress=not quiet, log=lambda m: click.echo(m, err=True))
    click.echo(table(report))
    if json_out:
        write_report(report, json_out)
        click.echo(f"wrote {json_out}")


# -- show ------------------------------------------------------------------------------------


@cli.command()
@click.argument("subset_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--image", "image", type=int, default=None,
              help="One scene, by its index in the subset (its file number) or its COCO image id.")
@click.option("--images", "images", default=None, help="Several scene indices: 0-15, or 1,4,9.")
@click.option("--random", "random_n", type=click.IntRange(1, 64), default=None,
              help="N scenes chosen at random (with --seed).")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of --random.")
@click.option("--preds", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="A predictions file to show beside the ground truth.")
@click.option("--view", type=click.Choice(["rgb", "depth", "segmentation"]), default="rgb",
              show_default=True, help="What to draw the labels on.")
@click.option("--score-min", type=float, default=0.5, show_default=True,
              help="Show predictions scoring at least this.")
@click.option("--grasps", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="A grasp-eval --json report: draw its grasps (green held, red failed); without "
                   "--image(s) or --random, its first 4 images.")
@click.option("--grasp-method", type=click.Choice(["predictions", "ground_truth", "random"]),
              default="predictions", show_default=True, help="Whose grasps --grasps draws.")
@click.option("--subset", default=None, help="train, val or test, when DATA is a dataset folder.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Image file to write: .png (default format), .jpg or .webp.")
@force_option
def show(subset_dir, image, images, random_n, seed, preds, view, score_min, grasps, grasp_method,
         subset, output, force) -> None:
    """Draw scenes of DATA (a subset folder, or a dataset folder with --subset) with their
    labels: masks, boxes, keypoints (filled when visible, hollow when hidden) and the grasp
    manifold in black; predictions beside them.
    """

    import numpy as np

    from graspme_bench.io import write_atomic
    from graspme_bench.viz.show import parse_images
    from graspme_bench.viz.show import show as draw

    subset_dir = open_subset(subset_dir, subset)
    fmt = IMAGE_FORMATS.get(output.suffix.lower())
    if fmt is None:
        raise GraspmeError(f"{output}: write .png, .jpg or .webp (the format follows the name)")
    _writable(output, (preds, grasps), force)

    trials = None
    if grasps is not None:
        from graspme_bench.grasp.evaluate import read_report

        trials = [t for t in read_report(grasps)["trials"] if t["method"] == grasp_method]
        if all(x is None for x in (image, images, random_n)):
            images = ",".join(map(str, sorted({scene_index(t["image_id"]) for t in trials})[:4])) or None
            if images is None:
                raise GraspmeError(f"{grasps} has no {grasp_method} grasps to draw")
    if sum(x is not None for x in (image, images, random_n)) != 1:
        raise GraspmeError("choose the images with one of --image, --images or --random")
    if image is not None:
        ids = [image]
    elif images is not None:
        ids = parse_images(images)
    else:
        from graspme_bench.dataset.layout import read_annotations

        n = len(read_annotations(subset_dir)["images"])
        ids = sorted(np.random.default_rng(seed).choice(n, min(random_n, n), replace=False).tolist())
    img = draw(subset_dir, ids, preds, view, score_min, grasps=trials, grasp_label=grasp_method)
    write_atomic(output, lambda f: img.convert("RGB").save(f, format=fmt))
    click.echo(f"wrote {output} ({len(ids)} image(s))")
