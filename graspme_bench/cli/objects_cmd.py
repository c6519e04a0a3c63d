"""`graspme-bench objects ...`: the object types."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from graspme_bench.cli.core import (
    _cores,
    _writable,
    cli,
    force_option,
)
from graspme_bench.errors import GraspmeError

# -- objects ---------------------------------------------------------------------------------


@cli.group()
def objects() -> None:
    """The object types (object_defs/*.toml) that the splits are made of."""


def _catalog(defs_dir: Path | None):
    from graspme_bench.objects.catalog import load_catalog

    return load_catalog(defs_dir)


_defs_option = click.option(
    "--defs", "defs_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
    help="Folder of object definitions (default: the shipped object_defs/).")


@objects.command("list")
@_defs_option
def objects_list(defs_dir: Path | None) -> None:
    """A table of every object type: set, keypoints, manifold, symmetry and size range."""
    from graspme_bench.objects.extent import size_range

    cat = _catalog(defs_dir)
    rows = [("name", "set", "K", "manifold", "symmetry", "size (cm, longest side)")]
    for d in cat.values():
        lo, hi = size_range(d)
        rows.append((d.name, d.set, str(d.num_keypoints), d.manifold, d.symmetry,
                     f"{lo * 100:.1f} - {hi * 100:.1f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for j, r in enumerate(rows):
        click.echo("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
        if j == 0:
            click.echo("  ".join("-" * w for w in widths))


@objects.command("check-grasps")
@click.argument("types", nargs=-1)
@click.option("--instances", default=10, show_default=True, type=click.IntRange(1, 1000),
              help="Sampled instances of each type.")
@click.option("--poses", default=3, show_default=True, type=click.IntRange(1, 100),
              help="Resting poses of each instance (dropped alone in a random orientation).")
@click.option("--grasps", default=4, show_default=True, type=click.IntRange(1, 100),
              help="Grasps tried along the true manifold in each pose.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Seed of the draws.")
@click.option("--workers", default=None, type=click.IntRange(1, 256),
              help="Processes (one type at a time each; default: every core); the report does not "
                   "depend on it.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the report here: {\"types\": {NAME: {\"trials\", \"held\", \"success\", ...}}}.")
@force_option
@_defs_option
def objects_check_grasps(types, instances, poses, grasps, seed, workers, json_path, force, defs_dir) -> None:
    """Do the true manifolds of object TYPES (default: all) hold when grasped? Each instance
    is dropped alone on the table; the benchmark's gripper closes at points along its manifold
    (straight down; from the side up a steep manifold), lifts 10 cm and holds 1 s. Prints the
    held % per type against its target (simple types 95 %, complex 85 %); exits 1 when a type
    misses it. Run it on a type you add (docs/OBJECTS.md).
    """
    from graspme_bench.grasp.check import check_grasps
    from graspme_bench.io import write_json_atomic

    if json_path is not None:
        _writable(json_path, force=force)
    report = check_grasps(list(types) or None, instances, poses, grasps, seed, _cores(workers), defs_dir,
                          progress=True)
    for name, r in report["types"].items():
        lo, hi = r["ci95"]
        click.echo(f"{name:<12} {100 * r['success']:5.1f} % held ({r['held']}/{r['trials']}, 95 % "
                   f"{100 * lo:.0f}-{100 * hi:.0f})  target {100 * r['target']:.0f} %  "
                   f"{'ok' if r['passes'] else 'BELOW'}")
    if json_path is not None:
        write_json_atomic(json_path, report)
        click.echo(f"wrote {json_path}", err=True)
    sys.exit(0 if all(r["passes"] for r in report["types"].values()) else 1)


@objects.command("show")
@click.argument("names", nargs=-1)
@click.option("--all", "all_", is_flag=True, help="Show every object type.")
@click.option("--instances", default=3, show_default=True, type=click.IntRange(1, 20),
              help="Instances (columns) per object type.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0),
              help="Seed of the instances' shape parameters.")
@click.option("--size", default=256, show_default=True, type=click.IntRange(64, 1024),
              help="Side of each cell in pixels.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="PNG file to write.")
@_defs_option
def objects_show(names, all_, instances, seed, size, output, defs_dir) -> None:
    """Render instances of object types NAMES (or --all) on a grid, with their keypoints
    (dots) and grasp manifold (black lines; outlines for surfaces)."""
    from graspme_bench.io import write_atomic
    from graspme_bench.viz.gallery import gallery

    cat = _catalog(defs_dir)
    if all_ == bool(names):
        raise GraspmeError("give object type names or --all (not both)")
    chosen = list(cat) if all_ else list(names)
    unknown = [n for n in chosen if n not in cat]
    if unknown:
        raise GraspmeError(f"unknown object type {unknown[0]!r}; known: {', '.join(cat)}")
    with click.progressbar(length=len(chosen) * instances, label="rendering",
                           file=sys.stderr) as bar:
        img = gallery([cat[n] for n in chosen], instances, seed, size, progress=bar.update)
    write_atomic(output, lambda f: img.save(f, format="PNG"))
    click.echo(f"wrote {output} ({len(chosen)} types x {instances} instances)")
