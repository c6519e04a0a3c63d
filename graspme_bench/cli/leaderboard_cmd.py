"""`graspme-bench leaderboard ...`."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from graspme_bench.cli.core import (
    _cores,
    cli,
)
from graspme_bench.dataset.layout import (
    DATASET_FILE,
    annotations_sha256,
    open_dataset,
)
from graspme_bench.errors import GraspmeError

# -- leaderboard -----------------------------------------------------------------------------

_root_option = click.option("--root", type=click.Path(file_okay=False, path_type=Path), default=None,
                            help="Leaderboard folder (default: ./leaderboard when the current folder has "
                                 "one, else this checkout's; from a wheel the board it ships, read only).")


@cli.group()
def leaderboard() -> None:
    """The leaderboard: entries in leaderboard/entries/, rendered to leaderboard/README.md."""


@leaderboard.command("add")
@click.argument("report", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--method", required=True, help="The method's name as it should appear.")
@click.option("--url", default="", help="Link to the paper or code.")
@click.option("--config", default="", help="Configuration, in a few words.")
@click.option("--floor", "floor", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The score report of random keypoints in this method's own boxes (`baseline run "
                   "random --boxes PREDS`, scored alike): kept in the entry as the floor it must beat.")
@click.option("--grasps", "grasps", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The grasp track: the report `grasp-eval PREDS --official --json GRASPS` wrote on the "
                   "same predictions; its figures go into the entry (refused when made otherwise).")
@click.option("--clutter", "clutter", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Clearing the table: the report `clutter PLUGIN ... --scenes 50 --json REPORT` wrote "
                   "for the same method on the official test subset (seed 0, top-down); its figures "
                   "and the SHA-256 of the plugin's model files go into the entry.")
@click.option("--predictions", "predictions", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Required: the predictions file REPORT scored (its SHA-256 must be the report's). The "
                   "entry keeps it, gzip-compressed, in leaderboard/predictions/, so that a later metric "
                   "version can score it again (`leaderboard rescore`).")
@_root_option
def leaderboard_add(report, method, url, config, floor, grasps, clutter, predictions, root) -> None:
    """Add the score REPORT (graspme-bench score --json) as an entry, keeping the predictions it
    scored."""
    from graspme_bench import leaderboard as lb

    path = lb.add(report, method, url, config, root, floor_path=floor, grasps_path=grasps,
                  clutter_path=clutter, predictions_path=predictions)
    click.echo(f"wrote {path}")


@leaderboard.command("add-planner")
@click.argument("grasps", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--method", required=True, help="The planner's name as it should appear.")
@click.option("--url", default="", help="Link to the paper or code.")
@click.option("--config", default="", help="Configuration, in a few words.")
@_root_option
def leaderboard_add_planner(grasps, method, url, config, root) -> None:
    """Add a grasp planner (rectangles or 6-DoF poses, no manifolds): GRASPS is the report
    `grasp-eval PLANNER_FILE --official --json GRASPS` wrote; the entry holds its grasp figures."""
    from graspme_bench import leaderboard as lb
    from graspme_bench.planner_board import add_planner

    root = root or lb.board_dir(writing=True)
    click.echo(f"wrote {add_planner(grasps, method, url, config, root, lb.official_digests(root))}")


@leaderboard.command("render")
@_root_option
def leaderboard_render(root) -> None:
    """Write leaderboard/README.md (a table per split, ranked by AP_manifold class-agnostic) and a
    bar chart per split, of the entries `leaderboard check` accepts; any other is left out and
    named."""
    from graspme_bench import leaderboard as lb

    click.echo(f"wrote {lb.render(root, log=lambda m: click.echo(m, err=True))}")


@leaderboard.command("site")
@click.argument("out", type=click.Path(path_type=Path))
@_root_option
@click.option("--data", type=click.Path(file_okay=False, exists=True, path_type=Path), default=None,
              help="A folder with the official test subsets (<split>/test, as generate writes them): "
                   "each entry's page then shows its first test images, the truth beside its predictions.")
@click.option("--predictions", type=click.Path(file_okay=False, exists=True, path_type=Path), default=None,
              help="A folder of predictions files: one whose SHA-256 is an entry's predictions_sha256 is "
                   "drawn on its page (the oracle, random and axis entries are made again without it).")
@click.option("--images", type=click.IntRange(0, 20), default=3, show_default=True,
              help="Test images on each entry's page (with --data).")
def leaderboard_site(out, root, data, predictions, images) -> None:
    """Write the leaderboard as a static site to OUT (index.html; a page per split with its tables
    sortable by any column and its chart, a page per entry, a page on how to submit). It asks no
    other host for anything: open OUT/index.html from disk or put OUT on any static host. OUT is
    replaced whole, so it must be new, empty or an earlier site."""
    from graspme_bench.board_site import build_site

    log = lambda m: click.echo(m, err=True)  # noqa: E731
    click.echo(f"wrote {build_site(out, root, data, predictions, images, log=log)}")


@leaderboard.command("check")
@_root_option
@click.option("--rescore", "rescore_data", type=click.Path(file_okay=False, exists=True, path_type=Path),
              default=None, help="A folder with official data (<split>/<subset>, as generate writes "
              "it): make the predictions of every reproducible entry (oracle, random, axis) again, "
              "re-score them and re-run the official grasp protocol on them (about 4 minutes an "
              "entry on 2 cores) and the clutter protocol (about a minute).")
@click.option("--workers", type=click.IntRange(1, 512), default=None,
              help="Processes for the grasp runs of --rescore (default: every core).")
def leaderboard_check(root, rescore_data, workers) -> None:
    """Re-validate every entry (schema, digests, metric version, official ground truth); with
    --rescore also re-score the reproducible ones. Exit 1 naming a bad one.
    """
    from graspme_bench import leaderboard as lb

    if root is not None and not (Path(root) / "entries").is_dir():
        raise GraspmeError(f"no leaderboard at {root} (no entries/ folder in it)")
    problems = lb.check(root, rescore_data, log=lambda m: click.echo(m, err=True), workers=_cores(workers))
    from graspme_bench.planner_board import load_planner_entries

    n = len(lb.load_entries(root)) + len(load_planner_entries(root or lb.board_dir()))
    for p in problems:
        click.echo(f"FAIL {p}")
    click.echo(f"{n} entries, {'all valid' if not problems else f'{len(problems)} problem(s)'}")
    sys.exit(1 if problems else 0)


@leaderboard.command("remake-baselines")
@click.argument("data", type=click.Path(file_okay=False, exists=True, path_type=Path))
@_root_option
@click.option("--no-grasps", is_flag=True, help="Leave the grasp track out (it takes about 4 minutes an "
              "entry on 2 cores).")
@click.option("--no-clutter", is_flag=True, help="Leave the clutter figures out (about a minute an entry).")
@click.option("--keep", is_flag=True, help="Keep an entry's grasp and clutter figures where its predictions "
              "and the protocols are unchanged, instead of running them again (the grasp planners' "
              "entries are left as they are).")
@click.option("--workers", type=click.IntRange(1, 512), default=None,
              help="Processes for the grasp and clutter runs (default: every core).")
def leaderboard_remake_baselines(data, root, no_grasps, no_clutter, keep, workers) -> None:
    """(Re)write the oracle, random and axis entries of every official test subset under DATA
    (<split>/test, seed 0, 512 px), with their grasp and clutter figures, after `record-official`
    (a new benchmark version) or a new grasp protocol.
    """
    from graspme_bench import leaderboard as lb
    from graspme_bench.planner_board import remake_planner_entries

    log = lambda m: click.echo(m, err=True)  # noqa: E731
    lb.remake_baseline_entries(data, root, log=log, grasps=not no_grasps, workers=_cores(workers),
                               clutter=not no_clutter, keep=keep)
    if not no_grasps and not keep:  # the grasp planners' entries are grasp figures alone
        board = root or lb.board_dir(writing=True)
        remake_planner_entries(data, board, lb.official_digests(board), _cores(workers), log)


@leaderboard.command("rescore")
@click.argument("data", type=click.Path(file_okay=False, exists=True, path_type=Path))
@_root_option
@click.option("--workers", type=click.IntRange(1, 512), default=None,
              help="Processes for grasp runs where the grasp protocol changed (default: every core).")
def leaderboard_rescore(data, root, workers) -> None:
    """Score every entry again under the present metric version, from the predictions it was
    scored on (kept in leaderboard/predictions/, or the built-in baselines' made again), on the
    official test subsets under DATA (<split>/test, seed 0, 512 px), and rewrite the entries
    whose report changed (their floors too; grasp figures run again only where the grasp
    protocol changed). Run it after a metric bump; then `leaderboard render`.
    """
    from graspme_bench import leaderboard as lb

    log = lambda m: click.echo(m, err=True)  # noqa: E731
    written = lb.rescore(data, root, log=log, workers=_cores(workers))
    click.echo(f"{len(written)} entries rewritten")


@leaderboard.command("record-official")
@click.argument("data", type=click.Path(file_okay=False, path_type=Path))
@_root_option
def leaderboard_record_official(data, root) -> None:
    """Record the annotations digests of an official dataset folder DATA (seed 0, 512 px),
    after verifying it against the lock, in leaderboard/official.json."""
    import json

    from graspme_bench import leaderboard as lb
    from graspme_bench.generate.verify import verify as run_verify
    from graspme_bench.io import write_json_atomic
    from graspme_bench.specs.registry import get_split

    data = open_dataset(data).root  # a subset folder stands for its dataset
    rep = run_verify(data, sample=1)
    if not rep.ok or not any("compared with splits/" in line for line in rep.lines):
        raise GraspmeError(f"{data} is not verified official data: {(rep.problems or rep.lines)[0]}")
    meta = json.loads((data / DATASET_FILE).read_bytes())
    root = root or lb.board_dir(writing=True)
    table = lb.official_digests(root)
    for subset, n in meta["subsets"].items():
        spec_n = get_split(meta["split"]).subset_size(subset)
        if n != spec_n:
            raise GraspmeError(f"{data}/{subset} has {n} of its {spec_n} scenes; generate all of them")
        digest = annotations_sha256(data / subset)
        table[f"{meta['split']}/{subset}"] = digest
        click.echo(f"{meta['split']}/{subset}: {digest}")
    write_json_atomic(root / "official.json", dict(sorted(table.items())))


# Every command's --help ends with real examples (tests/test_cli_mistakes.py checks each has some).
