"""AGAM: the animatable Gaussian mouse avatar (paper Sec. "Gaussian Mouse Avatar").

For a pose Ψ = {Ψ_l, Ψ_g} (batch B):

1. Ψ_g = 0: the body's skinning transforms A (B,J,4,4) of Ψ_l; per Gaussian the blended transform
   T_n = Σ_j w̄_nj A_j with its texel's interpolated weights w̄ (this is D_Ψl).
2. The posed position map μ_Ψl = D_Ψl(μ0) (paper eq. 2), scattered into a U×U map and normalised by
   the rest mesh's centre and extent, is the input of a set of StyleUNets.
3. They predict the maps Δμ, colour c, opacity o, rotation q and scale s; μ' = D_Ψl(μ0 + Δμ)
   (paper), each Gaussian's rotation is its predicted quaternion composed with its texel's blended
   LBS rotation (orthonormalised by SVD), then Ψ_g (s·R(r)·x + t) places the avatar into the
   capture's world frame (scales × s).
4. :meth:`render` splats RGB and the geodesic-embedding channels with the project's Gaussian
   splatter (``splatter`` key ``gaussians``: torch on CPU, gsplat on CUDA when installed).

Ours (not given by the paper): the activations (Δμ in mm = raw · ``offset_scale_mm``; c, o
sigmoids around their initial values; s = exp(raw) · init_scale · (mm per texel), thinner along
the rest face normal; q normalised around identity, applied after the rest-normal alignment), the optional learnable per-texel bias maps (``texel_bias``) added to the network
outputs, and which maps share a StyleUNet (``networks``).
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..body.base import PoseParams
from ..errors import ConfigError
from ..geometry.rotations import axis_angle_to_matrix, matrix_to_quat, orthonormalise, quat_mul, quat_z_to
from ..registry import build_from_cfg
from ..utils.config import plain_dict
from ..utils.images import background_color
from .styleunet import StyleUNet
from .uv_layout import UVLayout, build_uv_layout

#: channels of each predicted map
MAP_CHANNELS = {"offset": 3, "color": 3, "opacity": 1, "rotation": 4, "scale": 3}
DEFAULT_NETWORKS = {"geometry": ["offset", "opacity", "rotation", "scale"], "appearance": ["color"]}


def _logit(p: float) -> float:
    p = min(max(float(p), 1e-4), 1 - 1e-4)
    return float(torch.logit(torch.tensor(p)))


class AGAMAvatar(nn.Module):
    """UV-space Gaussian avatar over an articulated body model.

    Args:
        body: body registry config ``{name: ..., ...}`` (the capture's body model).
        uv_resolution: U, the maps are U×U (one Gaussian per valid texel + one per uncovered face).
        networks: ``{network name: [map names]}``; every map of :data:`MAP_CHANNELS` exactly once.
        base_channels, depth, style_dim, max_channels: StyleUNet sizes.
        pose_code: condition the StyleUNets' style on the flattened local pose θ too (else a constant).
        embedding: render the body's geodesic-embedding colours as extra channels.
        texel_bias: learnable per-texel bias maps added to the network outputs (ours); bias_gain multiplies
            them (with Adam: that many times the learning rate on these maps).
        offset_scale_mm, init_opacity, init_scale, init_thickness, init_color: activations / initial
            values (ours): Gaussians start as surfels init_scale texels wide, init_thickness of that
            along the rest face normal.
        init_texture: start the colours from a texture sampled at each Gaussian's UV: true = the body's
            texture, a name of :data:`~moremouse.body.texture.MAMMAL_UV_TEXTURES` (``real``) or an image
            path (read by :func:`~moremouse.body.texture.load_uv_texture`), false/null = init_color grey.
        background: RGB behind the avatar; splatter: splatter registry config.
        init_size: the length ``init_scale`` multiplies: ``texel`` (the mm one texel spans on its face) or
            ``knn`` (the mean rest-pose distance to the 3 nearest other Gaussians, as 3DGS initialises its
            scales: adapts to uneven UV charts and to the per-face extras; ours).
        supersample: render at this many times the camera resolution per axis and average each
            s×s block (a box-filter antialias; ours, 1 = off).
    """

    def __init__(self, body: Any, uv_resolution: int = 128, networks: Optional[Dict[str, Sequence[str]]] = None,
                 base_channels: int = 16, depth: int = 3, style_dim: int = 32, max_channels: int = 256,
                 pose_code: bool = False, embedding: bool = True, texel_bias: bool = True, bias_gain: float = 1.0,
                 offset_scale_mm: float = 1.0, init_opacity: float = 0.9, init_scale: float = 1.0,
                 init_thickness: float = 0.2, init_color: float = 0.5, init_texture: Any = False,
                 background: Sequence[float] = (0.86, 0.86, 0.87), splatter: Optional[Any] = None,
                 init_size: str = "texel", supersample: int = 1) -> None:
        super().__init__()
        self.body_cfg = plain_dict(body)
        self.body = build_from_cfg("body", self.body_cfg)
        self.networks_cfg = {k: list(v) for k, v in (plain_dict(networks) or DEFAULT_NETWORKS).items()}
        named = [m for ms in self.networks_cfg.values() for m in ms]
        if sorted(named) != sorted(MAP_CHANNELS):
            raise ConfigError(f"avatar.networks must name each map {sorted(MAP_CHANNELS)} exactly once, got {named}")
        emb = None
        if embedding:
            from ..embedding.api import vertex_embedding_colors

            emb = vertex_embedding_colors(self.body)
        self.layout: UVLayout = build_uv_layout(self.body.rest_vertices, self.body.faces, self.body.uvs,
                                                self.body.uv_faces, self.body.skin_weights, uv_resolution, emb)
        for name, t in self.layout.tensors().items():  # derived from the body: recomputed, not saved
            self.register_buffer(f"uv_{name}", t, persistent=False)
        self.U = int(uv_resolution)
        rest = self.body.rest_vertices
        self.register_buffer("pos_center", rest.mean(0), persistent=False)
        self.register_buffer("pos_extent", (rest - rest.mean(0)).abs().max().clamp_min(1e-6), persistent=False)
        J = self.body.num_joints
        self.nets = nn.ModuleDict({
            k: StyleUNet(3, sum(MAP_CHANNELS[m] for m in ms), base_channels, depth, style_dim, max_channels,
                         pose_dim=3 * J if pose_code else 0) for k, ms in self.networks_cfg.items()})
        self.pose_code = bool(pose_code)
        self.bias = nn.Parameter(torch.zeros(1, sum(MAP_CHANNELS.values()), self.U, self.U)) if texel_bias else None
        self.bias_gain = float(bias_gain)
        self.offset_scale_mm = float(offset_scale_mm)
        self.opacity_logit0 = _logit(init_opacity)
        # surfels (ours): in-plane size init_scale texels, normal axis init_thickness of that, +z along the
        # rest face normal (composed under the LBS rotation)
        if init_size not in ("texel", "knn"):
            raise ConfigError(f"avatar.init_size must be 'texel' or 'knn', got {init_size!r}")
        base = self.uv_texel_mm if init_size == "texel" else knn_spacing(self.uv_mu0)
        size = base.clamp_min(1e-4)[:, None] * float(init_scale)
        self.register_buffer("log_scale0", (size * torch.tensor([1.0, 1.0, float(init_thickness)])).log(),
                             persistent=False)
        self.register_buffer("quat_rest", self._rest_normal_quats(), persistent=False)
        self.register_buffer("color_logit0", self._initial_colors(init_texture, init_color), persistent=False)
        self.background = list(background_color(background))
        self.splatter = build_from_cfg("splatter", plain_dict(splatter) or {"name": "gaussians"})
        if int(supersample) < 1:
            raise ConfigError(f"avatar.supersample must be an integer >= 1, got {supersample}")
        self.supersample = int(supersample)

    def _rest_normal_quats(self) -> Tensor:
        """(N,4) wxyz rotations taking +z onto each Gaussian's rest face normal."""
        p = self.body.rest_vertices[self.body.faces[self.layout.face_id]]
        n = F.normalize(torch.linalg.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), dim=-1)
        n = torch.where(torch.isfinite(n).all(-1, keepdim=True) & (n.norm(dim=-1, keepdim=True) > 0.5), n,
                        torch.tensor([0.0, 0.0, 1.0]))
        return quat_z_to(n)

    def _initial_colors(self, init_texture: Any, init_color: float) -> Tensor:
        """(N,3) colour logits: a texture (the body's, or ``init_texture`` by name / path) at each
        Gaussian's UV, or a constant grey."""
        n = self.layout.num_gaussians
        if init_texture in (None, False, "", "null", "none"):
            return torch.full((n, 3), _logit(init_color))
        from ..render.mesh.interp import sample_texture

        if init_texture is True:
            tex = self.body.texture.float()
        else:
            from ..body.texture import load_uv_texture

            tex = torch.from_numpy(load_uv_texture(str(init_texture))).float()
        rgb = sample_texture(tex, self.gaussian_uvs()).clamp(1e-3, 1 - 1e-3)
        return torch.logit(rgb)

    def gaussian_uvs(self) -> Tensor:
        """(N,2) texture coordinates (v up) of every Gaussian (its face's UVs at its barycentrics)."""
        return torch.einsum("nk,nkc->nc", self.layout.bary, self.body.uvs[self.body.uv_faces[self.layout.face_id]])

    @property
    def num_gaussians(self) -> int:
        return self.layout.num_gaussians

    # -- posing ---------------------------------------------------------------------------------
    def texel_transforms(self, pose: PoseParams) -> Tensor:
        """(B,N,3,4) blended LBS transforms D_Ψl of every Gaussian (Ψ_g = 0)."""
        A = self.body(pose.local()).transforms  # (B,J,4,4)
        return torch.einsum("nj,bjrc->bnrc", self.uv_weights, A[:, :, :3, :])

    @staticmethod
    def deform(T: Tensor, points: Tensor) -> Tensor:
        """D_Ψl: (B,N,3,4) transforms on (N,3) or (B,N,3) points -> (B,N,3)."""
        if points.dim() == 2:
            points = points.expand(T.shape[0], -1, -1)
        return (T[..., :3] @ points.unsqueeze(-1)).squeeze(-1) + T[..., 3]

    def position_map(self, mu: Tensor) -> Tensor:
        """(B,N,3) posed positions (mm) -> (B,3,U,U) normalised network input (zeros outside the atlas)."""
        return self.layout_scatter((mu - self.pos_center) / self.pos_extent)

    def layout_scatter(self, values: Tensor) -> Tensor:
        return self._layout().scatter(values)

    def _layout(self) -> UVLayout:
        """The layout with this module's (device-moved) buffers."""
        return UVLayout(self.U, **{n: getattr(self, f"uv_{n}") for n in self.layout.tensors()})

    def predict_maps(self, pos_map: Tensor, pose: PoseParams) -> Dict[str, Tensor]:
        """(B,3,U,U) position map -> {map name: (B,C,U,U)} raw maps (network output + texel bias)."""
        code = (pose.theta - self.body.rest_theta).flatten(1) if self.pose_code else None
        chunks = {}
        for key, names in self.networks_cfg.items():
            out = self.nets[key](pos_map, code)
            for name, part in zip(names, out.split([MAP_CHANNELS[m] for m in names], 1)):
                chunks[name] = part
        if self.bias is not None:
            split = (self.bias * self.bias_gain).split(list(MAP_CHANNELS.values()), 1)
            chunks = {name: chunks[name] + b for name, b in zip(MAP_CHANNELS, split)}
        return {name: chunks[name] for name in MAP_CHANNELS}

    def forward(self, pose: PoseParams) -> Dict[str, Any]:
        """Ψ (batch B) -> Gaussians in the world frame (mm) and the predicted maps.

        Returns:
            means (B,N,3), quats (B,N,4) wxyz, scales (B,N,3), opacities (B,N), colors (B,N,3),
            embedding (B,N,E), offsets (B,N,3) Δμ (mm), maps {name: (B,C,U,U)}, valid (U,U) bool.
        """
        T = self.texel_transforms(pose)
        mu_l = self.deform(T, self.uv_mu0)  # μ_Ψl = D_Ψl(μ0)
        maps = self.predict_maps(self.position_map(mu_l), pose)
        lay = self._layout()
        g = {k: lay.gather(v) for k, v in maps.items()}  # (B,N,C) each
        offsets = g["offset"] * self.offset_scale_mm
        mu = self.deform(T, self.uv_mu0 + offsets)  # μ' = D_Ψl(μ0 + Δμ)
        with torch.no_grad():
            R_g = axis_angle_to_matrix(pose.rotation)  # (B,3,3)
            base = matrix_to_quat(R_g[:, None] @ orthonormalise(T[..., :3].detach()))  # (B,N,4)
        ident = torch.tensor([1.0, 0.0, 0.0, 0.0], device=mu.device, dtype=mu.dtype)
        quats = quat_mul(base, quat_mul(F.normalize(g["rotation"] + ident, dim=-1), self.quat_rest))
        s = pose.scale.reshape(-1, 1, 1)
        means = s * torch.einsum("bij,bnj->bni", R_g, mu) + pose.translation[:, None, :]
        scales = torch.exp(g["scale"] + self.log_scale0[None]) * s
        B = means.shape[0]
        return {"means": means, "quats": quats, "scales": scales,
                "opacities": torch.sigmoid(g["opacity"][..., 0] + self.opacity_logit0),
                "colors": torch.sigmoid(g["color"] + self.color_logit0),
                "embedding": self.uv_embedding.expand(B, -1, -1), "offsets": offsets, "maps": maps,
                "valid": self.uv_valid}

    # -- rendering ------------------------------------------------------------------------------
    def splat(self, gauss: Dict[str, Any], index: int, cameras) -> Dict[str, Tensor]:
        """Splat the Gaussians of pose ``index`` of :meth:`forward`'s output into every view of ``cameras``.

        Returns: rgb (V,H,W,3) over the background, mask (V,H,W,1), embedding (V,H,W,E) over black,
        depth (V,H,W,1) (expected depth, 0 where empty)."""
        E = gauss["embedding"].shape[-1]
        colors = torch.cat([gauss["colors"][index], gauss["embedding"][index]], -1)
        bg = torch.tensor(self.background + [0.0] * E, dtype=colors.dtype, device=colors.device)
        k = self.supersample
        cams = cameras.to(colors.device)
        out = self.splatter(gauss["means"][index], gauss["quats"][index], gauss["scales"][index],
                            gauss["opacities"][index], colors,
                            cams if k == 1 else cams.resized(cams.width * k, cams.height * k), backgrounds=bg)
        if k > 1:  # box filter: every output pixel is the mean of its k×k samples
            pool = lambda x: F.avg_pool2d(x.permute(0, 3, 1, 2), k).permute(0, 2, 3, 1)  # noqa: E731
            alpha = pool(out["alpha"])
            out = {"colors": pool(out["colors"]), "alpha": alpha,
                   "depth": pool(out["depth"] * out["alpha"]) / alpha.clamp_min(1e-10)}
        res = {"rgb": out["colors"][..., :3], "mask": out["alpha"], "depth": out["depth"]}
        if E:
            res["embedding"] = out["colors"][..., 3:]
        return res

    def render(self, pose: PoseParams, cameras) -> Dict[str, Tensor]:
        """Render ``pose`` (batch 1: every view of ``cameras``; batch V = len(cameras): view i in pose i).

        Returns: rgb (V,H,W,3), mask (V,H,W,1), embedding (V,H,W,E) (when the avatar has one), depth (V,H,W,1)."""
        gauss = self(pose)
        if pose.batch_size == 1:
            return self.splat(gauss, 0, cameras)
        if pose.batch_size != len(cameras):
            raise ValueError(f"render: {pose.batch_size} poses for {len(cameras)} cameras (need 1 or one per camera)")
        views = [self.splat(gauss, i, cameras[i:i + 1]) for i in range(pose.batch_size)]
        return {k: torch.cat([v[k] for v in views]) for k in views[0]}


def knn_spacing(points: Tensor, k: int = 3) -> Tensor:
    """(N,3) -> (N,) mean distance of each point to its ``k`` nearest other points (0 for N <= 1)."""
    from scipy.spatial import cKDTree

    n = points.shape[0]
    if n <= 1:
        return points.new_zeros(n)
    p = points.detach().double().cpu().numpy()
    d, _ = cKDTree(p).query(p, k=min(k, n - 1) + 1)  # the first neighbour is the point itself
    return torch.from_numpy(d[:, 1:].mean(1)).to(points.dtype)


def build_avatar(cfg: Any, body: Any) -> AGAMAvatar:
    """``avatar`` config node (options of :class:`AGAMAvatar` except ``body``) + the body config."""
    opts = {k: v for k, v in plain_dict(cfg).items() if k != "loss"}
    unknown = sorted(set(opts) - set(AGAMAvatar.__init__.__code__.co_varnames[2:AGAMAvatar.__init__.__code__.co_argcount]))
    if unknown:
        raise ConfigError(f"avatar: unknown option(s) {', '.join(unknown)}")
    return AGAMAvatar(body=body, **opts)


__all__ = ["AGAMAvatar", "DEFAULT_NETWORKS", "MAP_CHANNELS", "build_avatar", "knn_spacing"]
