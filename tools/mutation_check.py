"""Mutation check of the test suite: apply one deliberate bug at a time to a copy of the tree
and run the tests meant to catch it; each must fail. Not part of the suite (it runs the chosen
tests once per mutation: a few minutes).

    python tools/mutation_check.py            # every mutation
    python tools/mutation_check.py 3 7        # mutations 3 and 7 (numbers as listed)

Prints one line per mutation: its number, what it breaks, and the tests that failed (or
SURVIVED when none did)."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_MODEL = "graspme_bench/baselines/maskrcnn/model.py"
_MASK_TESTS = "tests/test_maskrcnn.py -k 'mask_encoded or aligned_mask'"

# (what it breaks, file, old text, new text, tests to run)
MUTATIONS = [
    ("IoU_full reported as IoU_clip", "graspme_bench/score/report.py",
     '"IoU_full": 100 * a["iou_full"].mean()', '"IoU_full": 100 * a["iou_clip"].mean()',
     "tests/test_score_imperfect.py"),
    ("match threshold 0.5 -> 0.1", "graspme_bench/score/manifold.py",
     "MATCH_THRESHOLD = 0.5", "MATCH_THRESHOLD = 0.1", "tests/test_score_imperfect.py"),
    ("matching ignores categories", "graspme_bench/score/manifold.py",
     "        if not class_agnostic:\n            same =", "        if False:\n            same =",
     "tests/test_score_imperfect.py"),
    ("fixed manifold line width", "graspme_bench/score/manifold.py",
     "return max(3, round(0.1 * math.sqrt(", "return 3 or max(3, round(0.1 * math.sqrt(",
     "tests/test_score_imperfect.py"),
    ("mDist as the max over keypoints", "graspme_bench/score/manifold.py",
     "dist = np.linalg.norm(clip - g, axis=1).mean()", "dist = np.linalg.norm(clip - g, axis=1).max()",
     "tests/test_score_imperfect.py"),
    ("per-category AP in reversed category order", "graspme_bench/score/coco.py",
     "for k, cid in enumerate(E.params.catIds):", "for k, cid in enumerate(list(E.params.catIds)[::-1]):",
     "tests/test_score_imperfect.py"),
    ("AP_kp_sym with a quarter of sigma", "graspme_bench/score/coco.py",
     "var = (np.asarray(p.kpt_oks_sigmas) * 2) ** 2", "var = (np.asarray(p.kpt_oks_sigmas) / 2) ** 2",
     "tests/test_score_imperfect.py"),
    ("matching not one to one", "graspme_bench/score/manifold.py",
     "                taken[j] = True\n", "                pass\n", "tests/test_score_imperfect.py"),
    ("mDist_paper against the first ground truth, not the closest", "graspme_bench/score/manifold.py",
     "        best = np.argmin(dist, axis=1)", "        best = np.argmax(dist, axis=1)",
     "tests/test_score_imperfect.py"),
    ("RLE checker accepts runs that sum to less than h*w", "graspme_bench/score/rle.py",
     "return ok & (totals == np.asarray(areas, dtype=np.float64))",
     "return ok & (totals <= np.asarray(areas, dtype=np.float64))", "tests/test_score_input.py -k reference"),
    ("symmetric swap whenever kp2 is visible", "graspme_bench/keypoint_order.py",
     "    if first != last:\n        return bool(last)", "    if last:\n        return True",
     "tests/test_annotate.py tests/test_generate_labels.py"),
    ("image order for the simple set only (1.2's rule)", "graspme_bench/annotate.py",
     'if defn.symmetry == "reversible" and len(vis) >= 2', 'if defn.set == "simple" and len(vis) >= 2',
     "tests/test_annotate.py tests/test_generate_labels.py"),
    ("right before left", "graspme_bench/keypoint_order.py",
     "    return _key(uv[-1]) < _key(uv[0])", "    return _key(uv[-1]) > _key(uv[0])",
     "tests/test_generate_labels.py"),
    ("interior keypoints judged as surface ones", "graspme_bench/annotate.py",
     "inside = np.zeros(len(uv)) if keypoint_depths is None else", "inside = np.zeros(len(uv)) if True else",
     "tests/test_visibility_scenes.py tests/test_generate_labels.py"),
    ("the ray's entry ignored (surface within the tolerance of the keypoint)", "graspme_bench/annotate.py",
     "        entry[i] = s[0]\n", "        entry[i] = 1.0\n",
     "tests/test_visibility_scenes.py tests/test_generate_labels.py"),
    ("another part of the object in front not asked", "graspme_bench/annotate.py",
     "        blocked[np.unique(np.asarray(owner)[outside])] = True",
     "        pass",
     "tests/test_visibility_scenes.py tests/test_generate_labels.py"),
    ("ray-triangle test without edge slack", "graspme_bench/annotate.py",
     "EDGE_SLACK = 1e-9", "EDGE_SLACK = -1e-9", "tests/test_visibility_scenes.py"),
    ("train draws val's seeds", "graspme_bench/specs/registry.py",
     "return [_code(split), int(seed), _code(subset), int(index)]",
     'return [_code(split), int(seed), _code("val" if subset == "train" else subset), int(index)]',
     "tests/test_lock_verify.py"),
    ("K half a pixel off (the 1.0 labels)", "graspme_bench/sim/camera.py",
     'PIXEL_SHIFT = {"tiny": (0.5, -0.5)', 'PIXEL_SHIFT = {"tiny": (0.0, 0.0)',
     "tests/test_pixel_alignment.py"),
    ("K a whole pixel off", "graspme_bench/sim/camera.py",
     'PIXEL_SHIFT = {"tiny": (0.5, -0.5)', 'PIXEL_SHIFT = {"tiny": (1.5, -0.5)',
     "tests/test_pixel_alignment.py"),
    ("bottle keypoint back on a side line", "object_defs/bottle.toml",
     'at = [0, 0, "z0 + body/2"]\ninside = true', 'at = ["r", 0, "z0 + body/2"]',
     "tests/test_objects.py -k identifiable"),
    ("free space: the right finger not looked at", "graspme_bench/grasp/geometry.py",
     "and not hits(by_finger, o + half,", "and not 0 * hits(by_finger, o + half,",
     "tests/test_grasp.py -k free_space"),
    ("free space: the palm not looked at", "graspme_bench/grasp/geometry.py",
     "and not hits(by_palm,", "and not 0 * hits(by_palm,", "tests/test_grasp.py -k free_space"),
    ("grasp-eval: a point on the table simulated", "graspme_bench/grasp/evaluate.py",
     "or hi <= MIN_HEIGHT:", "or hi <= -1.0:", "tests/test_grasp.py -k table"),
    ("grasp-eval: a segment crossing the image not seen", "graspme_bench/grasp/geometry.py",
     "if any(_segment_meets_box(", "if 0 and any(_segment_meets_box(", "tests/test_grasp.py -k in_view"),
    ("leaderboard check --rescore does not compare the numbers", "graspme_bench/leaderboard.py",
     '        if report[part] != entry["report"].get(part):', "        if False:",
     "tests/test_leaderboard.py -k rescore"),
    ("camera position term through BLAS again", "graspme_bench/sim/camera.py",
     "        m[:3, 3] = -exact.matmul(m[:3, :3], eye)", "        m[:3, 3] = -m[:3, :3] @ eye",
     "tests/test_cpu_independence.py -k prescott"),
    ("projection through BLAS again", "graspme_bench/sim/camera.py",
     "    cam = exact.transform(pts, world_to_camera[:3, :3], world_to_camera[:3, 3])",
     "    cam = pts @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]",
     "tests/test_cpu_independence.py -k prescott"),
    ("a pose's centre of mass through BLAS again", "graspme_bench/sim/physics.py",
     "        origin = np.asarray(pos) - exact.matmul(rot, self._com[body])",
     "        origin = np.asarray(pos) - rot @ self._com[body]",
     "tests/test_cpu_independence.py -k prescott"),
    ("camera matrices stored at full precision", "graspme_bench/generate/scene.py",
     '"K": fixed(K), "world_to_camera": fixed(T),', '"K": K.tolist(), "world_to_camera": T.tolist(),',
     "tests/test_lock_verify.py -k matches_the_lock"),
    ("RLE checker: negative runs let through", "graspme_bench/score/rle.py",
     "    ok[run_seg[counts < 0]] = False\n", "    ok[run_seg[counts < -1]] = False\n",
     "tests/test_score_input.py -k negative"),
    ("RLE checker: runs stored as deltas from the 3rd run (off by one)", "graspme_bench/score/rle.py",
     "sel = np.flatnonzero((m & 1 == parity) & (m >= 1))",
     "sel = np.flatnonzero((m & 1 == parity) & (m >= 0))",
     "tests/test_score_input.py -k negative"),
    ("verify: the index's per-scene annotation digests not compared", "graspme_bench/generate/verify.py",
     'and digests.get(r["index"], {}).get("annotations") != r["annotations_sha256"]]',
     "and False]", "tests/test_lock_verify.py -k edited"),
    ("val and test draw the same scenes", "graspme_bench/specs/registry.py",
     "return [_code(split), int(seed), _code(subset), int(index)]",
     'return [_code(split), int(seed), _code("test" if subset == "val" else subset), int(index)]',
     "tests/test_generate_determinism.py -k subset_draws"),
    ("every subset's image ids from 0 again (1.2)", "graspme_bench/dataset/layout.py",
     'SUBSET_ID_OFFSET = {"train": 0, "val": IDS_PER_SUBSET, "test": 2 * IDS_PER_SUBSET}',
     'SUBSET_ID_OFFSET = {"train": 0, "val": 0, "test": 0}',
     "tests/test_score_input.py -k another_subset"),
    ("leaderboard: the split spec an entry was scored on not compared", "graspme_bench/leaderboard.py",
     '    if entry["split_spec_sha256"] != get_split(entry["split"]).digest:', "    if False:",
     "tests/test_leaderboard.py -k any_edit"),
    ("leaderboard: the report's predictions digest not compared", "graspme_bench/leaderboard.py",
     '    elif rep.get("predictions", {}).get("sha256") != entry["predictions_sha256"] or \\',
     '    elif False or \\', "tests/test_leaderboard.py -k any_edit"),
    ("grasp-eval table: collided share shown as the held share", "graspme_bench/grasp/evaluate.py",
     "{100 * s['collided']:>11.1f}", "{100 * s['success']:>11.1f}", "tests/test_grasp.py -k printed_table"),
    ("k counts padding keypoints (Part's v = 0 slots) as real", "graspme_bench/score/manifold.py",
     "    k = int((kg[:, 2] > 0).sum())", "    k = len(kg)",
     "tests/test_score_imperfect.py -k constructed_pairs"),
    ("per-category matched over every category's pairs", "graspme_bench/score/report.py",
     "entry[\"matched\"] = 100.0 * sum(1 for p in pairs if p.category_id == cid) / n_c",
     "entry[\"matched\"] = 100.0 * len(pairs) / n_c",
     "tests/test_score_imperfect.py -k constructed_pairs"),
    ("per-category objects counted over the whole subset", "graspme_bench/score/report.py",
     '        n_c = sum(1 for a in gt.coco["annotations"] if a["category_id"] == cid)',
     '        n_c = len(gt.coco["annotations"])', "tests/test_score_imperfect.py -k constructed_pairs"),
    ("grasp-eval: the padding keypoints taken as the manifold's", "graspme_bench/grasp/evaluate.py",
     "        k = int((kg[:, 2] > 0).sum())\n        image = gt.images[a[\"image_id\"]]",
     "        k = len(kg)\n        image = gt.images[a[\"image_id\"]]",
     "tests/test_grasp.py -k part_with_padding"),
    ("grasp-eval: objects counted over every image, not the chosen scenes", "graspme_bench/grasp/evaluate.py",
     '    n_gt = sum(1 for a in gt.coco["annotations"] if a["image_id"] in chosen)',
     '    n_gt = len(gt.coco["annotations"])', "tests/test_grasp.py -k part_with_padding"),
    ("grasp-eval: random points drawn in a box of the wrong size", "graspme_bench/grasp/evaluate.py",
     '        rand = points_in_box(_rng(seed, a["image_id"], a["id"], 2), a["bbox"], k)',
     '        rand = points_in_box(_rng(seed, a["image_id"], a["id"], 2), [v * 1.5 for v in a["bbox"]], k)',
     "tests/test_grasp.py -k part_with_padding"),
    ("cyclic orders without the identity", "graspme_bench/score/groundtruth.py",
     "        rots = [[(i + s) % k for i in range(k)] for s in range(k)]",
     "        rots = [[(i + s) % k for i in range(k)] for s in range(1, k)]",
     "tests/test_score.py -k polygon_symmetries"),
    ("cyclic orders without the reflections", "graspme_bench/score/groundtruth.py",
     "        return rots + [r[::-1] for r in rots]", "        return rots",
     "tests/test_score.py -k polygon_symmetries"),
    ("workers run the user's __main__ again", "graspme_bench/processes.py",
     '            main.__dict__.pop("__file__", None)\n', "            pass\n",
     "tests/test_api.py -k plain_script"),
    ("box-only predictions matched by OKS instead of box IoU", "graspme_bench/score/manifold.py",
     '        with_box = [i for i, p in enumerate(preds) if "segmentation" not in p and "bbox" in p]',
     "        with_box = []", "tests/test_score_imperfect.py -k box_only"),
    ("parquet export: val keeps its own name (no Hub validation split)",
     "graspme_bench/export/parquet_export.py",
     'HUB_SPLIT = {"train": "train", "val": "validation", "test": "test"}',
     'HUB_SPLIT = {"train": "train", "val": "val", "test": "test"}', "tests/test_export.py -k validation"),
    ("class-agnostic AP_kp_sym with the merged category's symmetry", "graspme_bench/score/coco.py",
     '        perms = {a["id"]: gt.permutations(a.get("_type", a["category_id"]))',
     '        perms = {a["id"]: gt.permutations(a["category_id"])',
     "tests/test_score_imperfect.py -k own_symmetry"),
    ("grasp-eval: the Wilson interval's half width not divided by its denominator",
     "graspme_bench/grasp/evaluate.py",
     "    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d",
     "    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))",
     "tests/test_grasp.py -k wilson"),
    ("grasp trials share one world, restored by saveState/restoreState (1.3's trials)",
     "graspme_bench/grasp/trial.py",
     "        self._build()\n        target",
     "        if not hasattr(self, 'state'):\n            self._build()\n"
     "            self.state = pb.saveState(physicsClientId=self.sim.client)\n"
     "        pb.restoreState(self.state, physicsClientId=self.sim.client)\n        target",
     "tests/test_grasp.py -k forwards"),
    ("grasp-eval intervals resample grasps, not objects", "graspme_bench/grasp/evaluate.py",
     'c = per.setdefault((t["image_id"], t["annotation_id"]), [0, 0])', "c = per.setdefault(id(t), [0, 0])",
     "tests/test_grasp.py -k resample"),
    ("manifold segments taken in drawing order (no fixed order of their ends)",
     "graspme_bench/score/region.py",
     "    return [(a, b) if (a[0], a[1]) <= (b[0], b[1]) else (b, a) for a, b in ends]", "    return ends",
     "tests/test_score.py -k drawn_either_way"),
    ("a surface's vertex on a row of pixel centres counted by both its edges",
     "graspme_bench/score/region.py",
     "            rows = (cy >= lo[1]) & (cy < hi[1])", "            rows = (cy >= lo[1]) & (cy <= hi[1])",
     "tests/test_score.py -k supersampled"),
    ("manifold IoU of the bare pixel-centre sets (no edge coverage)", "graspme_bench/score/region.py",
     "        np.subtract(0.5 + r, ex, out=ex)\n        np.maximum(ex, 0.0, out=ex)\n"
     "        np.minimum(ex, 1.0, out=ex)\n",
     "        ex = (ex <= r).astype(np.float64)\n",
     "tests/test_score.py -k 'supersampled or shifts'"),
    ("the manifold drawn with Pillow's ImageDraw.line (metric 1.1)", "graspme_bench/score/region.py",
     "    w, h = size\n"
     "    pts = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)\n",
     "    from PIL import Image, ImageDraw\n    img = Image.new('1', size, 0)\n"
     "    ImageDraw.Draw(img).line([(float(x) - origin[0], float(y) - origin[1]) for x, y in points],\n"
     "                             fill=1, width=int(width), joint='curve')\n"
     "    return np.asarray(img, dtype=np.float64)\n"
     "    w, h = size\n"
     "    pts = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)\n",
     "tests/test_score.py -k drawn_either_way"),
    ("pairs formed below the operating point counted in it", "graspme_bench/score/report.py",
     'op_pairs = [(p, v) for p, v in zip(pairs, metrics, strict=True) if p.pred["score"] >= score_min]',
     "op_pairs = list(zip(pairs, metrics, strict=True))", "tests/test_score_imperfect.py -k operating"),
    ("AP_manifold's similarity from all K predicted keypoints, not the first k",
     "graspme_bench/score/manifold_ap.py", "            mine = np.clip(kps[:, :k], -limit, 2 * limit)",
     "            mine = np.clip(kps, -limit, 2 * limit)", "tests/test_score_imperfect.py -k ap_manifold"),
    ("canonical order: the right end first", "graspme_bench/keypoint_order.py",
     "    if k >= 2 and _key(kp[k - 1]) < _key(kp[0]):", "    if k >= 2 and _key(kp[k - 1]) > _key(kp[0]):",
     "tests/test_torch_data.py tests/test_export.py -k canonical"),
    ("convert ultralytics: padding keypoints flagged as real", "graspme_bench/convert/from_ultralytics.py",
     "            kp[:, 2] = 0\n", "            kp[:, 2] = 2\n", "tests/test_convert.py"),
    ("yolo-pose summary: a keypoint above or below the image counted as labelled",
     "graspme_bench/export/yolo.py",
     "        out = real & ~((kp[:, 0] >= 0) & (kp[:, 0] < w) & (kp[:, 1] >= 0) & (kp[:, 1] < h))",
     "        out = real & ~((kp[:, 0] >= 0) & (kp[:, 0] < w))", "tests/test_export.py -k cannot_carry"),
    ("generate: per-subset counts ignored", "graspme_bench/generate/request.py",
     "    return dict(req.subset_scenes).get(subset, req.scenes)", "    return req.scenes",
     "tests/test_generate_determinism.py -k per_subset"),
    ("grasps not raised above the rim under the palm", "graspme_bench/grasp/geometry.py",
     "    return raise_palm(cam, depth_image, free_fingers(cam, depth_image, pose, gripper), gripper)",
     "    return free_fingers(cam, depth_image, pose, gripper)", "tests/test_grasp.py -k palm"),
    ("the palm raised without the margin", "graspme_bench/grasp/geometry.py",
     "    rise = underside + FREE_MARGIN - float(below[under].min())",
     "    rise = underside - float(below[under].min())", "tests/test_grasp.py -k palm"),
    ("training: the DataLoader seeds from the global RNG (a resumed run drifts)",
     "graspme_bench/baselines/maskrcnn/train.py", "generator=torch.Generator().manual_seed(cfg.seed))", ")",
     "tests/test_maskrcnn.py -k sigterm"),
    ("training: a signal stops at once, no checkpoint", "graspme_bench/baselines/maskrcnn/train.py",
     "            self.old = {s: signal.signal(s, self._hold) for s in self.SIGNALS}", "            pass",
     "tests/test_maskrcnn.py -k sigterm"),
    ("--init: torchvision's keypoint convs not mapped to ours", "graspme_bench/baselines/maskrcnn/train.py",
     'return f"{kp_head}{3 * (int(parts[2]) // 2)}.{parts[3]}"', "return name",
     "tests/test_maskrcnn.py -k init_loads"),
    ("--init: a tensor of another shape loaded", "graspme_bench/baselines/maskrcnn/train.py",
     "if k in ours and ours[k].shape == t.shape\n", "if k in ours\n", "tests/test_maskrcnn.py -k init_loads"),
    ("--init: COCO's predictors loaded where the shapes fit", "graspme_bench/baselines/maskrcnn/train.py",
     "and (ours_run or not k.startswith(_PREDICTORS))]", "]", "tests/test_maskrcnn.py -k init_loads"),
    ("ultralytics plugin: class index without the +1 save_json adds",
     "graspme_bench/baselines/ultralytics_yolo.py", '"category_id": int(cls[j]) + 1,',
     '"category_id": int(cls[j]),', "tests/test_ultralytics_plugin.py"),
    ("ultralytics plugin: bbox as x1 y1 x2 y2", "graspme_bench/baselines/ultralytics_yolo.py",
     "round(x2 - x1, 2), round(y2 - y1, 2)]}", "round(x2, 2), round(y2, 2)]}",
     "tests/test_ultralytics_plugin.py"),
    ("AP_manifold's prefilter: the whole ground truth asked to lie in the detection's box",
     "graspme_bench/score/manifold_ap.py",
     "        near[i] = inside >= need", "        near[i] = inside >= gp.area",
     "tests/test_score_imperfect.py -k skips_only"),
    ("AP_manifold's prefilter: a detection's box not widened by the line's reach on the right",
     "graspme_bench/score/manifold_ap.py",
     "x1 = np.clip(np.ceil(hi[:, 0] + reach)", "x1 = np.clip(np.ceil(hi[:, 0])",
     "tests/test_score_imperfect.py -k skips_only"),
    ("a matched pair's IoUs taken from AP_manifold with the neighbouring detection's patch",
     "graspme_bench/score/manifold_ap.py", "dt_id = {id(r): n + 1 for", "dt_id = {id(r): n for",
     "tests/test_score_imperfect.py -k pair_ious"),
    ("a matched pair's IoU_full taken to be its IoU_clip", "graspme_bench/score/manifold.py",
     "    if len(full) == len(clip) and np.array_equal(full, clip):", "    if True:",
     "tests/test_score_imperfect.py -k 'pair_ious or clip_and_full'"),
    ("Mask R-CNN image statistics: the batch forwarded together (its images' statistics mixed)",
     "graspme_bench/baselines/maskrcnn/predict.py",
     "results = [model([x])[0] for x in images_in] if per_image else model(images_in)",
     "results = model(images_in)", "tests/test_maskrcnn.py -k image_statistics"),
    ("Mask R-CNN image statistics: auto takes them for the Table I configs too",
     "graspme_bench/baselines/maskrcnn/predict.py",
     "cfg.batch_size < IMAGE_STATS_BELOW_BATCH", "cfg.batch_size < 100",
     "tests/test_maskrcnn.py -k norm_stats"),
    ("manifold region: a segment's distance clipped to [0, 1] at the top only",
     "graspme_bench/score/region.py",
     "            np.maximum(t, 0.0, out=t)", "            pass", "tests/test_score.py"),
    ("Mask R-CNN training flip: reversible keypoints left in the flipped order (right end first)",
     "graspme_bench/baselines/maskrcnn/train.py",
     '        if "flip" in names and "reversible" in t:', "        if False:",
     "tests/test_maskrcnn.py -k training_flip"),
    ("GraspmeDataset: the labels' order not restored after the user's transforms",
     "graspme_bench/torch_data.py",
     '        if self.transforms is not None or self.keypoint_order == "canonical":',
     '        if self.keypoint_order == "canonical":', "tests/test_torch_data.py"),
    ("Mask R-CNN anchors: the config's sizes ignored (torchvision's 32-512 at any image size)",
     "graspme_bench/baselines/maskrcnn/model.py",
     "AnchorGenerator(tuple((a,) for a in cfg.anchor_sizes)",
     "AnchorGenerator(tuple((a,) for a in (32, 64, 128, 256, 512))",
     "tests/test_maskrcnn_configs.py"),
    ("Mask R-CNN: AdamW asked, SGD built", "graspme_bench/baselines/maskrcnn/train.py",
     'if cfg.optimizer == "adamw":', 'if cfg.optimizer == "adam":', "tests/test_maskrcnn_configs.py"),
    # kinds of mistakes in modules no mutation had reached (untrusted input, seeding, order,
    # units, signs, lost work, cleanup, formats)
    ("predictions: an infinite score accepted (1e999 parses as inf)", "graspme_bench/score/validate.py",
     "        return type(v) in _NUMBER_TYPES and math.isfinite(v)",
     "        return type(v) in _NUMBER_TYPES",
     "tests/test_score_input.py -k defect_gives_one_line"),
    ("predictions: a boolean image_id taken as an integer", "graspme_bench/score/validate.py",
     "    if type(image_id) is not int:", "    if not isinstance(image_id, int):",
     "tests/test_score_input.py -k defect_gives_one_line"),
    ("predictions: the 100 kept of an image are the lowest-scoring", "graspme_bench/score/validate.py",
     'best = sorted(v, key=lambda r: (-r["score"], r["_index"]))',
     'best = sorted(v, key=lambda r: (r["score"], r["_index"]))',
     "tests/test_score.py -k more_than_100"),
    ("predictions: duplicate JSON keys accepted (the last wins)", "graspme_bench/score/validate.py",
     "    if len(out) != len(pairs):  # rare: find the key to name it", "    if False:",
     "tests/test_score_input.py -k defect_gives_one_line"),
    ("random baseline: box width and height swapped", "graspme_bench/baselines/random_keypoints.py",
     "return rng.random((k, 2)) * [w, h] + [x, y]", "return rng.random((k, 2)) * [h, w] + [x, y]",
     "tests/test_score.py -k 'random_keypoints_lie or random_baseline'"),
    ("random baseline: one seed for every image (the same draws in each)",
     "graspme_bench/baselines/random_keypoints.py",
     "np.random.SeedSequence([seed, image_id])", "np.random.SeedSequence([seed])",
     "tests/test_score.py -k 'random_keypoints_lie or random_baseline'"),
    ("exact dot: the second product dropped", "graspme_bench/exact.py",
     "    s = a[..., 0] * b[..., 0]\n    for j in range(1, a.shape[-1]):",
     "    s = a[..., 0] * b[..., 0]\n    for j in range(2, a.shape[-1]):", "tests/test_exact.py"),
    ("definitions: tan of radians, not degrees", "graspme_bench/specs/expr.py",
     '"tan": lambda d: math.tan(math.radians(d)),', '"tan": lambda d: math.tan(d),',
     "tests/test_definitions.py -k arithmetic"),
    ("definitions: a unary minus dropped", "graspme_bench/specs/expr.py",
     "            return lambda params: -operand(params)", "            return operand",
     "tests/test_definitions.py tests/test_objects.py"),
    ("generate: a dead worker's unfinished shards forgotten", "graspme_bench/generate/executors.py",
     "    return [s for n, s in enumerate(shards) if n not in done]", "    return []",
     "tests/test_reliability.py -k crashed_worker"),
    ("writer: a subset's records merged in completion order, not index order",
     "graspme_bench/dataset/writer.py",
     '    records = sorted(records, key=lambda r: r["index"])', "    records = list(records)",
     "tests/test_generate_determinism.py -k 'merge_writes or two_workers'"),
    ("atomic write: the temporary file left behind on a failed write", "graspme_bench/io.py",
     "    except OSError as e:\n        _discard(tmp)", "    except OSError as e:\n        pass",
     "tests/test_reliability.py -k full_disk tests/test_generate_determinism.py -k failed_write"),
    ("detectron2 export: boxes declared XYXY_ABS", "graspme_bench/export/detectron2.py",
     "BOX_MODE_XYWH_ABS = 1  # detectron2.structures.BoxMode.XYWH_ABS",
     "BOX_MODE_XYWH_ABS = 0  # detectron2.structures.BoxMode.XYWH_ABS", "tests/test_export.py"),
    ("resting pose: the quaternion's sign left free (q and -q)", "graspme_bench/sim/resting.py",
     "    return tuple(float(x) for x in (q if q[3] >= 0 else -q))", "    return tuple(float(x) for x in q)",
     "tests/test_at_rest.py"),
    ("objects: the collision pieces of a scaled mesh left unscaled", "graspme_bench/objects/instance.py",
     "    pieces = [p * scale for p in read_obj_pieces(col)]", "    pieces = list(read_obj_pieces(col))",
     "tests/test_objects.py -k mesh_file_object_loads"),
    ("Mask R-CNN keypoint window: the pool scaled, the loss and predictions left on the box",
     "graspme_bench/baselines/maskrcnn/model.py",
     "        for i, b in enumerate(proposals):\n            centre",
     "        proposals = list(proposals)\n        for i, b in enumerate(proposals):\n            centre",
     "tests/test_maskrcnn.py -k keypoint_window"),
    ("Mask R-CNN mask targets half a pixel off (torchvision's RoIAlign aligned=False)", _MODEL,
     "(size, size), 1.0, aligned=True)", "(size, size), 1.0, aligned=False)", _MASK_TESTS),
    ("Mask R-CNN masks pasted at pixel corners, not centres", _MODEL,
     "dtype=masks.dtype, device=masks.device) + 0.5 - x0)", "dtype=masks.dtype, device=masks.device) - x0)",
     _MASK_TESTS),
    ("Mask R-CNN trains on torchvision's mask targets (its RoIHeads kept)", _MODEL,
     "    model.roi_heads.__class__ = AlignedMaskRoIHeads\n", "", _MASK_TESTS),
    ("Mask R-CNN pastes with torchvision's paste (its transform kept)", _MODEL,
     "    model.transform.__class__ = AlignedPasteTransform\n", "", _MASK_TESTS),
    ("Mask R-CNN leaves torchvision's target function replaced after a step", _MODEL,
     "    finally:\n        tv_roi_heads.project_masks_on_boxes = theirs", "    finally:\n        pass",
     _MASK_TESTS),
    ("Mask R-CNN training computes with denormal floats (slow as a model converges)",
     "graspme_bench/baselines/maskrcnn/train.py", "@_flushing_denormals\ndef train(", "def train(",
     "tests/test_maskrcnn.py -k denormal"),
]


def run(number: int, what: str, file: str, old: str, new: str, tests: str) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "tree"
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".git", ".venv", ".ci-venv", "data",
                                                                     "runs", "__pycache__", ".pytest_cache"))
        path = copy / file
        text = path.read_text()
        if text.count(old) != 1:
            return f"{number:2d} {what}: NOT APPLIED (the text to mutate is not found once in {file})"
        path.write_text(text.replace(old, new))
        # the copy first on the path: its package, not the installed one
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *shlex.split(tests)]
        try:
            r = subprocess.run(cmd, cwd=copy, capture_output=True, text=True, timeout=600,
                               env={**os.environ, "PYTHONPATH": str(copy)})
        except subprocess.TimeoutExpired:
            return f"{number:2d} {what}: NOT DECIDED (the tests ran past 600 s)"
        failed = sorted(set(re.findall(r"^FAILED (\S+)", r.stdout, re.M)))
        if r.returncode == 0:
            return f"{number:2d} {what}: SURVIVED ({tests})"
        names = ", ".join(f.split(" ")[0] for f in failed) or r.stdout[-200:]
        return f"{number:2d} {what}: caught by {names}"


def main(argv: list[str]) -> int:
    picks = [int(a) for a in argv] or range(1, len(MUTATIONS) + 1)
    survived = 0
    summary = []
    for n in picks:
        what, file = MUTATIONS[n - 1][:2]
        line = run(n, *MUTATIONS[n - 1])
        verdict = line.removeprefix(f"{n:2d} {what}: ")
        survived += not verdict.startswith("caught")
        summary.append((n, file, what, verdict.removeprefix("caught by ")))
        print(line, flush=True)
    # the closing summary: module, mutation and the test that caught it (or what happened)
    print(f"\n{len(summary) - survived} of {len(summary)} caught\n")
    print("| # | module | mutation | caught by |\n| --- | --- | --- | --- |")
    for n, file, what, verdict in summary:
        print(f"| {n} | {file} | {what} | {verdict} |")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
