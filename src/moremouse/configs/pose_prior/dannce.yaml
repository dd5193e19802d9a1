# Real poses: Ψ fitted to the 81 hand-labelled 3D frames of DANNCE markerless_mouse_1 (docs/real_poses.md).
# Needs the real asset real/markerless_mouse_1/labels.npz; the fit is made for the run's body (default
# body=procedural) on first use and cached in ${MOREMOUSE_CACHE:-~/.cache/moremouse}/fits.
# Split by video frame as the paper splits the sequence: the dense-view train frames (first third of
# the pose sequence) come from frames 0-5999 (40 labelled), the eval frames (last third) from
# 12000-17999 (15); 6000-11999 (26) fill the unused middle third. Use each labelled frame once with
#   data.generation.train.max_frames=40 data.generation.eval.max_frames=15
name: dannce
version: 2     # the fit's version (moremouse.body.dannce_poses.FIT_VERSION): in the dataset's folder hash
fit: {}        # KeypointFitOptions overrides (moremouse.body.fit_keypoints), e.g. {pose_weight: 1.0}; part of the cache key
assets: null   # folder holding real/ (null: $MOREMOUSE_ASSETS or ../shared/assets)
