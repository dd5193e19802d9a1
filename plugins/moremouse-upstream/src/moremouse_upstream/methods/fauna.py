"""``fauna3d``: 3D Fauna, "Learning the 3D Fauna of the Web" (Li et al. 2024), official code and weights.

Conventions (3DAnimals/3DAnimals ``config/test_fauna.yaml``, ``config/model/fauna.yaml``,
``visualization/visualize_results_fauna.py``): input 256² (``in_image_size``), masked on black
(``background_mode: none``); ``build_model(cfg.model)`` + ``load_model_state(torch.load(
results/fauna/pretrained_fauna/pretrained_fauna.pth))``; ``netBase(...)`` gives the category prior
shape, ``netInstance(image, prior_shape, epoch, total_iter, is_training=False)`` the posed mesh
(``shape.v_pos`` (B,N,3), ``shape.t_pos_idx``), the predicted camera ``w2c`` (B,4,4, OpenGL axes),
``mvp`` and the texture network. Fauna predicts its own viewpoint, so the mesh is placed through its
predicted ``w2c`` as its input camera (FoV 25°, ``cfg_render.fov``). Vertex colours: the texture
network queried at the deformed, un-articulated (canonical) vertices with the image features
(``texture_pred(points, feat=im_features)``), the call Fauna's renderer makes per pixel; this call was
read off the code and never run. CUDA: nvdiffrast and the visualisation asserts CUDA. Never run here.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import torch
from torch import Tensor

from moremouse.cameras import Cameras

from ..alignment import place, view_from_w2c
from ..availability import Package, Weights
from ..base import UpstreamMethod, find_file, import_repository, render_mesh, repository

FOV, SIZE = 25.0, 256
MARKER = "model/models/Fauna.py"  # the file that identifies a 3DAnimals clone
REPO = "git clone https://github.com/3DAnimals/3DAnimals; follow its INSTALL.md (pytorch3d, nvdiffrast, hydra); " \
       "set repo_dir=THE_CLONE"


class Fauna3DMethod(UpstreamMethod):
    """3D Fauna (pan-category articulated model, predicts its viewpoint) -> mesh; needs CUDA (never run here)."""

    key = "fauna3d"
    label = "3D Fauna"
    PACKAGES = (Package("nvdiffrast", REPO), Package("pytorch3d", REPO), Package("hydra", "pip install hydra-core"))
    NEEDS_CUDA = True
    FRACTION = 0.85  # ours: Fauna crops its training images to the object's box; no ratio in the test config
    BACKGROUND = (0.0, 0.0, 0.0)
    INPUT_SIZE = SIZE

    @classmethod
    def weight_paths(cls, repo_dir: Optional[str] = None, checkpoint: Optional[str] = None, **_: Any) -> List[tuple]:
        root, code = repository(repo_dir, "3DAnimals", MARKER, REPO)
        ck = Weights("checkpoint", "pretrained_fauna.pth",
                     "cd REPO/results/fauna && sh download_pretrained_fauna.sh")
        default = root / "results" / "fauna" / "pretrained_fauna" / "pretrained_fauna.pth"
        return [code, (ck, *find_file(checkpoint, default))]

    def __init__(self, repo_dir: Optional[str] = None, checkpoint: Optional[str] = None, device: str = "cuda") -> None:
        self.check_available(repo_dir=repo_dir, checkpoint=checkpoint)
        from hydra import compose, initialize_config_dir

        (_, code, _), (_, ck, _) = self.weight_paths(repo_dir=repo_dir, checkpoint=checkpoint)
        root = import_repository(code, MARKER)
        from model import build_model  # upstream

        with initialize_config_dir(config_dir=str(root / "config"), version_base=None):
            cfg = compose(config_name="test_fauna")
        self.device = torch.device(device)
        self.model = build_model(cfg.model)
        from moremouse.utils.checkpoint import load_torch_file

        cp = load_torch_file(ck, "3D Fauna checkpoint")  # weights_only: refuses pickled objects in one line
        self.epoch, self.total_iter = cp.get("epoch", 999), cp.get("total_iter", 999999)
        self.model.load_model_state(cp)
        self.model.to(self.device)
        self.model.set_eval()

    def _mesh(self, img: Tensor):
        """(S,S,3) black-background image -> posed vertices (N,3), faces (F,3), colours (N,3), w2c (4,4)."""
        x = img.permute(2, 0, 1)[None, None].to(self.device)  # (1,1,3,S,S)
        prior, _, _ = self.model.netBase(total_iter=self.total_iter, is_training=False, batch=[x],
                                         bank_enc=self.model.netInstance.netEncoder)
        shape, _, _, _, w2c, _, texture, feats, deform, _, _, _ = self.model.netInstance(
            x, prior, self.epoch, self.total_iter, is_training=False)
        canonical = prior.deform(deform) if deform is not None else prior
        colors = texture(canonical.v_pos, feat=feats)[0, :, :3]
        return shape.v_pos[0], shape.t_pos_idx[0], colors, w2c[0]

    @torch.no_grad()
    def predict(self, input_rgb: Tensor, input_mask: Tensor, cameras: Cameras,
                input_camera: Optional[Cameras] = None) -> Dict[str, Tensor]:
        input_camera = self.require_input_camera(self.key, input_camera)
        img, _, B = self.upstream_input(input_rgb, input_mask)
        v, f, c, w2c = self._mesh(img)
        return render_mesh(v, f, c, cameras, place(view_from_w2c(w2c, FOV, SIZE, opengl=True), B, input_camera))


__all__ = ["Fauna3DMethod"]
