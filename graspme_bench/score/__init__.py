"""Scoring: validate untrusted predictions, COCO AP, grasp-manifold IoU and distances, report."""
