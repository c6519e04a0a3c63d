"""The reference baseline: torchvision's Mask R-CNN with a keypoint head (the paper's GraspME
model), trained from scratch. Configs: configs.toml (the paper's Table I). Needs the
`[baseline]` extra (torch, torchvision); the config code works without it."""
