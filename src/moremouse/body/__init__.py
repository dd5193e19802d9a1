"""Articulated mouse body models (MAMMAL, procedural, Google) and the synthetic pose prior."""

from .base import BodyModel, BodyOutput, PoseParams, apply_global
from .lbs import forward_kinematics, lbs, make_transform, rigid_inverse, skin_vertices, skinning_transforms, tree_levels
from .articulated import ArticulatedBody
from .keypoints import MOUSE22_BONES, MOUSE22_NAMES
from .texture import fur_texture, fur_texture_for
from .procedural import ProceduralMouse
from .mammal import MammalMouse
from .google import GoogleMouse

__all__ = ["BodyModel", "BodyOutput", "PoseParams", "apply_global", "forward_kinematics",
           "lbs", "make_transform", "rigid_inverse", "skin_vertices", "skinning_transforms",
           "tree_levels", "ArticulatedBody", "MOUSE22_BONES", "MOUSE22_NAMES", "fur_texture", "fur_texture_for",
           "ProceduralMouse", "MammalMouse", "GoogleMouse"]
from .pose_prior import SyntheticPosePrior, time_split  # noqa: E402

__all__ += ["SyntheticPosePrior", "time_split"]
from .fit_mesh import MeshFitOptions, fit_body_to_mesh  # noqa: E402

__all__ += ["MeshFitOptions", "fit_body_to_mesh"]
