"""`graspme-bench baseline ...`: the plugins' run, train, list and configs."""

from __future__ import annotations

from pathlib import Path

import click

from graspme_bench.cli.core import (
    FORCE_HELP,
    _resumable,
    _writable,
    cli,
)
from graspme_bench.dataset.layout import (
    open_subset,
)
from graspme_bench.errors import GraspmeError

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
    elif o.type is int and (o.min is not None or o.max is not None):
        typ = click.IntRange(None if o.min is None else int(o.min), None if o.max is None else int(o.max))
    elif o.type is int:
        typ = click.INT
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

    def __init__(self, *args, action: str, common: list, example: str, act=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.action, self.common, self.example = action, common, example
        # what the command does with (plugin, its options, the common options)
        self.act = act

    def list_commands(self, ctx) -> list[str]:
        from graspme_bench.baselines import registry

        names = registry.known()
        if self.action == "run":
            return names
        able = registry.trains if self.action == "train" else registry.has_image_hook
        return [n for n in names if able(registry.get(n))]

    def get_command(self, ctx, name: str):
        from graspme_bench.baselines import registry

        plugin = registry.get(name)  # GraspmeError with "did you mean" when unknown
        if self.action == "train" and not registry.trains(plugin):
            raise GraspmeError(f"baseline {name} does not train; these do: "
                               f"{', '.join(self.list_commands(ctx)) or 'none'}")
        if self.action == "clutter":
            registry.require_image_hook(plugin)
        opts = registry.train_options(plugin) if self.action == "train" else registry.run_options(plugin)
        taken = {p.name for p in self.common}
        clash = [o.name for o in opts if o.name in taken]
        if clash:
            raise GraspmeError(f"baseline {name} declares the option {clash[0]!r}, which "
                               f"`{ctx.command_path}` has already")
        needed = " ".join(f"{o.flag} {o.name.upper()}" for o in opts if o.required)
        example = self.example.format(name=name, needed=f" {needed}" if needed else "")

        def callback(**kwargs):
            common = {p.name: kwargs.pop(p.name) for p in self.common}
            given = {k: v for k, v in kwargs.items() if v is not None}
            act = self.act or (_run_baseline if self.action == "run" else _train_baseline)
            act(plugin, given, **common)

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
    click.Option(["--force"], is_flag=True, help=FORCE_HELP),
], example="graspme-bench baseline run {name}{needed} --data data/part --subset test -o preds.json")
def baseline_run() -> None:
    """Run baseline NAME on a generated subset and write its predictions. Each baseline takes the
    options it declares: `baseline run NAME --help` shows them."""


def _run_baseline(plugin, options: dict, data: Path, subset: str | None, output: Path, force: bool) -> None:
    from graspme_bench.baselines import registry
    from graspme_bench.io import dumps, write_bytes_atomic

    sdir = open_subset(data, subset)
    _writable(output, tuple(v for v in options.values() if isinstance(v, Path)), force)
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
