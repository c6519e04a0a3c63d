"""The Mask R-CNN configs: the paper's Table I (no torch needed)."""


from graspme_bench.baselines.maskrcnn.config import get_config, load_configs

TABLE_I = ["R50-S-M-40", "R50-S-C-40", "R50-S-M-80", "R101-S-M-40", "R101-S-M-80", "R50-C-M-40",
           "R50-C-C-40", "R50-C-M-80", "R101-C-M-40", "R101-C-M-80", "R50-P-M-40", "R50-P-M-80"]


CPU = ["R50-S-M-cpu", "R50-P-M-cpu"]


def _table_i():
    return {n: c for n, c in load_configs().items() if n in TABLE_I}


def test_the_configs_of_table_i():
    cfgs = load_configs()
    assert list(cfgs) == TABLE_I + CPU  # the paper's, then the CPU ones, named as such
    for name, c in _table_i().items():
        backbone, data, mode, k = name.split("-")
        assert c.backbone == {"R50": "resnet50", "R101": "resnet101"}[backbone]
        assert c.split == {"S": "simple", "C": "complex", "P": "part"}[data]
        assert c.class_agnostic == (mode == "M") and c.iterations == int(k) * 1000
        assert c.lr == 0.001 and c.batch_size == 10 and c.image_size == 512
        assert c.lr_steps == ((30000,) if k == "40" else (30000, 60000))
        assert c.rpn_batch_size_per_image == 64 and c.box_batch_size_per_image == 128
        assert c.augmentations_per_batch == 2


def test_overrides_scale_the_schedule():
    c = get_config("R50-S-M-80").with_overrides(iterations=800, image_size=128)
    assert c.iterations == 800 and c.lr_steps == (300, 600) and c.image_size == 128




def test_learning_rate_schedule():
    c = get_config("R50-S-M-80")
    assert c.warmup_iterations == 0  # the paper's schedules fine-tune: no warm-up
    assert [c.lr_factor(i) for i in (0, 29999)] == [1.0, 1.0]
    assert abs(c.lr_factor(30000) - 0.1) < 1e-12 and abs(c.lr_factor(79999) - 0.01) < 1e-12
    w = c.with_overrides(iterations=1000, warmup_iterations=100, lr=0.01)
    assert w.lr_steps == (375, 750) and w.lr == 0.01
    assert abs(w.lr_factor(0) - 0.001) < 1e-12 and abs(w.lr_factor(50) - 0.5005) < 1e-12
    assert w.lr_factor(100) == 1.0 and abs(w.lr_factor(375) - 0.1) < 1e-12
    ramp = [w.lr_factor(i) for i in range(101)]
    assert ramp == sorted(ramp)


def test_recipe_options_build_what_they_say_and_leave_table_one_alone():
    """backbone_norm and keypoint_head (the fitting study's knobs): every Table I config keeps
    trainable BatchNorm and the 8 x 512 keypoint head; "group" puts GroupNorm in the backbone,
    and the head has the channels asked for, its predictor reading the last."""
    import torch

    from graspme_bench.baselines.maskrcnn.config import load_configs
    from graspme_bench.baselines.maskrcnn.model import build_model

    for cfg in _table_i().values():
        assert cfg.backbone_norm == "batch" and cfg.keypoint_head == (512,) * 8, cfg.name
        assert cfg.optimizer == "sgd" and cfg.momentum == 0.9, cfg.name
        assert cfg.anchor_sizes == (32, 64, 128, 256, 512) == cfg.scaled_anchors(), cfg.name  # 512 px
    for name in CPU:  # the CPU recipe: the lighter head, a warm-up, 192 px
        cfg = load_configs()[name]
        assert cfg.keypoint_head == (256,) * 4 and cfg.warmup_iterations == 100 and cfg.image_size == 192
    cfg = load_configs()["R50-S-M-40"].with_overrides(backbone_norm="group", keypoint_head=(64, 64),
                                                      image_size=64)
    model = build_model(cfg, num_classes=2, num_keypoints=2)
    body = model.backbone.body
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in body.modules())
    assert sum(isinstance(m, torch.nn.GroupNorm) for m in body.modules()) > 50
    convs = [m for m in model.roi_heads.keypoint_head.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [64, 64]
    assert model.roi_heads.keypoint_predictor.kps_score_lowres.in_channels == 64
    assert model.rpn.anchor_generator.sizes == ((32,), (64,), (128,), (256,), (512,))
    small = cfg.with_overrides(image_size=128)
    assert small.scaled_anchors() == (8, 16, 32, 64, 128)
    model = build_model(small.with_overrides(anchor_sizes=small.scaled_anchors()), num_classes=2,
                        num_keypoints=2)
    assert model.rpn.anchor_generator.sizes == ((8,), (16,), (32,), (64,), (128,))
    assert model.rpn.head.cls_logits.out_channels == 3  # 3 aspect ratios a level: the weights still fit
    # the anchors the RPN lays on a 128 px image: the smallest 8 px on a side (at ratio 1)
    images = torch.zeros(1, 3, 128, 128)
    from torchvision.models.detection.image_list import ImageList
    feats = model.backbone(images)
    anchors = model.rpn.anchor_generator(ImageList(images, [(128, 128)]), list(feats.values()))[0]
    sides = (anchors[:, 2:] - anchors[:, :2]).prod(dim=1).sqrt()
    assert abs(sides.min().item() - 8) < 0.5 and abs(sides.max().item() - 128) < 0.5


def test_the_optimizer_is_the_one_named(tmp_path):
    import pytest

    torch = pytest.importorskip("torch")
    from graspme_bench.baselines.maskrcnn.train import make_optimizer
    from graspme_bench.errors import GraspmeError

    params = [torch.nn.Parameter(torch.zeros(3))]
    sgd = make_optimizer(get_config("R50-S-M-40"), params)
    assert type(sgd) is torch.optim.SGD and sgd.defaults["momentum"] == 0.9 and sgd.defaults["lr"] == 0.001
    adamw = make_optimizer(get_config("R50-S-M-40").with_overrides(optimizer="adamw", lr=3e-4), params)
    assert type(adamw) is torch.optim.AdamW and adamw.defaults["lr"] == 3e-4
    assert adamw.defaults["weight_decay"] == 0.0001
    bad = tmp_path / "configs.toml"
    bad.write_text('[defaults]\n[X]\nbackbone = "resnet50"\nsplit = "simple"\nclass_agnostic = true\n'
                   'iterations = 1\nlr_steps = []\nlr = 0.1\nmomentum = 0.9\nweight_decay = 0.0\n'
                   'batch_size = 1\nrpn_batch_size_per_image = 8\nbox_batch_size_per_image = 8\n'
                   'image_size = 64\naugmentations_per_batch = 0\naugmentations = []\n'
                   'checkpoint_every = 1\nseed = 0\noptimizer = "adam"\n')
    with pytest.raises(GraspmeError, match="optimizer must be one of sgd, adamw"):
        load_configs(bad)
    bad.write_text(bad.read_text().replace('"adam"', '"adamw"'))
    assert load_configs(bad)["X"].optimizer == "adamw"
