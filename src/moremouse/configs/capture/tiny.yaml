# @package _global_
# Smoke test: a few small frames.
num_frames: 4
image_size: 64
frames_per_call: 4
preview:
  num_frames: 2
  tile_width: 64
