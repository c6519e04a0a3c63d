"""The `graspme-bench` command line: a thin layer over the library's functions."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import click

from graspme_bench import __version__
from graspme_bench.dataset.layout import (
    DATASET_FILE,
    annotations_sha256,
    open_dataset,
    open_subset,
    scene_index,
)
from graspme_bench.errors import GraspmeError

_RESUMES = {"now": False}  # set by the commands that pick up where they stopped


def _resumable() -> None:
    _RESUMES["now"] = True


def _stopped(how: str) -> str:
    """The one line for a stopped command: generate, baseline train and a score that generates
    the official ground truth resume."""
    if _RESUMES["now"]:
        return f"{how}; nothing half-written is left: run the same command again to resume"
    return (f"{how}; nothing half-written is left; this command keeps no partial results: "
            f"run it again to start over")


class Boundary(click.Group):
    """The CLI's one error boundary: the library's errors for bad input (GraspmeError and its
    subclasses, wherever in a command they are raised) become one line on stderr and exit status
    2; Ctrl-C becomes one line and 130. Nothing else is caught: a bug still shows its traceback."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except GraspmeError as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(2)
        except KeyboardInterrupt:
            click.echo(_stopped("interrupted"), err=True)
            sys.exit(130)


@click.group(cls=Boundary, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="graspme-bench")
def cli() -> None:
    """graspme-bench: the GraspME grasp-manifold benchmark.

    Generate the official splits, look at the object types, and score predictions.
    """


class Terminated(BaseException):
    """SIGTERM or SIGHUP (a scheduler, `timeout`, a container stop, a closed terminal), raised
    where the program is, as Ctrl-C raises KeyboardInterrupt: the same clean-up runs (workers
    stopped, the dataset lock released, nothing half-written under a final name)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _terminated(signum, frame):
    raise Terminated(signum)


def main(argv: list[str] | None = None) -> None:
    """Entry point: click's usage errors become one line and exit status 2; Ctrl-C, SIGTERM
    and SIGHUP stop cleanly with one line and exit status 128 + the signal."""
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _terminated)
    try:
        cli.main(args=argv, prog_name="graspme-bench", standalone_mode=False)
    except (click.exceptions.Abort, KeyboardInterrupt):
        click.echo(_stopped("interrupted"), err=True)
        sys.exit(130)
    except Terminated as e:
        name = signal.Signals(e.signum).name
        click.echo(_stopped(f"stopped by {name}"), err=True)
        sys.exit(128 + e.signum)
    except click.ClickException as e:
        click.echo(f"error: {e.format_message()}", err=True)
        sys.exit(e.exit_code)


# -- objects ---------------------------------------------------------------------------------


@cli.group()
def objects() -> None:
    """The object types (object_defs/*.toml) that the splits are made of."""


def _dataset_above(path: Path) -> Path | None:
    """The dataset folder (one with dataset.json) that `path` lies in, if any."""
    from graspme_bench.dataset.layout import is_dataset

    here = Path(path).resolve()
    return next((d for d in here.parents if is_dataset(d)), None)


def _not_an_input(path: Path, inputs: tuple = ()) -> None:
    """Refuse an output that is one of the command's inputs or lies inside a dataset folder
    (its annotations, index and images are the ground truth: only generate writes there)."""
    here = Path(path).resolve()
    for i in inputs:
        if i is not None and Path(i).resolve() == here:
            raise GraspmeError(f"refusing to write {path}: it is this command's input; name another file")
    ds = _dataset_above(path)
    if ds is not None:
        raise GraspmeError(f"refusing to write {path}: it lies in the dataset folder {ds}, whose files "
                           f"are the ground truth; write it elsewhere")


def _writable(path: Path, inputs: tuple = ()) -> None:
    """Refuse, before any work, an output file that could not be written at the end, or that
    would overwrite an input or a dataset's file (`inputs`: the command's input files)."""
    path = Path(path)
    _not_an_input(path, inputs)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise GraspmeError(f"{path} is a folder; name a file to write")
    if parent.exists() and not parent.is_dir():
        raise GraspmeError(f"cannot write {path}: {parent} is a file, not a folder")
    if not parent.is_dir():
        raise GraspmeError(f"cannot write {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise GraspmeError(f"cannot write {path}: the folder {parent} is not writable")


def _cores(workers: int | None) -> int:
    """The one default of every --workers: every core of this machine."""
    return workers if workers is not None else (os.cpu_count() or 1)


IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP"}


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
@_defs_option
def objects_check_grasps(types, instances, poses, grasps, seed, workers, json_path, defs_dir) -> None:
    """Do the true manifolds of object TYPES (default: all) hold when grasped? Each instance
    is dropped alone on the table; the benchmark's gripper closes at points along its manifold
    (straight down; from the side up a steep manifold), lifts 10 cm and holds 1 s. Prints the
    held % per type against its target (simple types 95 %, complex 85 %); exits 1 when a type
    misses it. Run it on a type you add (docs/OBJECTS.md).
    """
    from graspme_bench.grasp.check import check_grasps
    from graspme_bench.io import write_json_atomic

    if json_path is not None:
        _writable(json_path)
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


# -- score -----------------------------------------------------------------------------------


@cli.command()
@click.argument("preds", type=click.Path(path_type=Path))
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Ground truth: a subset folder made by generate, or a dataset folder with --subset.")
@click.option("--subset", default=None, help="train, val or test.")
@click.option("--split", default=None, help="Score against the official split NAME (generated into "
              "the cache if not there yet); also read from a predictions object.")
@click.option("--seed", type=int, default=None, help="Seed of --split (default 0, the official one).")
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
def score(preds, data, subset, split, seed, class_agnostic, json_out, per_category, max_size_mb,
          score_min) -> None:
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
        _writable(json_out, (preds,))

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


# -- baselines -------------------------------------------------------------------------------


@cli.group()
def baseline() -> None:
    """Baselines (plugins of the entry-point group graspme_bench.baselines)."""


@baseline.command("list")
def baseline_list() -> None:
    """The known baselines, what each does, and the options it takes."""
    from graspme_bench.baselines import registry
    from graspme_bench.baselines.options import describe

    for name in registry.known():
        p = registry.get(name)
        click.echo(f"{name:<10} {p.description}")
        for what, opts in (("run", registry.run_options(p)), ("train", registry.train_options(p))):
            if what == "train" and not registry.trains(p):
                continue
            click.echo(f"  {what}: {'no options' if not opts else 'options'}")
            for line in describe(opts):
                click.echo(f"    {line}")


def _click_option(o) -> click.Option:
    """A plugin's declared option (baselines/options.py) as a click option."""
    if o.type is bool:
        return click.Option([o.flag, o.name], is_flag=True, default=bool(o.default), help=o.help)
    if o.choices:
        typ = click.Choice(o.choices)
    elif o.type is int:
        typ = click.IntRange(None if o.min is None else int(o.min), None if o.max is None else int(o.max))
    elif o.type is float:
        typ = click.FloatRange(o.min, o.max)
    elif o.type is Path:
        typ = click.Path(path_type=Path)
    else:
        typ = str
    return click.Option([o.flag, o.name], type=typ, default=o.default, required=o.required,
                        show_default=o.default is not None, help=o.help)


class PluginCommands(click.Group):
    """`baseline run NAME` / `baseline train NAME`: one command per plugin, its flags made from
    the options the plugin declares (so a third party's plugin gets its own), beside the
    command's common ones. An unknown NAME gets the registry's "did you mean"."""

    def __init__(self, *args, action: str, common: list, example: str, **kwargs):
        super().__init__(*args, **kwargs)
        self.action, self.common, self.example = action, common, example

    def list_commands(self, ctx) -> list[str]:
        from graspme_bench.baselines import registry

        names = registry.known()
        return names if self.action == "run" else [n for n in names if registry.trains(registry.get(n))]

    def get_command(self, ctx, name: str):
        from graspme_bench.baselines import registry

        plugin = registry.get(name)  # GraspmeError with "did you mean" when unknown
        if self.action == "train" and not registry.trains(plugin):
            raise GraspmeError(f"baseline {name} does not train; these do: "
                               f"{', '.join(self.list_commands(ctx)) or 'none'}")
        opts = registry.run_options(plugin) if self.action == "run" else registry.train_options(plugin)
        taken = {p.name for p in self.common}
        clash = [o.name for o in opts if o.name in taken]
        if clash:
            raise GraspmeError(f"baseline {name} declares the option {clash[0]!r}, which "
                               f"`baseline {self.action}` has already")
        needed = " ".join(f"{o.flag} {o.name.upper()}" for o in opts if o.required)
        example = self.example.format(name=name, needed=f" {needed}" if needed else "")

        def callback(**kwargs):
            common = {p.name: kwargs.pop(p.name) for p in self.common}
            given = {k: v for k, v in kwargs.items() if v is not None}
            (_run_baseline if self.action == "run" else _train_baseline)(plugin, given, **common)

        return click.Command(name, params=[*self.common, *(_click_option(o) for o in opts)],
                             callback=callback, help=plugin.description, short_help=plugin.description,
                             epilog=f"\b\nExamples:\n  {example}")

    def resolve_command(self, ctx, args):
        cmd = self.get_command(ctx, args[0])
        return cmd.name, cmd, args[1:]


_DATA = click.Option(["--data"], type=click.Path(file_okay=False, path_type=Path), required=True,
                     help="A dataset folder (with --subset) or a subset folder.")


@baseline.group("run", cls=PluginCommands, action="run", common=[
    _DATA,
    click.Option(["--subset"], default=None, help="train, val or test."),
    click.Option(["-o", "--output"], type=click.Path(dir_okay=False, path_type=Path), required=True,
                 help="Predictions file to write (JSON)."),
], example="graspme-bench baseline run {name}{needed} --data data/part --subset test -o preds.json")
def baseline_run() -> None:
    """Run baseline NAME on a generated subset and write its predictions. Each baseline takes the
    options it declares: `baseline run NAME --help` shows them."""


def _run_baseline(plugin, options: dict, data: Path, subset: str | None, output: Path) -> None:
    from graspme_bench.baselines import registry
    from graspme_bench.io import dumps, write_bytes_atomic

    sdir = open_subset(data, subset)
    _writable(output, tuple(v for v in options.values() if isinstance(v, Path)))
    preds = registry.run(plugin, sdir, options)
    kind = getattr(plugin, "output", "predictions")
    if kind == "predictions":
        write_bytes_atomic(output, dumps(preds))
    else:  # a grasp planner: the grasp file grasp-eval takes (docs/GRASPING.md)
        write_bytes_atomic(output, dumps({"format": kind, "grasps": preds}))
    click.echo(f"wrote {len(preds)} {kind} of {plugin.name} to {output}", err=True)


@baseline.group("train", cls=PluginCommands, action="train", common=[
    click.Option(["--data"], type=click.Path(file_okay=False, path_type=Path), required=True,
                 help="A dataset folder (its train subset is used) or a subset folder."),
], example="graspme-bench baseline train {name}{needed} --data data/part")
def baseline_train() -> None:
    """Train baseline NAME from scratch (the baselines that offer training: `baseline list`).
    Each takes the options it declares: `baseline train NAME --help` shows them."""


def _train_baseline(plugin, options: dict, data: Path) -> None:
    from graspme_bench.baselines import registry

    _resumable()
    final = registry.train(plugin, data, options, log=lambda m: click.echo(m, err=True))
    click.echo(f"wrote {final}")


@baseline.command("configs")
def baseline_configs() -> None:
    """The Mask R-CNN configs (the paper's Table I) and their schedules."""
    from graspme_bench.baselines.maskrcnn.config import load_configs

    for c in load_configs().values():
        click.echo(f"{c.name:<12} {c.backbone:<9} {c.split:<8} "
                   f"{'class-agnostic' if c.class_agnostic else 'per class':<14} {c.iterations:>6} it  "
                   f"lr {c.lr:g} /10 at {', '.join(map(str, c.lr_steps))}  batch {c.batch_size}  "
                   f"{c.image_size} px")


# -- grasp-eval ------------------------------------------------------------------------------


@cli.command("grasp-eval")
@click.argument("preds", type=click.Path(path_type=Path))
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="A subset folder made by generate, or a dataset folder with --subset.")
@click.option("--subset", default=None, help="Subset of a dataset folder given with --data.")
@click.option("--grasps-per-object", default=5, show_default=True, type=click.IntRange(1, 1000),
              help="Grasps sampled along each matched object's manifold, per method.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the sampling.")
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
@click.option("--official", is_flag=True,
              help="The leaderboard's grasp protocol: the first 100 scenes, 2 grasps an object, seed 0, "
                   "top approach, class-agnostic matching (what `leaderboard add --grasps` takes); "
                   "other values of those options are refused.")
@click.pass_context
def grasp_eval_cmd(ctx, preds, data, subset, grasps_per_object, seed, approach, scenes, class_agnostic,
                   workers, json_out, quiet, official) -> None:
    """Do the predicted manifolds give grasps that hold? Rebuild each scene in pybullet, sample
    grasps along the manifold of every object in view (and along the ground truth's and random
    ones, the ceiling and the floor), and try each with a parallel gripper: approach, close, lift
    10 cm, hold 1 s. An object no prediction matches gets failed grasps; rates are given over all
    objects and over the matched ones (docs/GRASPING.md)."""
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
        _writable(json_out, (preds,))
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
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of --random.")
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
def show(subset_dir, image, images, random_n, seed, preds, view, score_min, grasps, grasp_method,
         subset, output) -> None:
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
    _writable(output, (preds, grasps))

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
def convert_ultralytics(predictions, seg_json, data_yaml, data, subset, index_base, output) -> None:
    """Ultralytics' own predictions.json (`yolo pose val ... save_json=True`: PREDICTIONS; and/or a
    segment model's, --seg) into graspme-bench predictions: categories by name through the
    data.yaml, v = 2 for each type's keypoints and 0 for padding, masks merged per object."""

    from graspme_bench.convert.from_ultralytics import convert as run
    from graspme_bench.convert.from_ultralytics import read_names
    from graspme_bench.io import dumps, write_bytes_atomic

    if predictions is None and seg_json is None:
        raise click.UsageError("give a pose predictions.json, a --seg one, or both")
    sdir = open_subset(data, subset)
    _writable(output, (predictions, seg_json, data_yaml))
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


# -- leaderboard -----------------------------------------------------------------------------

_root_option = click.option("--root", type=click.Path(file_okay=False, path_type=Path), default=None,
                            help="Leaderboard folder (default: leaderboard/ of this checkout).")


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
@_root_option
def leaderboard_add(report, method, url, config, floor, grasps, root) -> None:
    """Add the score REPORT (graspme-bench score --json) as an entry."""
    from graspme_bench import leaderboard as lb

    click.echo(f"wrote {lb.add(report, method, url, config, root, floor_path=floor, grasps_path=grasps)}")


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
    bar chart per split."""
    from graspme_bench import leaderboard as lb

    click.echo(f"wrote {lb.render(root)}")


@leaderboard.command("check")
@_root_option
@click.option("--rescore", "rescore_data", type=click.Path(file_okay=False, exists=True, path_type=Path),
              default=None, help="A folder with official data (<split>/<subset>, as generate writes "
              "it): make the predictions of every reproducible entry (oracle, random) again, "
              "re-score them and re-run the official grasp protocol on them (about 4 minutes an "
              "entry on 2 cores).")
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
@click.option("--workers", type=click.IntRange(1, 512), default=None,
              help="Processes for the grasp runs (default: every core).")
def leaderboard_remake_baselines(data, root, no_grasps, workers) -> None:
    """(Re)write the oracle and random entries of every official test subset under DATA
    (<split>/test, seed 0, 512 px), with their grasp figures, after `record-official` (a new
    benchmark version) or a new grasp protocol.
    """
    from graspme_bench import leaderboard as lb
    from graspme_bench.planner_board import remake_planner_entries

    log = lambda m: click.echo(m, err=True)  # noqa: E731
    lb.remake_baseline_entries(data, root, log=log, grasps=not no_grasps, workers=_cores(workers))
    if not no_grasps:  # the grasp planners' entries are grasp figures alone
        board = root or lb.board_dir(writing=True)
        remake_planner_entries(data, board, lb.official_digests(board), _cores(workers), log)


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
EXAMPLES = [
    ("objects list", "graspme-bench objects list"),
    ("objects show", "graspme-bench objects show mug banana -o objects.png"),
    ("objects show", "graspme-bench objects show --all -o all.png"),
    ("objects check-grasps", "graspme-bench objects check-grasps"),
    ("objects check-grasps", "graspme-bench objects check-grasps mug pliers --instances 20 --json g.json"),
    ("generate", "graspme-bench generate --split part --seed 0 --subset test --scenes 20"),
    ("generate", "graspme-bench generate --split simple --seed 0 --subset test --workers 2"),
    ("score", "graspme-bench score preds.json --data data/part/test --per-category --json report.json"),
    ("score", "graspme-bench score preds.json --data data/part --subset test --class-agnostic"),
    ("baseline list", "graspme-bench baseline list"),
    ("baseline run", "graspme-bench baseline run random --data data/part --subset test -o preds.json"),
    ("baseline run", "graspme-bench baseline run maskrcnn --checkpoint runs/R50-P-M-40/model_final.pt "
                     "--data data/part/test -o preds.json"),
    ("baseline configs", "graspme-bench baseline configs"),
    ("baseline train", "graspme-bench baseline train maskrcnn --config R50-P-M-40 --data data/part"),
    ("grasp-eval", "graspme-bench grasp-eval preds.json --data data/part/test --scenes 100 --json g.json"),
    ("show", "graspme-bench show data/part/test --images 0-3 --preds preds.json -o fig.png"),
    ("show", "graspme-bench show data/part --subset test --image 17 --view depth -o depth.png"),
    ("export yolo-pose", "graspme-bench export yolo-pose data/part data/part-yolo"),
    ("export yolo-pose", "graspme-bench export yolo-pose data/simple data/simple-yolo "
                         "--keypoint-order canonical"),
    ("convert ultralytics", "yolo pose val model=best.pt data=data/part-yolo/data.yaml split=test "
                            "save_json=True"),
    ("convert ultralytics", "graspme-bench convert ultralytics runs/pose/val/predictions.json "
                            "--names data/part-yolo/data.yaml --data data/part/test -o preds.json"),
    ("export yolo-pose", "yolo pose train data=data/part-yolo/data.yaml model=yolov8n-pose.yaml"),
    ("export yolo-seg", "graspme-bench export yolo-seg data/part data/part-yolo-seg"),
    ("export yolo-seg", "yolo segment train data=data/part-yolo-seg/data.yaml model=yolov8n-seg.yaml"),
    ("export parquet", "graspme-bench export parquet data/part data/part-hf"),
    ("export parquet", "python -c \"import datasets; print(datasets.load_dataset('data/part-hf'))\""),
    ("lock", "graspme-bench lock --split part"),
    ("verify", "graspme-bench verify data/part"),
    ("verify", "graspme-bench verify data/part/test --sample 0"),
    ("leaderboard add", "graspme-bench leaderboard add report.json --method \"My model\" --url https://..."),
    ("leaderboard render", "graspme-bench leaderboard render"),
    ("leaderboard check", "graspme-bench leaderboard check"),
    ("leaderboard check", "graspme-bench leaderboard check --rescore data"),
    ("leaderboard remake-baselines", "graspme-bench leaderboard remake-baselines data"),
    ("leaderboard record-official", "graspme-bench leaderboard record-official data/part"),
]


def _add_examples() -> None:
    by_command: dict[str, list[str]] = {}
    for path, line in EXAMPLES:
        by_command.setdefault(path, []).append(line)
    for path, lines in by_command.items():
        cmd = cli
        for name in path.split():
            cmd = cmd.commands[name]
        cmd.epilog = "\b\nExamples:\n" + "\n".join(f"  {line}" for line in lines)


_add_examples()


if __name__ == "__main__":
    main()
