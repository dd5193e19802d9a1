"""The MoReMouse reconstruction network: a triplane large reconstruction model (LRM).

Pipeline (each stage a registry component, chosen by key in ``configs/model/*.yaml``)::

    images (B,H,W,3) in [0,1]
      -> encoder            kind "encoder":          "dinov2" | "vit_tiny" | "dino_vit" (TripoSR) -> tokens (B, L, C_img)
      (-> lift, optional: patch / pixel features back-projected through the input camera, lifting.py)
      -> triplane decoder   kind "triplane_decoder": "transformer"           -> triplanes (B, 3, C, H_t, W_t)
      -> field              kind "field":            "multihead_mlp"         points (B,N,3) -> density / features / deformation
      -> renderer           kind "volume_renderer":  "nerf" (stage 1) | "dmtet" (stage 2, explicit mesh) -> images dict

Typical use::

    from moremouse.models import MoReMouseNet
    net = MoReMouseNet.from_config(cfg.model)              # model/tiny.yaml or model/paper.yaml
    out = net(images, cameras)                             # cameras: Cameras of V views (or B of them)
    # a lifted model (model.lift != none, e.g. model/tiny.yaml) also needs its input camera:
    out = net(images, cameras, input_K=K_pre, input_t=t_in, input_R=R_in)
    out["rgb"]        # (B, V, H, W, 3) over the renderer's background
    out["embedding"]  # (B, V, H, W, E), absent when field.embedding_channels = 0
    out["opacity"]    # (B, V, H, W, 1)
    out["depth"]      # (B, V, H, W, 1) expected camera-z depth, 0 where empty
    out["distance"]   # (B, V, H, W, 1) expected distance along the unit ray
    out["normal"]     # (B, V, H, W, 3) world normals, only with normals=True
    out["triplanes"]  # (B, 3, C, H_t, W_t)

    # random-ray training: pixels (V, R, 2) or (B, V, R, 2) -> outputs (B, V, R, k)
    idx = torch.randint(0, H * W, (V, R))                  # also gathers the targets
    out = net(images, cameras, pixels=pixel_centers(idx, W))
    tri = net.encode(images); out = net.render(tri, cameras, normals=True, background="black")

Frames and units: the scene is the dense-view unit scene (millimetres / 180); the triplanes span
the cube [-radius, radius]³ (paper radius 0.87) and rays are sampled inside the sphere of that
radius. Training mode samples stratified (jittered) points; eval mode uses bin midpoints.
"""

from .activations import trunc_exp
from .encoders import Dinov2Encoder, ViTTinyEncoder
from .field import MultiHeadMLPField, sample_triplanes
from .nerf_renderer import NeRFRenderer
from .dmtet import DMTetRenderer
from .rays import composite_weights, pixel_centers, ray_sphere_intersect, sample_along_rays
from .reconstructor import MoReMouseNet
from .triplane_decoder import TriplaneTransformer
from .gaussian_head import GaussianHeadField
from .point_decoder import PointDecoder
from .triplane_gaussians import TriplaneGaussianRenderer
from .triposr import DinoViTEncoder, TripoSRTriplaneTransformer
from .triposr_renderer import TripoSRNeRFRenderer

__all__ = [
    "MoReMouseNet", "Dinov2Encoder", "ViTTinyEncoder", "TriplaneTransformer", "MultiHeadMLPField",
    "NeRFRenderer", "DMTetRenderer", "sample_triplanes", "trunc_exp", "ray_sphere_intersect", "sample_along_rays",
    "composite_weights", "pixel_centers", "DinoViTEncoder", "TripoSRTriplaneTransformer", "TripoSRNeRFRenderer",
    "GaussianHeadField", "PointDecoder", "TriplaneGaussianRenderer",
]
