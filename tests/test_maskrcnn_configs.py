"""The Mask R-CNN configs: the paper's Table I (no torch needed)."""


from graspme_bench.baselines.maskrcnn.config import get_config, load_configs

TABLE_I = ["R50-S-M-40", "R50-S-C-40", "R50-S-M-80", "R101-S-M-40", "R101-S-M-80", "R50-C-M-40",
           "R50-C-C-40", "R50-C-M-80", "R101-C-M-40", "R101-C-M-80", "R50-P-M-40", "R50-P-M-80"]


def test_the_configs_of_table_i():
    cfgs = load_configs()
    assert list(cfgs) == TABLE_I
    for name, c in cfgs.items():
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


