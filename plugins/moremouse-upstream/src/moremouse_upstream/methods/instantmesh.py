"""``instantmesh``: InstantMesh (Xu et al. 2024), official code and weights.

Conventions (TencentARC/InstantMesh ``run.py``, ``configs/instant-mesh-large.yaml``,
``src/utils/camera_util.py``): the input (background removed, ``resize_foreground(image, 0.85)``)
goes through Zero123++ v1.2 (``sudo-ai/zero123plus-v1.2``, ``custom_pipeline="zero123plus"``,
Euler-ancestral scheduler with trailing spacing, the white-background UNet
``ckpts/diffusion_pytorch_model.bin``, 75 steps) to 6 views (320² tiles of a 960×640 grid) at
azimuths 30..330° relative to the input and absolute elevations 20° / -10°; the reconstruction model
(``ckpts/instant_mesh_large.ckpt``, keys under ``lrm_generator.``) turns them into triplanes and
FlexiCubes extracts a mesh with vertex colours (``extract_mesh``). Frame: z up, the input view at
azimuth 0 (+x), camera radius 4.0 (``get_zero123plus_input_cameras(radius=4.0 * scale)``, scale 1),
FoV 30°. Zero123++ v1.2 generates at absolute elevations, so its frame is gravity aligned and the input
view's own elevation is implicit: the adapter places the input camera at ``input_elevation_deg``
(default None: the input camera's elevation above the scene's xy plane, ours). CUDA: FlexiCubes and
the renderer use nvdiffrast. Never run here (no package, weights, GPU).
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional

import torch
from torch import Tensor

from moremouse.cameras import Cameras

from ..alignment import look_at_view, place
from ..availability import Package, Weights, first_existing
from ..base import UpstreamMethod, find_file, import_repository, render_mesh, repository
from ..canonical import input_elevation

RADIUS, FOV, SIZE = 4.0, 30.0, 320
MARKER = "src/models/lrm_mesh.py"  # the file that identifies an InstantMesh clone
REPO = "git clone https://github.com/TencentARC/InstantMesh; pip install -r requirements.txt (diffusers, " \
       "nvdiffrast, xatlas); set repo_dir=THE_CLONE"


def instantmesh_view(elevation_rad: float):
    """InstantMesh's input camera at azimuth 0 and ``elevation_rad`` (z up, looking at the origin)."""
    pos = (RADIUS * math.cos(elevation_rad), 0.0, RADIUS * math.sin(elevation_rad))
    return look_at_view(pos, (0.0, 0.0, 1.0), FOV, SIZE)


class InstantMeshMethod(UpstreamMethod):
    """InstantMesh (Zero123++ v1.2 views + FlexiCubes LRM) -> mesh with vertex colours; needs CUDA (never run here)."""

    key = "instantmesh"
    label = "InstantMesh"
    PACKAGES = (Package("diffusers", "pip install diffusers"), Package("nvdiffrast", REPO),
                Package("omegaconf", "pip install omegaconf"))
    NEEDS_CUDA = True
    FRACTION = 0.85
    BACKGROUND = (1.0, 1.0, 1.0)
    INPUT_SIZE = SIZE

    @classmethod
    def weight_paths(cls, repo_dir: Optional[str] = None, zero123plus: Optional[str] = None, **_: Any) -> List[tuple]:
        root, code = repository(repo_dir, "InstantMesh", MARKER, REPO)
        rec = Weights("repo_dir", "ckpts/instant_mesh_large.ckpt",
                      "huggingface-cli download TencentARC/InstantMesh instant_mesh_large.ckpt --local-dir REPO/ckpts")
        unet = Weights("repo_dir", "ckpts/diffusion_pytorch_model.bin",
                       "huggingface-cli download TencentARC/InstantMesh diffusion_pytorch_model.bin --local-dir REPO/ckpts")
        z = Weights("zero123plus", "Zero123++ v1.2 diffusers folder (model_index.json)",
                    "huggingface-cli download sudo-ai/zero123plus-v1.2 --local-dir DIR")
        return [code,
                (rec, first_existing([root / "ckpts" / "instant_mesh_large.ckpt"]), str(root / "ckpts")),
                (unet, first_existing([root / "ckpts" / "diffusion_pytorch_model.bin"]), str(root / "ckpts")),
                (z, *find_file(zero123plus, root / "zero123plus-v1.2", "sudo-ai/zero123plus-v1.2", "model_index.json"))]

    def __init__(self, repo_dir: Optional[str] = None, zero123plus: Optional[str] = None, steps: int = 75,
                 seed: int = 42, input_elevation_deg: Optional[float] = None, device: str = "cuda") -> None:
        self.check_available(repo_dir=repo_dir, zero123plus=zero123plus)
        from diffusers import DiffusionPipeline, EulerAncestralDiscreteScheduler
        from omegaconf import OmegaConf

        from moremouse.utils.checkpoint import load_torch_file

        (_, code, _), (_, rec, _), (_, unet, _), (_, z, _) = self.weight_paths(repo_dir=repo_dir, zero123plus=zero123plus)
        root = import_repository(code, MARKER)  # InstantMesh's modules are imported as ``src.*`` from its root
        from src.utils.camera_util import get_zero123plus_input_cameras  # upstream
        from src.utils.train_util import instantiate_from_config  # upstream

        self.device = torch.device(device)
        cfg = OmegaConf.load(str(root / "configs" / "instant-mesh-large.yaml"))
        pipe = DiffusionPipeline.from_pretrained(str(z.parent), custom_pipeline=str(root / "zero123plus"),
                                                 torch_dtype=torch.float16, local_files_only=True)
        pipe.scheduler = EulerAncestralDiscreteScheduler.from_config(pipe.scheduler.config, timestep_spacing="trailing")
        pipe.unet.load_state_dict(load_torch_file(unet, "InstantMesh white-background UNet"), strict=True)
        self.pipe = pipe.to(self.device)
        model = instantiate_from_config(cfg.model_config)
        state = load_torch_file(rec, "InstantMesh reconstruction checkpoint")["state_dict"]
        model.load_state_dict({k[14:]: v for k, v in state.items() if k.startswith("lrm_generator.")}, strict=True)
        self.model = model.to(self.device)
        self.model.init_flexicubes_geometry(self.device, fovy=FOV)
        self.model.eval()
        self.infer_config = dict(cfg.infer_config)
        self.input_cameras = get_zero123plus_input_cameras(batch_size=1, radius=RADIUS).to(self.device)
        self.steps, self.seed, self.elevation = int(steps), int(seed), input_elevation_deg

    def _mesh(self, img: Tensor):
        """(S,S,3) white-background image -> vertices (N,3), faces (F,3), colours (N,3) in InstantMesh's frame."""
        import numpy as np
        from einops import rearrange
        from PIL import Image

        torch.manual_seed(self.seed)
        pil = Image.fromarray((img.clamp(0, 1).numpy() * 255).round().astype("uint8"))
        grid = self.pipe(pil, num_inference_steps=self.steps).images[0]
        views = torch.from_numpy(np.asarray(grid, dtype=np.float32) / 255.0).permute(2, 0, 1)
        views = rearrange(views, "c (n h) (m w) -> (n m) c h w", n=3, m=2)[None].to(self.device)
        planes = self.model.forward_planes(views, self.input_cameras)
        v, f, c = self.model.extract_mesh(planes, use_texture_map=False, **self.infer_config)
        return torch.as_tensor(v), torch.as_tensor(f), torch.as_tensor(c).float() / 255.0

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        input_camera = self.require_input_camera(self.key, input_camera)
        img, _, B = self.upstream_input(input_rgb, input_mask)
        v, f, c = self._mesh(img)
        el = input_elevation(input_camera) if self.elevation is None else math.radians(self.elevation)
        return render_mesh(v, f, c, cameras, place(instantmesh_view(el), B, input_camera))


__all__ = ["InstantMeshMethod", "instantmesh_view"]
