# Mid-Air only, RGB input, OR-SLZNet: the same data, resolution, loss and epochs as
# compare_midair_or_fusion.yaml with the depth cues taken away; one side of the Mid-Air RGB
# OR-SLZNet vs SEG-SLZNet comparison in docs/results.md (the other: compare_midair_seg_rgb.yaml).
#   safeland train configs/compare_midair_or_rgb.yaml
base: compare_midair_or_fusion.yaml
out_dir: runs/cmp/midair_or_rgb
model:
  kwargs: {mode: rgb, rgb_encoder: lite0, pretrained: true, head_stride: 8}
