"""Where the shipped data folders (object_defs/, splits/) are, in a checkout and in a wheel."""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """The folder `name` ("object_defs" or "splits").

    A wheel carries it as ``graspme_bench/_data/<name>``; a source checkout (and an editable
    install) has it at the repository root, beside the package.
    """
    for candidate in (_PACKAGE / "_data" / name, _PACKAGE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"graspme-bench data folder {name!r} not found beside {_PACKAGE}")
