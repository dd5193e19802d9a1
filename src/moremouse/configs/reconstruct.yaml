# moremouse-reconstruct: photos / a folder / a video of a mouse -> meshes, novel views (docs/reconstruct.md).
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: reconstruct
ckpt_path: null             # a moremouse-train checkpoint (e.g. RUN/stage2/checkpoints/last.ckpt); null = the released weights (moremouse.weights)
ckpt: null                  # deprecated alias of ckpt_path
input: null                 # an image, a folder of images (sorted by name) or a video file
pattern: null               # folder input: only the file names matching this glob, e.g. '*_orig.png'
stride: 1                   # folder / video: every stride-th frame
max_frames: null            # folder / video: at most this many frames
mask: null                  # null = the image's alpha, else the default segmenter below; a mask file,
                            # a folder of masks (matched by file stem), or a segmenter key (moremouse-list segmenter)
out: null                   # null = <hydra run dir>/reconstruct; rerunning into the same out resumes
device: cpu                 # cpu | cuda
turntable: false            # also write turntable.gif and turntable.mp4 per frame
progress: true              # tqdm progress bar over frames
segmenter:
  image: grabcut            # default for one image or a folder (GrabCut seeded by the dark-animal-on-light-floor prior)
  video: median_background  # default for a video (one fixed camera): median background subtraction
  options: {}               # keyword arguments of the segmenter that runs, e.g. +segmenter.options.box=[x0,y0,x1,y1] for grabcut
preprocess:
  input_fraction: null      # null = the checkpoint run's data.sample.input_fraction (RUN/config.yaml), else 0.75
  input_size: null          # [H, W]; null = the run's data.sample.input_size, else the encoder's image_size²
  mask_input: true          # composite the photo over the training background with the mask (training inputs are renders on white)
camera:                     # the input camera (scene frame: z up, animal at the origin facing -y; 1 unit = 180 mm)
  elevation_deg: 20.0       # uncalibrated photo: camera on the dense-view sphere at this elevation ...
  azimuth_deg: 0.0          # ... and azimuth (0 = on +x, the animal's left side), looking at the origin
  radius: 2.22              # dense-view sphere radius
  fov_deg: 29.86            # dense-view field of view (focal: fov)
  focal: extent             # extent: the mask extent is object_extent units at the sphere (the training zoom) | fov: the render pinhole
  object_extent: 0.8        # median bounding extent of the training inputs, scene units (tail included)
  calibration: null         # a cameras.json (capture layout or DANNCE) for a calibrated rig ...
  view: null                # ... and the camera's name in it
  subject_height_mm: 30.0   # calibrated, placement height: the animal's centre is on the mask-centroid ray at this height above z = 0
  viewpoint: estimate       # estimate: the camera's direction in the animal's frame comes from the pose estimator (pose.estimator) | given: as configured above (sphere elevation/azimuth, or the rig's axes)
  placement: floor          # calibrated + estimate: floor = the estimated body's lowest point on z = 0 | height = subject_height_mm
pose:
  estimator: null           # a moremouse-train-pose checkpoint (RUN/pose_estimator.pt); null = the released one (moremouse.weights)
  keypoints: true           # write the 22 keypoints (keypoints.csv / .png per frame; keypoints.csv, _dannce.mat, .slp per run)
mesh:
  resolution: 128           # marching-cubes lattice per axis (ours; the paper's DMTet isosurface is 256³)
  coarse: 48                # coarse-to-fine pre-pass lattice (null = query every fine sample)
  level: 10.0               # density σ of the surface (per scene unit; σ = 10 over 12.5 mm absorbs half the light)
  bound: null               # cube half-size; null = the renderer's sampling radius (0.87)
  chunk: 65536              # points per field call
  dmtet_resolution: null    # DMTet checkpoints: tet-grid resolution of the export (null = the renderer's)
views:
  resolution: 256           # views.png tile size (front, back, left, right x RGB, embedding, normals)
  pad: 2
  turntable_frames: 36
  turntable_elevation_deg: 15.0
  turntable_fps: 12
  turntable_resolution: 256
