"""Training the Mask R-CNN baseline: seeded, checkpointed, resumable.

Every iteration's batch and augmentations come from Generator(PCG64(SeedSequence([seed, it]))),
and the checkpoint holds the model, optimiser, scheduler and torch's RNG state, so a run killed
and resumed from its last checkpoint ends with the same weights as an uninterrupted one (CPU).
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import logging
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from graspme_bench.baselines.maskrcnn.config import MaskRCNNConfig, config_from_dict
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
    image; the reversible types' keypoints are then put back in the labels' order, which is read
    off the image (after a flip the left end is the right one: keypoint_order.labelled). The
    strengths come from `rng` (the iteration's generator): the batch is the same on every run."""
    from torchvision import tv_tensors
    from torchvision.transforms import v2

    from graspme_bench.keypoint_order import reorder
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
        if "flip" in names and "reversible" in t:
            kp = reorder(t["keypoints"].numpy(), t["reversible"].tolist(), "as-labelled")
            t["keypoints"] = torch.from_numpy(kp.astype(np.float32))
        out_i.append(img)
        out_t.append(t)
    return out_i, out_t


class _HoldSignals:
    """Ctrl-C, SIGTERM and SIGHUP wait until the iteration in flight is done: the loop then saves
    a checkpoint and the signal goes on to its usual handler (the CLI's one-line stop). Stopping
    in the middle of an optimiser step would leave weights no checkpoint can hold."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __enter__(self):
        self.pending: int | None = None
        self.old = {}
        if threading.current_thread() is threading.main_thread():
            self.old = {s: signal.signal(s, self._hold) for s in self.SIGNALS}
        return self

    def _hold(self, signum, frame):
        if self.pending is not None:  # a second signal: stop now, as without us
            self._restore()
            signal.raise_signal(signum)
        self.pending = signum

    def _restore(self):
        for s, h in self.old.items():
            signal.signal(s, h)
        self.old = {}

    def deliver(self):
        """Hand the held signal to its own handler (after the checkpoint is written)."""
        signum, self.pending = self.pending, None
        self._restore()
        if signum is not None:
            signal.raise_signal(signum)

    def __exit__(self, *exc):
        self._restore()


def _train_dir(data: Path) -> Path:
    """A subset folder, or a dataset folder's train subset."""
    return open_subset(data, None if is_subset(Path(data)) else "train")


class _Batches(torch.utils.data.Dataset):
    """Iteration it's images and targets, decoded (by DataLoader workers when asked): the
    indices come from the iteration's own generator, as in the loop, so workers change no byte."""

    def __init__(self, ds, cfg: MaskRCNNConfig, start: int):
        self.ds, self.cfg, self.start = ds, cfg, start

    def __len__(self):
        return self.cfg.iterations - self.start

    def __getitem__(self, k: int):
        return [self.ds[int(i)] for i in _draw(self.cfg, self.start + k, len(self.ds))[1]]


def _as_is(batch):
    return batch


def _draw(cfg: MaskRCNNConfig, it: int, n: int):
    """The iteration's generator after drawing its batch: (generator, scene indices)."""
    rng = _rng(cfg.seed, it)
    return rng, rng.choice(n, size=cfg.batch_size, replace=n < cfg.batch_size)


# The last layers, which read out COCO's classes, masks and 17 keypoints: never taken from another
# task's weights, even where the shapes happen to fit (keypointrcnn's person/background classifier).
_PREDICTORS = ("roi_heads.box_predictor.", "roi_heads.mask_predictor.", "roi_heads.keypoint_predictor.")


def load_init(model: torch.nn.Module, path: Path) -> tuple[list[str], list[str]]:
    """Start `model` from the tensors of a local file whose names and shapes fit: torchvision's
    COCO state dicts (keypointrcnn_resnet50_fpn, maskrcnn_resnet50_fpn: a plain state dict) or
    one of our runs (model_final.pt / last.pt). torchvision's keypoint head has a conv + ReLU per
    layer (keypoint_head.0, .2, ...), ours a conv + GroupNorm + ReLU (.0, .3, ...): its i-th conv
    weight goes to our i-th. The rest (the class, box, mask and K-keypoint predictors of a
    foreign file; a shape that differs) stays freshly initialised. Returns (loaded names, fresh names)."""
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise GraspmeError(f"--init {path}: no such file") from None
    except Exception as e:  # noqa: BLE001 - not a torch file: one line, not torch's traceback
        raise GraspmeError(f"--init {path}: not a torch state dict ({type(e).__name__})") from None
    theirs = obj.get("model", obj) if isinstance(obj, dict) else None
    if not isinstance(theirs, dict) or not theirs or not all(torch.is_tensor(v) for v in theirs.values()):
        raise GraspmeError(f"--init {path}: not a state dict of tensors (nor a checkpoint holding one)")
    ours = model.state_dict()
    renamed = {_our_name(k, theirs): t for k, t in theirs.items()}
    ours_run = isinstance(obj, dict) and "config" in obj  # a run of ours: its predictors mean ours
    loaded = [k for k, t in renamed.items() if k in ours and ours[k].shape == t.shape
              and (ours_run or not k.startswith(_PREDICTORS))]
    state = dict(ours)
    state.update({k: renamed[k] for k in loaded})
    model.load_state_dict(state)
    return loaded, [k for k in ours if k not in set(loaded)]


def _our_name(name: str, theirs: dict) -> str:
    """Our name for a tensor of torchvision's own Mask / Keypoint R-CNN layouts."""
    parts = name.split(".")
    kp_head = "roi_heads.keypoint_head."
    if name.startswith(kp_head) and theirs.get(kp_head + "2.weight", torch.zeros(0)).dim() == 4:
        return f"{kp_head}{3 * (int(parts[2]) // 2)}.{parts[3]}"  # conv i at 2i -> ours at 3i
    if name.startswith("roi_heads.mask_head.mask_fcn"):  # torchvision's names before 0.13
        return f"roi_heads.mask_head.{int(parts[2].removeprefix('mask_fcn')) - 1}.0.{parts[3]}"
    return name


def _same_config(saved, cfg: MaskRCNNConfig) -> bool:
    """Whether a checkpoint's config is `cfg`; a field it predates counts at its default (the
    run was trained so), so that a run started before a field existed still resumes."""
    if not isinstance(saved, dict):
        return False
    try:
        return config_from_dict(saved) == cfg
    except TypeError:  # a field we no longer know
        return False


_OTHER_RUN = "{} holds a run of another config or data; choose another run folder"


def _finished(final: Path, last: Path, cfg: MaskRCNNConfig, data_digest: str) -> bool:
    """Whether the run folder holds this very run, finished (a rerun of the command)."""
    if not final.exists() or last.exists():
        return False
    meta = torch.load(final, map_location="cpu", weights_only=True)
    if _same_config(meta.get("config"), cfg) and meta.get("data_sha256") == data_digest:
        return True
    raise GraspmeError(_OTHER_RUN.format(final.parent))


def _start(model, opt, sched, last: Path, init: Path | None, cfg: MaskRCNNConfig, data_digest: str,
           device: str, log) -> tuple[int, str | None]:
    """Resume from last.pt, or start from --init's tensors, or from scratch: (first iteration,
    the init file's digest)."""
    if last.exists():
        ck = torch.load(last, map_location=device, weights_only=True)
        if not _same_config(ck["config"], cfg) or ck["data_sha256"] != data_digest:
            raise GraspmeError(_OTHER_RUN.format(last.parent))
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["torch_rng"])
        log(f"resuming {cfg.name} at iteration {ck['iteration']}")
        return ck["iteration"], ck.get("init_sha256")
    if init is None:
        return 0, None
    loaded, fresh = load_init(model, Path(init))
    shown = ", ".join(sorted({".".join(k.split(".")[:3]) for k in fresh}))
    log(f"{cfg.name}: loaded {len(loaded)} of {len(loaded) + len(fresh)} tensors from {init}; "
        f"fresh: {len(fresh)} ({shown or 'none'})")
    return 0, hashlib.sha256(Path(init).read_bytes()).hexdigest()


def make_optimizer(cfg: MaskRCNNConfig, params: list) -> torch.optim.Optimizer:
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)


def _to(targets, device):
    return [{k: (v.to(device) if torch.is_tensor(v) else v) for k, v in t.items()} for t in targets]


def _flushing_denormals(fn):
    """Run `fn` with denormal floats flushed to zero on the CPU (restored after). As a model
    converges its tiny gradients and Adam's squared averages become denormal numbers, which x86
    CPUs compute tens of times slower: the fitting check slowed from 0.92 to about 0.6 iterations
    a second over its 1,400; a step of the fitted model took 1.43-1.63 s with denormals and
    0.94-1.12 s without (docs/TRAINING.md). The flag is per thread: set before torch starts its
    thread pool, the pool's threads inherit it."""

    @functools.wraps(fn)
    def run(*args, **kwargs):
        flushing = torch.set_flush_denormal(True)
        try:
            return fn(*args, **kwargs)
        finally:
            if flushing:
                torch.set_flush_denormal(False)

    return run


@_flushing_denormals
def train(cfg: MaskRCNNConfig, data: Path, out: Path, *, device: str = "cpu",
          log: Callable[[str], None] = _log.info, stop_after: int | None = None,
          history: list[float] | None = None, init: Path | None = None, amp: bool = False,
          keep_every: int = 0, loader_workers: int = 0) -> Path:
    """Train `cfg` on the train subset of dataset folder `data` into run folder `out`.
    Returns the path of model_final.pt (or of the last checkpoint when stopped early).

    init: start from the fitting tensors of a local file (`load_init`); amp: bfloat16 autocast
    (CUDA); keep_every: also keep the weights every N iterations (RUN/model_N.pt, a learning
    curve); loader_workers: DataLoader processes decoding the batches ahead (no byte changes).
    Ctrl-C, SIGTERM and SIGHUP save a checkpoint at the end of the iteration in flight."""
    sdir = _train_dir(data)
    ds = GraspmeDataset(sdir, class_agnostic=cfg.class_agnostic)
    data_digest = annotations_sha256(sdir)
    out = Path(out)
    final = out / "model_final.pt"
    last = out / "last.pt"
    if _finished(final, last, cfg, data_digest):
        log(f"{cfg.name}: {final} is this run, trained; nothing to do")
        return final
    torch.manual_seed(cfg.seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    model = build_model(cfg, num_classes=ds.num_classes, num_keypoints=ds.num_keypoints).to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = make_optimizer(cfg, params)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cfg.lr_factor)
    start, init_digest = _start(model, opt, sched, last, init, cfg, data_digest, device, log)
    model.train()
    batches = _Batches(ds, cfg, start)
    # Its own generator: a DataLoader draws its workers' base seed from the global RNG when it
    # starts iterating, which would shift the ROI sampling of a resumed run against a whole one.
    loader = torch.utils.data.DataLoader(batches, batch_size=None, shuffle=False, num_workers=loader_workers,
                                         collate_fn=_as_is, prefetch_factor=4 if loader_workers else None,
                                         generator=torch.Generator().manual_seed(cfg.seed))
    autocast = torch.autocast("cuda", dtype=torch.bfloat16, enabled=amp and device.startswith("cuda"))

    def checkpoint(it: int) -> None:
        _save(last, {"model": model.state_dict(), "optimizer": opt.state_dict(),
                     "scheduler": sched.state_dict(), "torch_rng": torch.get_rng_state(),
                     "iteration": it, "config": cfg.to_dict(), "data_sha256": data_digest,
                     "init_sha256": init_digest})

    t0, done = time.monotonic(), 0
    it = start
    with _HoldSignals() as held:
        for it, items in enumerate(loader, start=start):
            rng, _ = _draw(cfg, it, len(ds))
            names = rng.choice(list(cfg.augmentations), size=cfg.augmentations_per_batch, replace=False)
            images, targets = augment([x[0] for x in items], [x[1] for x in items], list(names), rng)
            targets = _to(targets, device)
            with autocast:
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
            n = it + 1
            if n % max(1, cfg.iterations // 20) == 0 or n == cfg.iterations:
                rate = done / max(time.monotonic() - t0, 1e-9)
                parts = " ".join(f"{k.removeprefix('loss_')} {v.item():.3f}" for k, v in losses.items())
                log(f"{cfg.name}: iteration {n}/{cfg.iterations}  loss {loss.item():.4f} ({parts})  "
                    f"{rate:.2f} it/s  lr {sched.get_last_lr()[0]:.2e}")
            if keep_every and n % keep_every == 0 and n < cfg.iterations:
                _save(out / f"model_{n}.pt", _final_dict(model, cfg, data_digest, ds, n, init_digest))
            if held.pending is not None and n < cfg.iterations:
                checkpoint(n)
                log(f"{cfg.name}: stopped after iteration {n}; checkpoint saved in {last}")
                held.deliver()
            if n % cfg.checkpoint_every == 0 or n == stop_after:
                checkpoint(n)
            if stop_after is not None and n >= stop_after:
                return last
    _save(final, _final_dict(model, cfg, data_digest, ds, cfg.iterations, init_digest))
    write_bytes_atomic(out / "model_final.json", json.dumps(
        {"config": cfg.to_dict(), "data_sha256": data_digest, "init_sha256": init_digest, "amp": amp,
         "model_sha256": hashlib.sha256(final.read_bytes()).hexdigest()}, indent=1).encode())
    last.unlink(missing_ok=True)  # the run is done: its optimiser state (twice the weights) goes
    return final


def _final_dict(model, cfg, data_digest, ds, iterations, init_digest) -> dict:
    return {"model": model.state_dict(), "config": cfg.to_dict(), "data_sha256": data_digest,
            "num_classes": ds.num_classes, "num_keypoints": ds.num_keypoints,
            "categories": ds.categories, "iterations": iterations, "init_sha256": init_digest}


def _save(path: Path, obj: dict) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes_atomic(path, buf.getvalue())
