# @package _global_
# Paper scale: 18000 frames of 1152x1024 at 100 fps (markerless_mouse_1 length and resolution).
num_frames: 18000
fps: 100
image_size: null
frames_per_call: 1
renderer:
  soft_silhouette: true
preview:
  num_frames: 6
  tile_width: 192
