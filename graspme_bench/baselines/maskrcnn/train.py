"""Training the Mask R-CNN baseline: seeded, checkpointed, resumable.

Every iteration's batch and augmentations come from Generator(PCG64(SeedSequence([seed, it]))),
and the checkpoint holds the model, optimiser, scheduler and torch's RNG state, so a run killed
and resumed from its last checkpoint ends with the same weights as an uninterrupted one (CPU).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from graspme_bench.baselines.maskrcnn.config import MaskRCNNConfig
from graspme_bench.baselines.maskrcnn.model import build_model
from graspme_bench.dataset.layout import annotations_sha256, is_subset, open_subset
from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_bytes_atomic
from graspme_bench.torch_data import GraspmeDataset

_log = logging.getLogger(__name__)


def _rng(seed: int, it: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, it])))


def augment(images, targets, names, rng):
    """Apply each named augmentation to every image of the batch (its own strength per image),
    with torchvision.transforms.v2, so that a flip moves boxes, masks and keypoints with the
    image (grasp keypoints have no left and right to swap). The strengths come from `rng` (the
    iteration's generator): the batch is the same on every run."""
    from torchvision import tv_tensors
    from torchvision.transforms import v2

    from graspme_bench.torch_data import apply_transforms

    def on_image(fn):  # a step that changes the image only (boxes, masks, keypoints pass through)
        return v2.Lambda(lambda x: tv_tensors.wrap(fn(x).clamp(0, 1), like=x), tv_tensors.Image)

    out_i, out_t = [], []
    for img, t in zip(images, targets, strict=True):
        steps = []
        for name in names:
            f = float(rng.uniform(0.6, 1.4))
            if name == "flip":
                steps.append(v2.RandomHorizontalFlip(p=1.0))
            elif name == "brightness":
                steps.append(on_image(lambda x, f=f: v2.functional.adjust_brightness(x, f)))
            elif name == "contrast":
                steps.append(on_image(lambda x, f=f: v2.functional.adjust_contrast(x, f)))
            elif name == "saturation":
                steps.append(on_image(lambda x, f=f: v2.functional.adjust_saturation(x, f)))
            elif name == "lighting":  # a random colour cast: a gain per channel
                gain = torch.tensor(rng.uniform(0.85, 1.15, 3), dtype=img.dtype)[:, None, None]
                steps.append(on_image(lambda x, g=gain: x.as_subclass(torch.Tensor) * g))
        img, t = apply_transforms(v2.Compose(steps), img, dict(t)) if steps else (img, dict(t))
        out_i.append(img)
        out_t.append(t)
    return out_i, out_t


def _train_dir(data: Path) -> Path:
    """A subset folder, or a dataset folder's train subset."""
    return open_subset(data, None if is_subset(Path(data)) else "train")


def train(cfg: MaskRCNNConfig, data: Path, out: Path, *, device: str = "cpu",
          log: Callable[[str], None] = _log.info, stop_after: int | None = None,
          history: list[float] | None = None) -> Path:
    """Train `cfg` on the train subset of dataset folder `data` into run folder `out`.
    Returns the path of model_final.pt (or of the last checkpoint when stopped early)."""
    sdir = _train_dir(data)
    ds = GraspmeDataset(sdir, class_agnostic=cfg.class_agnostic)
    data_digest = annotations_sha256(sdir)
    torch.manual_seed(cfg.seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    model = build_model(cfg, num_classes=ds.num_classes, num_keypoints=ds.num_keypoints).to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cfg.lr_factor)
    out = Path(out)
    start = 0
    last = out / "last.pt"
    if last.exists():
        ck = torch.load(last, map_location=device, weights_only=True)
        if ck["config"] != cfg.to_dict() or ck["data_sha256"] != data_digest:
            raise GraspmeError(f"{out} holds a run of another config or data; choose another run folder")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["torch_rng"])
        start = ck["iteration"]
        log(f"resuming {cfg.name} at iteration {start}")
    model.train()
    t0, done = time.monotonic(), 0
    for it in range(start, cfg.iterations):
        rng = _rng(cfg.seed, it)
        idx = rng.choice(len(ds), size=cfg.batch_size, replace=len(ds) < cfg.batch_size)
        names = rng.choice(list(cfg.augmentations), size=cfg.augmentations_per_batch, replace=False)
        items = [ds[int(i)] for i in idx]
        images, targets = augment([x[0] for x in items], [x[1] for x in items], list(names), rng)
        targets = [{k: (v.to(device) if torch.is_tensor(v) else v) for k, v in t.items()} for t in targets]
        losses = model([i.to(device) for i in images], targets)
        loss = sum(losses.values())
        if not torch.isfinite(loss):
            raise GraspmeError(f"the loss diverged at iteration {it + 1} ({loss.item()}); "
                               f"lower the learning rate or lengthen the warm-up")
        opt.zero_grad()
        loss.backward()
        if cfg.clip_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(params, cfg.clip_grad_norm)
        opt.step()
        sched.step()
        done += 1
        if history is not None:
            history.append(float(loss.item()))
        if (it + 1) % max(1, cfg.iterations // 20) == 0 or it + 1 == cfg.iterations:
            rate = done / max(time.monotonic() - t0, 1e-9)
            parts = " ".join(f"{k.removeprefix('loss_')} {v.item():.3f}" for k, v in losses.items())
            log(f"{cfg.name}: iteration {it + 1}/{cfg.iterations}  loss {loss.item():.4f} ({parts})  "
                f"{rate:.2f} it/s  lr {sched.get_last_lr()[0]:.2e}")
        if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations or it + 1 == stop_after:
            _save(last, {"model": model.state_dict(), "optimizer": opt.state_dict(),
                         "scheduler": sched.state_dict(), "torch_rng": torch.get_rng_state(),
                         "iteration": it + 1, "config": cfg.to_dict(), "data_sha256": data_digest})
        if stop_after is not None and it + 1 >= stop_after:
            return last
    final = out / "model_final.pt"
    _save(final, {"model": model.state_dict(), "config": cfg.to_dict(), "data_sha256": data_digest,
                  "num_classes": ds.num_classes, "num_keypoints": ds.num_keypoints,
                  "categories": ds.categories, "iterations": cfg.iterations})
    write_bytes_atomic(out / "model_final.json", json.dumps(
        {"config": cfg.to_dict(), "data_sha256": data_digest,
         "model_sha256": hashlib.sha256(final.read_bytes()).hexdigest()}, indent=1).encode())
    return final


def _save(path: Path, obj: dict) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes_atomic(path, buf.getvalue())
