"""`graspme-bench clutter PLUGIN`: clear the table one grasp at a time (grasp/clutter.py)."""

from __future__ import annotations

from pathlib import Path

import click

from graspme_bench.cli.baseline_cmd import PluginCommands
from graspme_bench.cli.core import FORCE_HELP, _cores, _writable, cli
from graspme_bench.dataset.layout import open_subset


def _run_clutter(plugin, options: dict, data: Path, subset: str | None, scenes: int, grasp_seed: int,
                 approach: str, workers: int | None, json_out: Path | None, quiet: bool,
                 force: bool) -> None:
    from graspme_bench.grasp.clutter import clutter, table
    from graspme_bench.io import dumps, write_bytes_atomic

    sdir = open_subset(data, subset)
    if json_out:
        _writable(json_out, tuple(v for v in options.values() if isinstance(v, Path)), force)
    report = clutter(plugin, sdir, scenes=scenes, options=options, seed=grasp_seed, approach=approach,
                     workers=_cores(workers), progress=not quiet, log=lambda m: click.echo(m, err=True))
    click.echo(table(report))
    if json_out:
        write_bytes_atomic(json_out, dumps(report))
        click.echo(f"wrote {json_out}")


@cli.group("clutter", cls=PluginCommands, action="clutter", act=_run_clutter, common=[
    click.Option(["--data"], type=click.Path(file_okay=False, path_type=Path), required=True,
                 help="A subset folder made by generate, or a dataset folder with --subset."),
    click.Option(["--subset"], default=None, help="train, val or test, when --data is a dataset folder."),
    click.Option(["--scenes"], type=click.IntRange(1), default=50, show_default=True,
                 help="The first N scenes of the subset (the docs' tables: 50)."),
    click.Option(["--grasp-seed", "grasp_seed"], type=click.IntRange(0), default=0, show_default=True,
                 help="Seed of the grasp points drawn on the manifolds (and of ties between scores)."),
    click.Option(["--approach"], type=click.Choice(["camera", "top"]), default="top", show_default=True,
                 help="camera: along the view ray; top: straight down (as grasp-eval)."),
    click.Option(["--workers"], type=click.IntRange(1, 512), default=None,
                 help="Processes (default: every core); the report does not depend on it."),
    click.Option(["--json", "json_out"], type=click.Path(dir_okay=False, path_type=Path), default=None,
                 help="Write the full report (the figures and every attempt) here."),
    click.Option(["--quiet"], is_flag=True, help="No progress line."),
    click.Option(["--force"], is_flag=True, help=FORCE_HELP),
], example="graspme-bench clutter {name}{needed} --data data/complex --subset test --scenes 50")
def clutter_cmd() -> None:
    """Can a method clear the table? Each scene is rendered with its own camera, PLUGIN predicts on
    the image (its per-image hook), the best-scored prediction's grasp is executed in pybullet,
    what it lifted is taken away and the scene rendered again, until the table is clear, 3
    attempts in a row fail, or twice as many attempts as objects were made. Reports grasp success
    rate, declutter rate and attempts per object, overall and per category, with 95 % intervals
    over scenes (docs/GRASPING.md). PLUGIN takes its `baseline run` options:
    `clutter PLUGIN --help` shows them."""
