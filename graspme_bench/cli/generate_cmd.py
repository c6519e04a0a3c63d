"""`graspme-bench generate`, `lock` and `verify`: making the data and checking it."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from graspme_bench.cli.core import (
    _cores,
    _resumable,
    cli,
)
from graspme_bench.dataset.layout import (
    open_dataset,
)

# -- generate --------------------------------------------------------------------------------


@cli.command()
@click.option("--split", required=True, metavar="NAME",
              help="simple, complex, part or unseen (splits/NAME.toml).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0),
              help="Seed of the split; the official benchmark is seed 0.")
@click.option("--subset", "subsets", multiple=True, metavar="NAME[=N]",
              help="train, val or test; repeat for several. NAME=N makes its first N scenes (over "
                   "--scenes), e.g. --subset train=300 --subset val=50. Default: every subset of the split.")
@click.option("--scenes", type=click.IntRange(1), default=None,
              help="Make the first N scenes of each chosen subset (default: the official size).")
@click.option("--workers", type=click.IntRange(1, 512), default=None,
              help="Worker processes (default: all cores). The bytes do not depend on it.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (default: data/<split>).")
@click.option("--image-size", type=click.IntRange(32, 4096), default=None,
              help="Image side in pixels (default: the split's, 512). Not the official data if changed.")
@click.option("--renderer", type=click.Choice(["tiny", "egl"]), default="tiny", show_default=True,
              help="tiny: pybullet's TinyRenderer (CPU, canonical, the official data). egl: pybullet's "
                   "EGL plugin (GPU or Mesa llvmpipe), faster; recorded in dataset.json, never official.")
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: a process pool on this machine. ray: each shard a Ray task (pip install "
                   "'graspme-bench[ray]'); the same bytes.")
@click.option("--address", default=None,
              help="With --executor ray: the cluster's address (default: start Ray here).")
@click.option("--ray-return-files", is_flag=True,
              help="With --executor ray: workers send their files to this machine (for workers that "
                   "do not share its file system).")
@click.option("--repair", is_flag=True,
              help="Check the scenes already made against the index's digests and make damaged ones again.")
@click.option("--quiet", is_flag=True, help="No progress line.")
def generate(split, seed, subsets, scenes, workers, out, image_size, renderer, executor, address,
             ray_return_files, repair, quiet) -> None:
    """Render a split's scenes with annotations into a folder (resumable, deterministic).

    The same split, seed, subset and scene index give the same bytes whatever the worker
    count or order; a killed run, started again with the same arguments, completes only what
    is missing. The layout is described in docs/FORMAT.md.
    """
    _resumable()
    from graspme_bench.generate.request import Request, plan, scenes_of, validate
    from graspme_bench.generate.run import generate as run
    from graspme_bench.specs.registry import get_split

    if executor != "ray" and (address is not None or ray_return_files):
        raise click.BadParameter("--address and --ray-return-files are for --executor ray",
                                 param_hint="--executor")
    names, counts_given = [], []
    for item in subsets:
        name, eq, count = item.partition("=")
        if eq and not (count.isdigit() and int(count) >= 1):
            raise click.BadParameter(f"{item!r}: N in NAME=N must be a whole number >= 1",
                                     param_hint="--subset")
        if name in names:
            raise click.BadParameter(f"subset {name!r} given twice", param_hint="--subset")
        names.append(name)
        if eq:
            counts_given.append((name, int(count)))
    req = Request(split=split, seed=seed, subsets=tuple(names), scenes=scenes,
                  subset_scenes=tuple(counts_given),
                  workers=_cores(workers),
                  out=out or Path("data") / split, image_size=image_size, renderer=renderer,
                  executor=executor, address=address, ray_return_files=ray_return_files,
                  repair=repair)
    validate(req)  # a mistake gets its one line before any plan is printed
    spec = get_split(split)
    chosen = [(s, n) for s, n in spec.subsets if not names or s in names]
    counts = [(s, scenes_of(req, s) or n) for s, n in chosen]
    total = sum(n for _, n in counts)
    if total >= 1000 and not quiet:  # a long official step: say what it will do, up front
        click.echo(f"{split}: {total:,} scenes ({', '.join(f'{s} {n:,}' for s, n in counts)}) into "
                   f"{req.out}: {plan(total, req.workers, image_size or spec.image_size)}; "
                   f"--subset and --scenes make less, --out puts it elsewhere", err=True)
    run(req, progress=not quiet, log=lambda m: click.echo(m, err=True))


# -- lock and verify ---------------------------------------------------------------------------


@cli.command()
@click.option("--split", "splits", multiple=True, metavar="NAME",
              help="Split(s) to lock (default: all four).")
@click.option("--scenes", default=20, show_default=True, type=click.IntRange(1, 1000),
              help="Scenes per subset the lock covers.")
@click.option("--workers", default=None, type=click.IntRange(1, 256),
              help="Worker processes (default: every core); the lock does not depend on it.")
def lock(splits, scenes, workers) -> None:
    """Write splits/<split>.lock: the SHA-256 of every file of the first scenes of each
    official subset (seed 0), made here. Commit it; verify and the tests compare with it."""
    from graspme_bench.generate.lock import make_lock, write_lock
    from graspme_bench.specs.registry import SPLITS

    for split in splits or SPLITS:
        path = write_lock(split, make_lock(split, scenes, _cores(workers),
                                           log=lambda m: click.echo(m, err=True)))
        click.echo(f"wrote {path}")


@cli.command()
@click.argument("root", type=click.Path(file_okay=False, path_type=Path))
@click.option("--sample", default=3, show_default=True, type=click.IntRange(0),
              help="Scenes per subset to regenerate here and compare byte for byte.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0),
              help="Seed of the choice of sampled scenes.")
def verify(root, sample, seed) -> None:
    """Check a dataset folder: every file present with its recorded digest and nothing extra;
    the official lock, where it is an official split; and that sampled scenes regenerate here
    to the same bytes. Exits 1 on any mismatch, naming the file."""
    from graspme_bench.generate.verify import verify as run

    view = open_dataset(root)
    if view.root != root:
        click.echo(f"{root} is the {root.name} subset of the dataset {view.root}: verifying the dataset",
                   err=True)
    rep = run(view.root, sample, seed, log=lambda m: click.echo(m, err=True))
    for line in rep.lines:
        click.echo(line)
    for p in rep.problems[:50]:
        click.echo(f"FAIL {p}")
    if len(rep.problems) > 50:
        click.echo(f"... and {len(rep.problems) - 50} more")
    click.echo("verify: ok" if rep.ok else f"verify: {len(rep.problems)} problem(s)")
    sys.exit(0 if rep.ok else 1)
