"""`graspme-bench docs [TOPIC]`: the documentation the help texts and errors name (docs/*.md),
printed from a checkout or from a wheel, which carries it inside the package."""

from __future__ import annotations

import click

from graspme_bench.cli.core import cli
from graspme_bench.errors import GraspmeError


def _topics() -> dict[str, object]:
    from graspme_bench.resources import data_dir

    return {p.stem.lower(): p for p in sorted(data_dir("docs").glob("*.md"))}


@cli.command("docs")
@click.argument("topic", required=False)
def docs_cmd(topic) -> None:
    """Print the documentation of TOPIC (metrics, grasping, training, format, plugins, ...: the
    docs/TOPIC.md a help text or an error names); without TOPIC, list the topics."""
    topics = _topics()
    if topic is None:
        for name, path in topics.items():
            first = next((ln.lstrip("# ").strip() for ln in path.read_text().splitlines() if ln.strip()), "")
            click.echo(f"{name:<12} {first}")
        return
    key = topic.lower().removeprefix("docs/").removesuffix(".md")
    if key not in topics:
        raise GraspmeError(f"no documentation topic {topic!r}; topics: {', '.join(topics)}")
    click.echo(topics[key].read_text(), nl=False)
