"""The command line's core: the group every command joins, its one error boundary, the
entry point, and the checks every writing command shares."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import click

from graspme_bench import __version__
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

    Generate the official splits, look at the object types, and score predictions. The
    documentation the help texts name (docs/METRICS.md and the others) is `graspme-bench docs`.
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


# One rule for every command's output files (-o, --json): an existing file is replaced only with
# --force; without it the command stops before any work (docs/FORMAT.md, "Output files").
FORCE_HELP = ("Replace the output file if it exists (without --force an existing file is never replaced: "
              "the command stops before any work).")


def force_option(f):
    return click.option("--force", is_flag=True, help=FORCE_HELP)(f)


def _writable(path: Path, inputs: tuple = (), force: bool = False) -> None:
    """Refuse, before any work, an output file that could not be written at the end, that exists
    (unless `force`), or that would overwrite an input or a dataset's file (`inputs`: the
    command's input files, never replaced even with --force)."""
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
    if path.exists() and not force:
        raise GraspmeError(f"{path} exists and is not replaced: name another file, or give --force "
                           f"to replace it")


def _cores(workers: int | None) -> int:
    """The one default of every --workers: every core of this machine."""
    return workers if workers is not None else (os.cpu_count() or 1)


IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP"}
