"""From one image: the input camera's viewpoint, the body pose Ψ_l and the 22 keypoints (ours).

Pipeline stage between preprocessing and reconstruction: :mod:`.viewpoint` (rotation
parametrisation), :mod:`.bank` (rendered training data), :mod:`.estimator` (the network and the
posed body), :mod:`.train` (its training), :mod:`.references` (retrieval and silhouette-fit
estimates scored beside it).
"""

from .estimator import PoseEstimate, PoseEstimator, posed_body
from .viewpoint import angle_between, viewpoint_rotation

__all__ = ["PoseEstimate", "PoseEstimator", "posed_body", "angle_between", "viewpoint_rotation"]
