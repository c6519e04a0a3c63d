"""The Mask R-CNN baseline: training, resuming, determinism and predictions on a tiny split
(skipped without torch)."""

import hashlib
import json

import numpy as np
import pytest

from graspme_bench.baselines.maskrcnn.config import get_config

torch = pytest.importorskip("torch", reason="torch is not installed (pip install 'graspme-bench[baseline]')")
pytest.importorskip("torchvision")


def _tiny(iterations, **kw):
    # 32 ROI samples per image (not 128): the mask and keypoint heads, most of a CPU iteration,
    # run on a quarter of them; a keypoint head of 2 x 64 convs (not 8 x 512).
    over = {"iterations": iterations, "image_size": 128, "batch_size": 2, "checkpoint_every": 2,
            "box_batch_size_per_image": 32, "keypoint_head": (64, 64), **kw}
    return get_config("R50-P-M-40").with_overrides(**over)


def _weights(path):
    return torch.load(path, weights_only=True)["model"]


def _equal(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def two_iterations(tmp_path_factory, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    run = tmp_path_factory.mktemp("maskrcnn") / "run"
    return train(_tiny(2), part_root / "test", run, log=lambda m: None)


def test_two_iterations_write_the_final_model(two_iterations):
    final = two_iterations
    assert final.name == "model_final.pt" and final.is_file()
    meta = json.loads((final.parent / "model_final.json").read_text())
    assert meta["config"]["iterations"] == 2 and len(meta["data_sha256"]) == 64
    ck = torch.load(final, weights_only=True)
    assert ck["num_keypoints"] == 10 and ck["num_classes"] == 2
    assert not (final.parent / "last.pt").exists()  # the finished run keeps no optimiser state


def test_the_same_command_on_a_finished_run_trains_nothing(two_iterations, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    before = two_iterations.read_bytes()
    logs = []
    assert train(_tiny(2), part_root / "test", two_iterations.parent, log=logs.append) == two_iterations
    assert two_iterations.read_bytes() == before and any("nothing to do" in m for m in logs)
    with pytest.raises(Exception, match="another config"):
        train(_tiny(3), part_root / "test", two_iterations.parent, log=lambda m: None)


def _train_argv(part_root, run, iterations):
    return ["baseline", "train", "maskrcnn", "--config", "R50-P-M-40", "--data", str(part_root / "test"),
            "--iterations", str(iterations), "--image-size", "128", "--batch-size", "2",
            "--roi-samples", "32", "--keypoint-head", "2x64", "--checkpoint-every", "1000",
            "--out", str(run)]


def test_sigterm_saves_a_checkpoint_and_the_same_command_resumes(tmp_path, part_root):
    """A scheduler's SIGTERM mid-run: the iteration in flight ends, last.pt holds it, exit 143
    with the one line; the same command resumes and ends with the weights of a run never stopped
    (the checkpoint is taken between iterations, not in the middle of one)."""
    import signal
    import subprocess
    import sys

    n = 8
    run = tmp_path / "stopped"
    cmd = [sys.executable, "-m", "graspme_bench", *_train_argv(part_root, run, n)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    lines = []
    for line in proc.stderr:  # one line per iteration (n < 20)
        lines.append(line)
        if "iteration 2/" in line:
            proc.send_signal(signal.SIGTERM)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=300) == 128 + signal.SIGTERM, rest
    assert "Traceback" not in rest and "run the same command again to resume" in rest, rest
    ck = torch.load(run / "last.pt", weights_only=True)
    assert 2 <= ck["iteration"] < n and not (run / "model_final.pt").exists()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and f"resuming R50-P-M-40 at iteration {ck['iteration']}" in r.stderr, r.stderr
    # the same command never stopped, in a process like the stopped one's (same environment,
    # same threads: a CPU's float sums depend on how many threads share them)
    whole = tmp_path / "whole"
    r = subprocess.run([*cmd[:-1], str(whole)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert _equal(_weights(whole / "model_final.pt"), _weights(run / "model_final.pt"))


def test_init_loads_the_tensors_that_fit_and_names_the_fresh_ones(tmp_path):
    """A state dict laid out as torchvision's COCO keypoint R-CNN (made here: no download; COCO's
    17 keypoints and 91 classes, the mask head's pre-0.13 names): the backbone, RPN, box head and
    keypoint head convs load (its i-th keypoint conv into our i-th), the predictors for our K
    keypoints and classes stay fresh."""
    from torchvision.models.detection import keypointrcnn_resnet50_fpn

    from graspme_bench.baselines.maskrcnn.model import build_model
    from graspme_bench.baselines.maskrcnn.train import load_init

    torch.manual_seed(1)
    coco = keypointrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_keypoints=17).state_dict()
    coco["roi_heads.mask_head.mask_fcn2.weight"] = torch.randn(256, 256, 3, 3)
    coco["rpn.head.cls_logits.weight"] = torch.randn(5, 256, 1, 1)  # 5 anchors a place, ours 3
    f = tmp_path / "keypointrcnn_coco.pth"
    torch.save(coco, f)
    cfg = get_config("R50-P-M-40")  # the paper's 8 x 512 keypoint head: torchvision's
    model = build_model(cfg, num_classes=2, num_keypoints=10)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    loaded, fresh = load_init(model, f)
    ours = model.state_dict()
    assert set(loaded) | set(fresh) == set(ours) and not set(loaded) & set(fresh)
    for k in ("backbone.body.layer3.2.conv2.weight", "backbone.body.bn1.running_var",
              "backbone.fpn.layer_blocks.0.0.weight", "rpn.head.conv.0.0.weight",
              "roi_heads.box_head.fc6.weight", "roi_heads.keypoint_head.0.weight"):
        assert k in loaded and torch.equal(ours[k], coco[k]), k
    for i in range(8):  # torchvision: conv i at 2i (ReLU between); ours at 3i (GroupNorm, ReLU)
        assert torch.equal(ours[f"roi_heads.keypoint_head.{3 * i}.weight"],
                           coco[f"roi_heads.keypoint_head.{2 * i}.weight"])
    assert torch.equal(ours["roi_heads.mask_head.1.0.weight"], coco["roi_heads.mask_head.mask_fcn2.weight"])
    for k in ("roi_heads.keypoint_predictor.kps_score_lowres.weight", "rpn.head.cls_logits.weight",
              "roi_heads.box_predictor.cls_score.weight", "roi_heads.mask_predictor.mask_fcn_logits.weight"):
        assert k in fresh and torch.equal(ours[k], before[k]), k


def test_init_from_a_run_on_the_command_line(tmp_path, part_root, two_iterations):
    """--init with one of our own runs loads every tensor and says so; a file that is not a
    state dict gets one line."""
    import subprocess
    import sys

    argv = [sys.executable, "-m", "graspme_bench", *_train_argv(part_root, tmp_path / "ft", 1),
            "--init", str(two_iterations)]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    n = len(torch.load(two_iterations, weights_only=True)["model"])
    assert r.returncode == 0 and f"loaded {n} of {n} tensors" in r.stderr, r.stderr
    assert "fresh: 0 (none)" in r.stderr
    junk = tmp_path / "junk.pt"
    junk.write_text("[]")
    argv[argv.index("--out") + 1] = str(tmp_path / "ft2")
    argv[-1] = str(junk)
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "--init" in lines[0], r.stderr


@pytest.mark.parametrize("optimizer", ["sgd", "adamw"])
def test_resume_gives_the_weights_of_an_uninterrupted_run(tmp_path, part_root, optimizer):
    from graspme_bench.baselines.maskrcnn.train import train

    # 64 px: resuming is about the state saved, not the image size (a quarter of 128 px's work)
    cfg = _tiny(4, optimizer=optimizer, image_size=64, **({"lr": 3e-4} if optimizer == "adamw" else {}))
    whole = train(cfg, part_root / "test", tmp_path / "a", log=lambda m: None)
    train(cfg, part_root / "test", tmp_path / "b", log=lambda m: None, stop_after=2)  # killed at 2
    assert not (tmp_path / "b" / "model_final.pt").exists()
    # a checkpoint written before the config had anchor_sizes resumes (the field at its default)
    last = tmp_path / "b" / "last.pt"
    ck = torch.load(last, weights_only=True)
    del ck["config"]["anchor_sizes"]
    torch.save(ck, last)
    logs = []
    resumed = train(cfg, part_root / "test", tmp_path / "b", log=logs.append)
    assert any("resuming" in m for m in logs)
    assert _equal(_weights(whole), _weights(resumed))
    again = train(cfg, part_root / "test", tmp_path / "c", log=lambda m: None)  # the same command
    assert _equal(_weights(whole), _weights(again))


def test_thirty_iterations_lower_the_loss(tmp_path, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    losses = []
    train(_tiny(30, checkpoint_every=100, lr=0.01, warmup_iterations=5, image_size=96), part_root / "test",
          tmp_path / "run", log=lambda m: None, history=losses)
    assert len(losses) == 30
    # each loss is of another random batch and augmentation: compare means of five
    assert sum(losses[-5:]) / 5 < 0.85 * sum(losses[:5]) / 5


def test_each_iteration_draws_its_own_batch_and_augmentations(tmp_path, part_root, monkeypatch):
    """The training loop's batches and augmentations, recorded as they reach the model: each
    iteration's are those of its own generator, Generator(PCG64(SeedSequence([seed, it]))),
    computed here (the batch's scenes, then the augmentations' names), so they differ from one
    iteration to the next; a seed that dropped the iteration would feed the same batch every time."""
    from graspme_bench.baselines.maskrcnn import train as train_module

    seen = []
    real = train_module.augment

    def recording(images, targets, names, rng):
        seen.append((sorted(int(t["image_id"]) for t in targets), list(names)))
        return real(images, targets, names, rng)

    monkeypatch.setattr(train_module, "augment", recording)
    cfg = _tiny(6, checkpoint_every=100, image_size=64)
    train_module.train(cfg, part_root / "test", tmp_path / "run", log=lambda m: None)
    ids = sorted(json.loads((part_root / "test" / "annotations.json").read_text())["images"],
                 key=lambda im: im["id"])
    n = len(ids)
    want = []
    for it in range(6):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([cfg.seed, it])))
        scenes = rng.choice(n, size=cfg.batch_size, replace=n < cfg.batch_size)
        names = rng.choice(list(cfg.augmentations), size=cfg.augmentations_per_batch, replace=False)
        want.append((sorted(ids[int(i)]["id"] for i in scenes), [str(x) for x in names]))
    assert [(b, [str(x) for x in a]) for b, a in seen] == want
    assert len({tuple(b) for b, _ in seen}) > 1 and len({tuple(a) for _, a in seen}) > 1


def test_predict_keeps_only_detections_at_or_above_its_score_threshold(part_root, two_iterations):
    """`score_min`: the detections of a threshold t are exactly those of no threshold that score
    at least t (torchvision drops the others before its NMS, which cannot bring back a box that a
    lower one suppressed), t half-way between two scores of the unthresholded run near its median
    (scores are written to 5 decimals: no record lies within 5e-6 of t)."""
    from graspme_bench.baselines.maskrcnn.predict import predict

    kw = {"max_detections": 100, "proposals": 100, "limit": 2, "batch_size": 1}
    every = predict(two_iterations, part_root / "test", score_min=0.0, **kw)
    assert len(every) > 4
    scores = sorted({r["score"] for r in every})
    t = (scores[len(scores) // 2 - 1] + scores[len(scores) // 2]) / 2
    some = predict(two_iterations, part_root / "test", score_min=t, **kw)
    assert 0 < len(some) < len(every) and min(r["score"] for r in some) > t
    key = lambda r: (r["image_id"], -r["score"], r["bbox"])  # noqa: E731
    assert sorted(some, key=key) == sorted([r for r in every if r["score"] > t], key=key)


def test_predictions_pass_validation_and_score(tmp_path, part_root, two_iterations):
    from click.testing import CliRunner

    from graspme_bench.cli import cli

    preds = tmp_path / "preds.json"
    r = CliRunner().invoke(cli, ["baseline", "run", "maskrcnn", "--data", str(part_root), "--subset",
                                 "test", "--checkpoint", str(two_iterations), "-o", str(preds),
                                 "--max-detections", "20"])
    assert r.exit_code == 0, r.output
    records = json.loads(preds.read_text())
    per_image = {}
    for p in records:
        per_image[p["image_id"]] = per_image.get(p["image_id"], 0) + 1
        assert len(p["keypoints"]) == 30 and set(p["segmentation"]) == {"size", "counts"}
    assert max(per_image.values(), default=0) <= 20
    r = CliRunner().invoke(cli, ["score", str(preds), "--data", str(part_root / "test"), "--class-agnostic"])
    assert r.exit_code == 0, r.output


def test_a_file_that_is_not_a_checkpoint_gets_one_line(tmp_path, part_root):
    """Random bytes, a JSON file, and a torch file holding something else: one line, exit 2."""
    import subprocess
    import sys

    import torch

    junk = tmp_path / "junk.pt"
    junk.write_bytes(bytes(range(256)) * 8)
    as_json = tmp_path / "preds.pt"
    as_json.write_text("[]")
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    for f in (junk, as_json, other):
        argv = ["baseline", "run", "maskrcnn", "--checkpoint", str(f), "--data", str(part_root),
                "--subset", "test", "-o", str(tmp_path / "p.json")]
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *argv], capture_output=True, text=True,
                           timeout=300)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and "Traceback" not in r.stderr, (f, r.stderr)
        assert len(lines) == 1 and str(f) in lines[0], (f, r.stderr)
    assert not (tmp_path / "p.json").exists()


def test_norm_stats_auto_takes_image_statistics_for_small_batches_only():
    from graspme_bench.baselines.maskrcnn.predict import norm_stats_for

    assert norm_stats_for(get_config("R50-P-M-40")) == "running"  # Table I: 10 images a batch
    assert norm_stats_for(get_config("R50-P-M-cpu")) == "image"  # 2 images a batch
    assert norm_stats_for(get_config("R50-P-M-cpu").with_overrides(backbone_norm="group")) == "running"
    assert norm_stats_for(get_config("R50-P-M-40"), "image") == "image"


def test_image_statistics_are_each_images_own():
    """A BatchNorm switched to image statistics normalises an image by its own per-channel mean
    and variance (computed here independently), whatever its running buffers hold."""
    from graspme_bench.baselines.maskrcnn.predict import use_image_statistics

    bn = torch.nn.BatchNorm2d(4)
    with torch.no_grad():
        bn.running_mean.fill_(5.0)
        bn.running_var.fill_(9.0)
        bn.weight.copy_(torch.tensor([1.0, 2.0, 0.5, -1.0]))
        bn.bias.copy_(torch.tensor([0.0, 1.0, -1.0, 3.0]))
    model = torch.nn.Sequential(bn).eval()
    assert use_image_statistics(model) == 1
    x = torch.randn(1, 4, 6, 7) * 3 + 2
    mean = x.mean(dim=(2, 3), keepdim=True)
    var = ((x - mean) ** 2).mean(dim=(2, 3), keepdim=True)
    want = (x - mean) / torch.sqrt(var + bn.eps) * bn.weight.view(1, -1, 1, 1) + bn.bias.view(1, -1, 1, 1)
    with torch.no_grad():
        assert torch.allclose(model(x), want, atol=1e-5)
        assert torch.equal(model(x), model(x))  # nothing is updated by a forward pass


def test_image_statistics_predictions_do_not_depend_on_the_batch(part_root, two_iterations):
    """With image statistics each image is its own forward pass: batched by 1 or by 3, the same
    predictions; and they are not those of the running statistics."""
    from graspme_bench.baselines.maskrcnn.predict import predict

    kw = {"score_min": 0.0, "max_detections": 5, "proposals": 50, "limit": 3}
    one = predict(two_iterations, part_root / "test", batch_size=1, norm_stats="image", **kw)
    three = predict(two_iterations, part_root / "test", batch_size=3, norm_stats="image", **kw)
    running = predict(two_iterations, part_root / "test", batch_size=3, norm_stats="running", **kw)
    assert len(one) == 15 and one == three
    assert running != one


def test_the_training_flip_keeps_the_labels_keypoint_order(simple_ds, part_ds):
    """The training loop's flip (augment) moves every keypoint to x -> W - x (computed here
    from the dataset's untransformed labels), then lists a reversible object as the labels' rule
    says of the flipped image (the visible end first when only one is, else the left end;
    docs/FORMAT.md); other types keep their order (a grasp line has no left and right)."""
    import numpy as np

    from graspme_bench.baselines.maskrcnn.train import augment
    from graspme_bench.torch_data import GraspmeDataset

    reversed_ends = kept = 0
    for d in (simple_ds, part_ds):
        ds = GraspmeDataset(d, class_agnostic=True)
        items = [ds[i] for i in range(len(ds))]
        images, targets = augment([x[0] for x in items], [x[1] for x in items], ["flip"],
                                  np.random.default_rng(0))
        for img, (_, before), after in zip(images, items, targets, strict=True):
            for j, rev in enumerate(before["reversible"].tolist()):
                r = before["keypoints"][j].numpy().copy()
                r[:, 0] = img.shape[-1] - r[:, 0]
                got = after["keypoints"][j].numpy()
                if not rev:
                    assert np.allclose(got, r, atol=1e-4)
                    kept += 1
                    continue
                n = int((r[:, 2] > 0).sum())
                assert np.allclose(got[n:], r[n:], atol=1e-4)  # padding stays
                assert np.allclose(got[:n], r[:n], atol=1e-4) or np.allclose(got[:n], r[:n][::-1], atol=1e-4)
                first, last = got[0], got[n - 1]
                if (first[2] == 2) != (last[2] == 2):
                    assert first[2] == 2
                else:
                    dx = first[0] - last[0]
                    assert dx < -1e-4 or (abs(dx) <= 1e-4 and first[1] <= last[1])
                reversed_ends += not np.allclose(got[:n], r[:n], atol=1e-4)
    assert reversed_ends > 0 and kept > 0


def _box_scale_model(scale):
    from graspme_bench.baselines.maskrcnn.model import build_model

    torch.manual_seed(0)
    cfg = _tiny(1, image_size=64, keypoint_box_scale=scale)
    return build_model(cfg, num_classes=2, num_keypoints=3)


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_the_keypoint_window_scales_for_the_loss_and_for_predictions(monkeypatch, scale):
    """A hidden end outside the visible box: torchvision's own target encoding
    (keypoints_to_heatmap, on the boxes its keypoint loss is handed) drops it in a window of
    the box and keeps it in one twice its size; predicted keypoints fall in the window scaled
    alike (random weights: anywhere in it), all inside the box at scale 1."""
    import torchvision.models.detection.roi_heads as rh

    model = _box_scale_model(scale)
    seen = []
    real_loss = rh.keypointrcnn_loss

    def spy(logits, proposals, gt_keypoints, idxs):
        seen.append([p.detach().clone() for p in proposals])
        return real_loss(logits, proposals, gt_keypoints, idxs)

    monkeypatch.setattr(rh, "keypointrcnn_loss", spy)
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 20:40, 20:40] = 1
    kp = torch.tensor([[[30.0, 30.0, 2.0], [46.0, 30.0, 1.0], [0.0, 0.0, 0.0]]])  # kp 2 beyond x = 40
    target = {"boxes": torch.tensor([[20.0, 20.0, 40.0, 40.0]]), "labels": torch.tensor([1]),
              "masks": mask, "keypoints": kp}
    model.train()
    model([torch.rand(3, 64, 64)], [target])
    rois = seen[0][0]
    expected = torch.tensor([[20.0, 20.0, 40.0, 40.0] if scale == 1 else [10.0, 10.0, 50.0, 50.0]])
    gt_roi = rois[(rois - expected).abs().sum(1) < 1e-4]  # the ground-truth box, which torchvision adds
    assert len(gt_roi) == 1
    _, valid = rh.keypoints_to_heatmap(kp[0][None], gt_roi, 56)
    assert valid[0].tolist() == ([1, 0, 0] if scale == 1 else [1, 1, 0])

    model.eval()
    model.roi_heads.score_thresh = 0.0
    with torch.no_grad():
        out = model([torch.rand(3, 64, 64)])[0]
    boxes, kps = out["boxes"], out["keypoints"][..., :2]
    assert len(boxes) > 5
    centre, half = (boxes[:, :2] + boxes[:, 2:]) / 2, (boxes[:, 2:] - boxes[:, :2]) / 2
    off = (kps - centre[:, None]).abs() / half[:, None]  # 1 = the box's edge
    assert (off <= scale + 1e-3).all()
    outside = (off > 1 + 1e-3).any(-1).float().mean()
    assert outside == 0 if scale == 1 else outside > 0.3


def _shapes(size=64):
    """Masks of kinds torchvision's conventions get wrong by a pixel: a rectangle, an ellipse, a
    thin diagonal bar, an L."""
    import numpy as np

    yy, xx = np.mgrid[:size, :size] + 0.5
    rect = (xx > 11) & (xx < 31) & (yy > 20) & (yy < 27)
    ellipse = ((xx - 40) / 14) ** 2 + ((yy - 30) / 6) ** 2 <= 1
    bar = (np.abs((xx - 8) - (yy - 10)) <= 1.5) & (xx > 8) & (xx < 40)
    ell = ((xx > 40) & (xx < 44) & (yy > 30) & (yy < 60)) | ((xx > 40) & (xx < 60) & (yy > 56) & (yy < 60))
    return [torch.tensor(m.astype("float32")) for m in (rect, ellipse, bar, ell)]


def _box_of(mask):
    ys, xs = torch.nonzero(mask, as_tuple=True)  # edges of the mask's pixels: [min, max + 1]
    return torch.tensor([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], dtype=torch.float32)


def _iou(a, b):
    return float((a & b).sum() / (a | b).sum())


def test_a_mask_encoded_as_the_loss_target_and_pasted_back_is_the_mask():
    """Ground truth masks in their own boxes, made 28 x 28 targets and pasted back, are the masks
    to the pixel; torchvision's pair (its targets half a pixel off, its paste a pixel wider) is
    visibly not (IoU 0.84-0.97 here): the defect these conventions fix."""
    from torchvision.models.detection.roi_heads import paste_masks_in_image, project_masks_on_boxes

    from graspme_bench.baselines.maskrcnn.model import aligned_mask_targets, paste_masks

    ours, theirs = [], []
    for mask in _shapes():
        box = _box_of(mask)
        t = aligned_mask_targets(mask[None], box, torch.zeros(1), 28)
        ours.append(_iou(paste_masks(t[:, None], box, (64, 64))[0, 0] > 0.5, mask > 0))
        t = project_masks_on_boxes(mask[None], box, torch.zeros(1), 28)
        theirs.append(_iou(paste_masks_in_image(t[:, None], box, (64, 64))[0, 0] > 0.5, mask > 0))
    assert ours == [1.0] * 4
    assert max(theirs) < 0.98 and sum(theirs) / 4 < 0.92


def test_the_model_trains_on_aligned_mask_targets_and_pastes_at_pixel_centres(monkeypatch):
    """Through the built model: its mask loss is handed the aligned targets (and torchvision's
    module is as it was after the step), and a mask of ones predicted in a box with fractional
    edges covers exactly the pixels whose centres lie inside that box."""
    import torchvision.models.detection.roi_heads as rh

    from graspme_bench.baselines.maskrcnn.model import aligned_mask_targets

    model = _box_scale_model(1.0)
    theirs = rh.project_masks_on_boxes
    used = []
    real_loss = rh.maskrcnn_loss

    def spy(*args):
        used.append(rh.project_masks_on_boxes)
        return real_loss(*args)

    monkeypatch.setattr(rh, "maskrcnn_loss", spy)
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 20:40, 20:40] = 1
    target = {"boxes": torch.tensor([[20.0, 20.0, 40.0, 40.0]]), "labels": torch.tensor([1]), "masks": mask,
              "keypoints": torch.tensor([[[30.0, 30.0, 2.0], [35.0, 30.0, 2.0], [0.0, 0.0, 0.0]]])}
    model.train()
    model([torch.rand(3, 64, 64)], [target])
    assert used == [aligned_mask_targets] and rh.project_masks_on_boxes is theirs

    box = torch.tensor([[10.4, 12.6, 30.2, 21.5]])

    def one_mask(module, args, output):
        result, losses = output
        result[0] = {"boxes": box.clone(), "labels": torch.tensor([1]), "scores": torch.tensor([0.9]),
                     "masks": torch.ones(1, 1, 28, 28), "keypoints": torch.zeros(1, 3, 3)}
        return result, losses

    model.eval()
    model.roi_heads.register_forward_hook(one_mask)
    with torch.no_grad():
        out = model([torch.rand(3, 64, 64)])[0]
    expected = torch.zeros(64, 64, dtype=torch.bool)
    expected[13:21, 10:30] = True  # centres i + 0.5 inside [10.4, 30.2] x [12.6, 21.5]
    assert torch.equal(out["masks"][0, 0] > 0.5, expected)


def test_training_flushes_denormal_floats_and_restores_them(tmp_path, part_root):
    """A denormal float (1e-39) times 1 is 0 inside the training loop (its log line) and itself
    again after it: the CPU computes denormals tens of times slower."""
    from graspme_bench.baselines.maskrcnn.train import train

    def denormal_product():
        return float((torch.tensor([1e-39]) * 1.0).item())

    assert denormal_product() > 0
    during = []
    train(_tiny(2, checkpoint_every=2), part_root / "test", tmp_path / "run",
          log=lambda m: during.append(denormal_product()))
    assert during and all(v == 0.0 for v in during)
    assert denormal_product() > 0


def test_the_per_image_hook_predicts_what_predict_does_and_clears_a_scene(part_root, two_iterations):
    """clutter's hook, shown the subset's first image, gives `predict`'s records for that image;
    the clutter loop runs the model on the images it renders."""
    from graspme_bench.baselines import registry
    from graspme_bench.baselines.maskrcnn.predict import predict
    from graspme_bench.baselines.observation import Observation
    from graspme_bench.dataset.layout import read_annotations, read_image
    from graspme_bench.grasp.clutter import clutter

    ds = part_root / "test"
    kw = {"score_min": 0.0, "max_detections": 5, "proposals": 50}
    want = predict(two_iterations, ds, batch_size=1, norm_stats="image", limit=1, **kw)
    coco = read_annotations(ds)
    im = coco["images"][0]
    rgb = np.asarray(read_image(ds, im["file_name"]).convert("RGB"))
    obs = Observation(0, 0, im, rgb, np.zeros(rgb.shape[:2]), (), tuple(coco["categories"]))
    opts = {"checkpoint": two_iterations, "norm_stats": "image", **kw}
    hook = registry.image_predictor("maskrcnn", ds, opts)
    assert hook(obs) == want and len(want) == 5
    report = clutter("maskrcnn", ds, scenes=1, options={"checkpoint": two_iterations, **kw})
    scene = report["scenes"][0]
    assert scene["attempts"] and all(t["predictions"] == 5 for t in scene["attempts"])
    assert report["plugin"]["options"]["checkpoint"] == str(two_iterations)
    digest = hashlib.sha256(two_iterations.read_bytes()).hexdigest()
    assert report["plugin"]["files_sha256"] == {"checkpoint": digest}
