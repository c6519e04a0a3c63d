"""The `graspme-bench` command line: a thin layer over the library's functions, one module per
command group (cli/<group>_cmd.py), joined to the group of cli/core.py."""

from __future__ import annotations

from graspme_bench.cli import (  # noqa: F401 - each registers its commands with `cli`
    baseline_cmd,
    clutter_cmd,
    docs_cmd,
    export_cmd,
    generate_cmd,
    grasp_cmd,
    leaderboard_cmd,
    objects_cmd,
    score_cmd,
)
from graspme_bench.cli.baseline_cmd import PluginCommands
from graspme_bench.cli.core import _RESUMES, Boundary, Terminated, cli, main

__all__ = ["Boundary", "PluginCommands", "Terminated", "_RESUMES", "cli", "main"]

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
    ("grasp-eval", "graspme-bench grasp-eval preds.json --data data/part/test --official --json grasps.json"),
    ("grasp-eval", "graspme-bench grasp-eval rects.json --data data/part/test --official  # a planner's"),
    ("clutter", "graspme-bench clutter oracle --data data/complex --subset test --scenes 50 --json c.json"),
    ("clutter", "graspme-bench clutter maskrcnn --checkpoint runs/R50-P-M-40/model_final.pt "
                "--data data/part/test --scenes 50"),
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
    ("docs", "graspme-bench docs"),
    ("docs", "graspme-bench docs metrics"),
    ("lock", "graspme-bench lock --split part"),
    ("verify", "graspme-bench verify data/part"),
    ("verify", "graspme-bench verify data/part/test --sample 0"),
    ("leaderboard add", "graspme-bench leaderboard add report.json --predictions preds.json "
                        "--method \"My model\" --url https://example.org/paper"),
    ("leaderboard add", "graspme-bench leaderboard add report.json --predictions preds.json "
                        "--method \"My model\" --grasps grasps.json --floor floor-report.json"),
    ("leaderboard add-planner", "graspme-bench baseline run depth-planner --data data/part --subset test "
                                "--scenes 100 -o rects.json"),
    ("leaderboard add-planner", "graspme-bench grasp-eval rects.json --data data/part/test --official "
                                "--json grasps.json"),
    ("leaderboard add-planner", "graspme-bench leaderboard add-planner grasps.json --method \"My planner\""),
    ("leaderboard render", "graspme-bench leaderboard render"),
    ("leaderboard site", "graspme-bench leaderboard site site/"),
    ("leaderboard site", "graspme-bench leaderboard site site/ --data data --predictions my-predictions/"),
    ("leaderboard check", "graspme-bench leaderboard check"),
    ("leaderboard check", "graspme-bench leaderboard check --rescore data"),
    ("leaderboard rescore", "graspme-bench leaderboard rescore data"),
    ("leaderboard rescore", "graspme-bench leaderboard rescore data --workers 2 "
                            "&& graspme-bench leaderboard render"),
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
