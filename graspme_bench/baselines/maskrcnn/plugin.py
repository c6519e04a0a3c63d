"""The `maskrcnn` baseline plugin (torch is imported only when it runs)."""

from __future__ import annotations

from pathlib import Path

from graspme_bench.errors import GraspmeError

INSTALL = "the maskrcnn baseline needs torch and torchvision: pip install 'graspme-bench[baseline]'"


def require_torch() -> None:
    try:
        import torch  # noqa: F401
        import torchvision  # noqa: F401
    except ImportError:
        raise GraspmeError(INSTALL) from None


class MaskRCNNBaseline:
    name = "maskrcnn"
    description = "Mask R-CNN with a keypoint head (the paper's GraspME); needs --checkpoint"

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        require_torch()
        if not options.get("checkpoint"):
            raise GraspmeError("baseline run maskrcnn needs --checkpoint RUN/model_final.pt")
        from graspme_bench.baselines.maskrcnn.predict import predict

        return predict(Path(options["checkpoint"]), Path(subset_dir), options.get("device") or "cpu",
                       int(options.get("batch_size") or 2),
                       max_detections=int(options.get("max_detections") or 100),
                       score_min=float(options.get("score_min") if options.get("score_min") is not None
                                       else 0.05),
                       proposals=int(options.get("proposals") or 1000), progress=True)


plugin = MaskRCNNBaseline()
