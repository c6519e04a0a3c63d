"""One scene from its seed to its files: sample, simulate, render, annotate, encode, write."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspme_bench.annotate import annotate_object, instance_map
from graspme_bench.dataset.layout import annotation_digest, image_id, scene_files
from graspme_bench.dataset.png import encode_png
from graspme_bench.io import write_bytes_atomic
from graspme_bench.sim.physics import Simulator
from graspme_bench.sim.render import render
from graspme_bench.sim.simulate import simulate_scene
from graspme_bench.specs import ObjectDef, SplitSpec
from graspme_bench.specs.registry import scene_rng, seed_path

DEPTH_SCALE_MM = 0.1  # a depth PNG value times this is millimetres along the optical axis
MAX_OBJECTS = 99  # annotation id = image id * 100 + object index + 1 (< 2^31: int32 readers)
# Floats in annotations.json and scenes.parquet that come out of geometry (camera matrices,
# poses, light directions) are stored to 1e-9 (metres, pixels, unitless), keypoint and box
# pixels to 1e-4 (annotate.COORD_DECIMALS): a last-bit difference of a C library on another CPU
# (1e-16 relative) would flip a stored digit about once in 1e7 values (docs/FORMAT.md, "Floats").
GEOMETRY_DECIMALS = 9


def fixed(x):
    """x with every float rounded to GEOMETRY_DECIMALS (lists, tuples and arrays become lists)."""
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, (list, tuple)):
        return [fixed(v) for v in x]
    if isinstance(x, float):
        return round(x, GEOMETRY_DECIMALS) + 0.0  # + 0.0: no negative zero
    return x


@dataclass
class Timings:
    physics: float = 0.0
    render: float = 0.0
    annotate: float = 0.0
    encode: float = 0.0
    write: float = 0.0
    extra: dict = field(default_factory=dict)

    def add(self, other: Timings) -> None:
        for k in ("physics", "render", "annotate", "encode", "write"):
            setattr(self, k, getattr(self, k) + getattr(other, k))


def make_scene(sim: Simulator, spec: SplitSpec, objects: list[ObjectDef], seed: int, subset: str,
               index: int, image_size: int, subset_dir: Path | None,
               files: dict[str, bytes] | None = None) -> tuple[dict, Timings]:
    """Generate scene `index` and (when `subset_dir` is given) write its three PNGs; or put
    them in `files` (relative path -> bytes) for someone else to write.
    Returns its record (image entry, annotations, index rows) and where the time went."""
    t = Timings()
    t0 = time.perf_counter()
    rng = scene_rng(spec.name, seed, subset, index)
    scene = simulate_scene(sim, spec.scene, objects, image_size, rng)
    t1 = time.perf_counter()
    cam = scene.plan.camera
    frame = render(sim, cam, scene.plan.light)
    t2 = time.perf_counter()

    K, T = cam.intrinsics(sim.renderer), cam.world_to_camera()
    inst = instance_map(frame.segmentation, scene.bodies)
    inst_cols = np.asfortranarray(inst)  # once: each object's mask is then RLE-encoded as a view
    cat_id = {name: i for i, name in enumerate(spec.objects, start=1)}
    img_id = image_id(subset, index)
    defs = {d.name: d for d in objects}
    anns, object_rows = [], []
    for k, (obj, oi, pose) in enumerate(zip(scene.plan.objects, scene.instances, scene.poses, strict=True)):
        ann = annotate_object(
            defn=defs[obj.type], category_id=cat_id[obj.type], instance_id=k + 1,
            ann_id=img_id * (MAX_OBJECTS + 1) + k + 1, image_id=img_id, vertices=oi.vertices,
            faces=oi.faces, keypoints=oi.keypoints, pose=pose, K=K, world_to_camera=T, instances=inst_cols,
            depth=frame.depth, num_keypoints=spec.num_keypoints, keypoint_depths=oi.keypoint_depths)
        if ann is not None:
            anns.append(ann)
        object_rows.append({
            "scene_index": index, "object_index": k, "instance_id": k + 1, "type": obj.type,
            "category_id": cat_id[obj.type], "params": json.dumps(obj.params),
            "rgba": list(obj.rgba), "position": fixed(pose.position),
            "orientation": fixed(pose.orientation), "visible_pixels": ann["area"] if ann else 0,
            "annotation_id": ann["id"] if ann else -1})
    t3 = time.perf_counter()

    mm = frame.depth * 1000.0  # then, in place: / DEPTH_SCALE_MM, rounded, clipped to uint16
    depth_units = np.clip(np.rint(np.divide(mm, DEPTH_SCALE_MM, out=mm), out=mm), 0, 65535, out=mm
                          ).astype(np.uint16)
    blobs = {"rgb": encode_png(frame.rgb), "depth": encode_png(depth_units),
             "segmentation": encode_png(inst)}
    t4 = time.perf_counter()
    names = scene_files(index)
    if files is not None:
        files.update({names[k]: v for k, v in blobs.items()})
    if subset_dir is not None:
        for key, data in blobs.items():
            # No fsync per image: a kill cannot leave a partial file under a final name, and a
            # power cut is caught by verify (the index holds every file's digest).
            write_bytes_atomic(subset_dir / names[key], data, durable=False)
    t5 = time.perf_counter()

    light = scene.plan.light
    image = {
        "id": img_id, "file_name": names["rgb"], "width": image_size, "height": image_size,
        "depth_file": names["depth"], "segmentation_file": names["segmentation"],
        "depth_scale": DEPTH_SCALE_MM, "K": fixed(K), "world_to_camera": fixed(T),
        "near": cam.near, "far": cam.far, "fov_y": cam.fov_deg,
    }
    scene_row = {
        "index": index, "image_id": img_id, "seed_path": seed_path(spec.name, seed, subset, index),
        "attempts": scene.attempts, "settle_steps": scene.settle_steps,
        "K": fixed(K.reshape(-1)), "world_to_camera": fixed(T.reshape(-1)),
        "near": cam.near, "far": cam.far, "fov_y": cam.fov_deg, "camera_eye": fixed(cam.eye),
        "camera_target": fixed(cam.target), "light_direction": fixed(light.direction),
        "light_color": list(light.color), "light_distance": light.distance,
        "light_ambient": light.ambient, "light_diffuse": light.diffuse,
        "light_specular": light.specular, "shadows": light.shadows,
        "table_size": scene.plan.table_size, "table_rgba": list(scene.plan.table_rgba),
        "rgb_file": names["rgb"], "depth_file": names["depth"],
        "segmentation_file": names["segmentation"],
        **{f"{k}_sha256": hashlib.sha256(v).hexdigest() for k, v in blobs.items()},
        # the scene's COCO entries, so that verify sees an edited or deleted annotation
        "annotations_sha256": annotation_digest(image, anns),
        "num_objects": len(scene.plan.objects), "num_annotations": len(anns),
    }
    t.physics, t.render, t.annotate, t.encode, t.write = t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4
    return {"index": index, "image": image, "annotations": anns, "scene": scene_row,
            "objects": object_rows}, t
