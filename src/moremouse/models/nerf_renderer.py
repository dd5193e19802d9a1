"""Triplane NeRF volume renderer (registry kind ``volume_renderer``, key ``nerf``).

Outputs (channel-last, leading dims (B, V, H, W) for full images or (B, V, R) for a pixel batch):
    rgb (…,3) composited over the background; embedding (…,E) (key absent when E = 0), composited
    over the same background when E = 3 and over 0 otherwise; opacity (…,1) = Σ w;
    depth (…,1) = Σ w·z, the expected *camera-z* depth (0 where empty: not divided by opacity, so
    it matches z-buffer depth maps inside the mask); distance (…,1) = Σ w·t, the same along the
    unit ray; normal (…,3) (only when normals are requested) = Σ w·n with n = -∇σ_raw/|∇σ_raw| by
    autograd, in world coordinates, not renormalised (background 0).

Empty-space skipping and early ray termination (``occupancy``; a speed option, not in the paper,
on by default): renders without autograd build a per-scene occupancy grid from the field's
density (:mod:`moremouse.models.occupancy`; the grid of a feed-forward model belongs to its
input, so it is rebuilt at every call and never goes stale), query the field only at samples in
occupied cells, and march each ray in rounds of :data:`MARCH_STEP`, then twice as many, … occupied
samples until its transmittance falls below ``termination``. Skipped samples count as σ = 0, so
the image differs from the dense render only by the dropped optical depth: σ <
``occupancy_threshold`` in empty cells (at most ``occupancy_threshold``·2·radius along a ray,
plus any density finer than the grid that its corners miss) and ``termination`` of transmittance
behind a stopped ray. Measured on the 48 held-out scenes of the trained tiny model (3 views of
128², 32 samples): PSNR of the RGB against the dense render ≥ 85 dB (target: 40 dB), opacity
within 0.006, about 3.5× faster on the CPU (``benchmarks/bench_nerf_render.py``).
Renders with autograd (training steps) are always dense, so training is unchanged; set
``occupancy: false`` for the paper's dense renderer everywhere. On the CPU they run in blocks of
:data:`GRAD_BLOCK` samples (same result, a speed measure only).
"""

from __future__ import annotations

import contextlib
import math
from typing import Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from ..cameras import Cameras
from ..registry import register
from ..utils.images import BackgroundSpec, background_color
from .activations import density_activation as get_density_activation
from .field import NO_GRAD_BLOCK
from .occupancy import build_occupancy, lookup_cells
from .rays import composite_weights, ray_sphere_intersect, sample_along_rays

CameraBatch = Union[Cameras, Sequence[Cameras]]
#: occupied samples per ray evaluated per marching round of the skipping path
MARCH_STEP = 4
#: factor by which the round grows each time (rays still live after a round tend to cross faint
#: matter, not to stop soon; fewer, larger rounds cost less bookkeeping)
MARCH_GROWTH = 2
#: a render builds an occupancy grid only when its (G+1)³ corner queries are at most this share
#: of the render's own samples per scene (a small render is cheaper dense)
GRID_BUDGET = 0.5
#: samples (all batch elements together) per block of rays when a dense render runs with autograd
#: on the CPU: each block's field query and compositing and, in backward, their gradients work on
#: cache-sized tensors. One pass over a whole chunk (8192 rays × 128 samples × 64 channels: 256 MB
#: per activation) spent most of its time on memory traffic and on page faults of its fresh large
#: buffers (more system than user time). The result is that of one pass up to float rounding (a
#: ray's samples stay in one block; only sums over rays, the weight gradients, are split);
#: forward + backward 2.5-3× faster (``benchmarks/bench_nerf_render.py``, docs/benchmarks.md)
GRAD_BLOCK = NO_GRAD_BLOCK


def background_tensor(background: Optional[BackgroundSpec], default: Tuple[float, float, float],
                      dtype: torch.dtype, device: torch.device) -> Tensor:
    """A render call's background (None: the renderer's ``default`` RGB triple; else any
    :func:`~moremouse.utils.images.background_color` setting) -> (3,) tensor."""
    return torch.tensor(background_color(default if background is None else background), dtype=dtype, device=device)


def composite_background(out: Dict[str, Tensor], bg: Tensor) -> Dict[str, Tensor]:
    """Composite premultiplied ``out["features"]`` (..., k) over the background ``bg`` (3,) with
    ``out["opacity"]`` (..., 1), in place: ``features`` is replaced by ``rgb`` (..., 3) and, for
    k > 3, ``embedding`` (..., k-3) (a 3-channel embedding over ``bg``, any other over zero)."""
    opacity = out["opacity"]
    feats = out.pop("features")
    out["rgb"] = feats[..., :3] + (1 - opacity) * bg
    if feats.shape[-1] > 3:
        emb_bg = bg if feats.shape[-1] == 6 else torch.zeros_like(bg[:1])
        out["embedding"] = feats[..., 3:] + (1 - opacity) * emb_bg
    return out


def batch_cameras_pixels(cameras: CameraBatch, b: int,
                         pixels: Optional[Tensor]) -> Tuple[List[Cameras], int, Optional[Tensor]]:
    """A renderer's ``cameras`` (one ``Cameras`` of V views or B of them) and ``pixels`` (None,
    (V,R,2) or (B,V,R,2)) for B scenes -> (B ``Cameras``, V, pixels None or (B,V,R,2))."""
    cams = _per_batch(cameras, b)
    v = len(cams[0])
    if pixels is not None and pixels.dim() == 3:
        pixels = pixels.unsqueeze(0).expand(b, -1, -1, -1)
    if pixels is not None and (pixels.dim() != 4 or pixels.shape[:2] != (b, v) or pixels.shape[-1] != 2):
        raise ValueError(f"pixels must be (V,R,2) or (B,V,R,2) with B={b}, V={v}; got {tuple(pixels.shape)}")
    return cams, v, pixels


@register("volume_renderer", "nerf")
class NeRFRenderer(nn.Module):
    """Args (paper in brackets):
        radius: sampling sphere [0.87]; num_samples: per ray [128]; density_bias [-1.0];
        density_activation [trunc_exp]; background: 'white' | 'black' | [r, g, b];
        chunk_size: rays per batch element per field call (bounds memory at any resolution);
        normals: render normals by default (costly: one extra backward through the field);
        checkpoint: recompute each chunk in backward (bounds training memory; ignored with normals).
    Speed options, defaults in brackets (not in the paper, which renders densely; they act on
    renders without autograd only and change the image within the bound in the module doc):
        occupancy: skip empty space and stop rays early [true; false = the paper's dense
            renderer everywhere];
        occupancy_resolution: grid cells per axis G [None: the triplane width, one cell per
            texel]; the grid costs (G+1)³ density queries per scene and render call, so a render
            with fewer than (G+1)³ / :data:`GRID_BUDGET` samples per scene stays dense;
            occupancy_threshold: σ below which a cell is empty [0.003];
        occupancy_dilate: cells of margin [1] around cells with σ > occupancy_dilate_threshold
            [1.0] (surfaces); termination: transmittance below which a ray stops [1e-4].
    Stratified sampling is used in training mode, bin midpoints in eval mode. Samples lie on the
    ray segment inside the sphere (``Cameras.near``/``far`` are not used).
    """

    def __init__(self, radius: float = 0.87, num_samples: int = 128, density_bias: float = -1.0,
                 density_activation: str = "trunc_exp", background: Union[str, Sequence[float]] = "white",
                 chunk_size: int = 8192, normals: bool = False, checkpoint: bool = False,
                 occupancy: bool = True, occupancy_resolution: Optional[int] = None, occupancy_threshold: float = 0.003,
                 occupancy_dilate: int = 1, occupancy_dilate_threshold: float = 1.0, termination: float = 1e-4):
        super().__init__()
        if num_samples < 1 or chunk_size < 1:
            raise ValueError(f"num_samples and chunk_size must be >= 1, got {num_samples}, {chunk_size}")
        self.radius, self.num_samples, self.density_bias = float(radius), int(num_samples), float(density_bias)
        self.activation_name = density_activation
        self.activation = get_density_activation(density_activation)
        self.background = background_color(background)
        self.chunk_size, self.normals, self.checkpoint = int(chunk_size), bool(normals), bool(checkpoint)
        bad_resolution = occupancy_resolution is not None and occupancy_resolution < 1
        if bad_resolution or occupancy_threshold < 0 or occupancy_dilate < 0 or not 0 <= termination < 1:
            raise ValueError("need occupancy_resolution >= 1, occupancy_threshold >= 0, occupancy_dilate >= 0 and "
                             f"0 <= termination < 1; got {occupancy_resolution}, {occupancy_threshold}, "
                             f"{occupancy_dilate}, {termination}")
        self.occupancy = bool(occupancy)
        self.occupancy_resolution = None if occupancy_resolution is None else int(occupancy_resolution)
        self.occupancy_threshold, self.occupancy_dilate = float(occupancy_threshold), int(occupancy_dilate)
        self.occupancy_dilate_threshold = float(occupancy_dilate_threshold)
        self.termination = float(termination)

    def grid_resolution(self, triplanes: Tensor) -> int:
        """G: ``occupancy_resolution``, else the triplanes' width (one cell per texel)."""
        return self.occupancy_resolution or int(triplanes.shape[-1])

    def occupancy_grid(self, field: nn.Module, triplanes: Tensor) -> Tensor:
        """(B, G, G, G) bool occupancy of each scene's density (see :mod:`moremouse.models.occupancy`)."""
        return build_occupancy(field, triplanes, self.radius, self.grid_resolution(triplanes), self.occupancy_threshold,
                               self.activation, self.density_bias, self.occupancy_dilate,
                               self.occupancy_dilate_threshold)

    # -- rays -----------------------------------------------------------------------------------
    def render_rays(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor,
                    background: Optional[Sequence[float]] = None, normals: Optional[bool] = None,
                    stratified: Optional[bool] = None, occupancy: Optional[Tensor] = None) -> Dict[str, Tensor]:
        """Render rays of unit direction. origins, dirs: (B, N, 3) -> dict of (B, N, k)
        (``distance`` instead of ``depth``: camera z needs the cameras, see :meth:`forward`).
        ``occupancy`` (B, G, G, G) bool from :meth:`occupancy_grid`: skip empty space and stop rays
        early (gradients, if any, reach only the evaluated samples and not normals); None: dense."""
        normals = self.normals if normals is None else normals
        stratified = self.training if stratified is None else stratified
        bg = background_tensor(background, self.background, origins.dtype, origins.device)
        t_near, t_far, hit = ray_sphere_intersect(origins, dirs, self.radius)
        t, delta = sample_along_rays(t_near, t_far, self.num_samples, stratified)  # (B, n, S)
        out = self._integrate_rays(field, triplanes, origins, dirs, t, delta, hit, occupancy, normals)
        return composite_background(out, bg)

    def _integrate_rays(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor, t: Tensor,
                        delta: Tensor, hit: Tensor, occupancy: Optional[Tensor], normals: bool) -> Dict[str, Tensor]:
        """Sparse with ``occupancy`` (B, G, G, G), else dense (with autograd on the CPU in blocks of
        rays of :data:`GRAD_BLOCK` samples; checkpointed, block by block, when so configured and
        training without normals). origins, dirs (B, n, 3); t, delta (B, n, S); hit (B, n) ->
        premultiplied ``features``, ``opacity``, ... (B, n, k)."""
        args = (triplanes, origins, dirs, t, delta, hit)
        if occupancy is not None:
            return self._integrate_sparse(field, *args, occupancy, normals)
        ckpt = self.checkpoint and not normals and torch.is_grad_enabled() and self.training
        b, n, s = t.shape
        step = max(1, GRAD_BLOCK // (b * s))
        if not torch.is_grad_enabled() or origins.device.type != "cpu" or n <= step:
            step = n
        parts = []
        for i in range(0, n, step):
            block = (triplanes, *(x[:, i:i + step] for x in args[1:]))
            parts.append(checkpoint(self._integrate, field, *block, False, use_reentrant=False) if ckpt
                         else self._integrate(field, *block, normals))
        if len(parts) == 1:
            return parts[0]
        return {k: torch.cat([p[k] for p in parts], 1) for k in parts[0]}

    def _integrate(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor, t: Tensor,
                   delta: Tensor, hit: Tensor, normals: bool) -> Dict[str, Tensor]:
        """Dense: every sample of every ray. t, delta (B, n, S); hit (B, n) -> weighted sums (B, n, k)."""
        b, n, s = t.shape
        pts = (origins.unsqueeze(2) + t.unsqueeze(-1) * dirs.unsqueeze(2)).reshape(b, n * s, 3)
        raw, feats, grad = _query(field, triplanes, pts, normals, create_graph=self.training)
        sigma = self.activation(raw.view(b, n, s) + self.density_bias) * hit.unsqueeze(-1)
        return _composite(sigma, delta, t, feats.view(b, n, s, -1), None if grad is None else grad.view(b, n, s, 3))

    def _integrate_sparse(self, field: nn.Module, triplanes: Tensor, origins: Tensor, dirs: Tensor, t: Tensor,
                          delta: Tensor, hit: Tensor, grid: Tensor, normals: bool) -> Dict[str, Tensor]:
        """As :meth:`_integrate`, querying only samples in occupied cells of ``grid`` (B, G, G, G).
        Rays with no occupied sample are empty (σ = 0 throughout); the rest march (:meth:`_march`)."""
        b, n, s = t.shape
        scale = grid.shape[1] / (2 * self.radius)  # cell coordinates of the samples, without the points
        cells = torch.addcmul(((origins + self.radius) * scale).unsqueeze(2), t.unsqueeze(-1),
                              (dirs * scale).unsqueeze(2))  # (B, n, S, 3)
        occ = lookup_cells(grid, cells) & hit.unsqueeze(-1)  # (B, n, S)
        rb, rj = occ.any(-1).nonzero(as_tuple=True)  # the A rays that cross an occupied cell
        rays = (origins[rb, rj], dirs[rb, rj], t[rb, rj])
        sigma, feats, grads = self._march(field, triplanes, rays, rb, occ[rb, rj], delta[rb, rj], normals)
        part = _composite(sigma.unsqueeze(0), delta[rb, rj].unsqueeze(0), rays[2].unsqueeze(0),
                          feats.unsqueeze(0), None if grads is None else grads.unsqueeze(0))
        out = {}
        for k, v in part.items():
            out[k] = v.new_zeros(b, n, v.shape[-1])
            out[k][rb, rj] = v[0]
        return out

    def _march(self, field: nn.Module, triplanes: Tensor, rays: Tuple[Tensor, Tensor, Tensor], rb: Tensor, occ: Tensor,
               delta: Tensor, normals: bool) -> Tuple[Tensor, Tensor, Optional[Tensor]]:
        """March A rays: rays = origins, dirs (A, 3) and t (A, S); rb (A,) batch index
        (non-decreasing); occ, delta (A, S).

        Each round queries every live ray's next occupied samples in order along the ray: k =
        :data:`MARCH_STEP` of them, then k·:data:`MARCH_GROWTH`, …; a ray dies when it has no
        occupied sample left or its optical depth reaches -log(termination). Returns σ (A, S)
        (0 where not queried), features (A, S, F) and gradients (A, S, 3) or None."""
        a, s = occ.shape
        count = occ.sum(-1)
        order = torch.sort(occ.to(torch.uint8), stable=True, dim=-1, descending=True).indices  # occupied first
        tau_max = float("inf") if self.termination <= 0 else -math.log(self.termination)
        tau = delta.new_zeros(a)
        sigma, feats, grads = delta.new_zeros(a, s), None, None
        live = torch.arange(a, device=occ.device)
        lo, step = 0, MARCH_STEP
        while lo < s:
            live = live[(count[live] > lo) & (tau[live] < tau_max)]
            if live.numel() == 0:
                break
            cols = order[live, lo:lo + step]
            ranks = torch.arange(lo, lo + cols.shape[1], device=occ.device)
            li, kk = (ranks < count[live, None]).nonzero(as_tuple=True)
            ray, smp = live[li], cols[li, kk]
            pts = torch.addcmul(rays[0][ray], rays[2][ray, smp].unsqueeze(-1), rays[1][ray])  # (M, 3)
            raw, f, g = _query_at(field, triplanes, pts, rb[ray], normals)
            sig = self.activation(raw + self.density_bias).to(sigma)
            if feats is None:
                feats = sigma.new_zeros(a, s, f.shape[-1])
                grads = sigma.new_zeros(a, s, 3) if g is not None else None
            sigma[ray, smp], feats[ray, smp] = sig, f.to(feats)
            if grads is not None:
                grads[ray, smp] = g.to(grads)
            tau = tau.index_add(0, ray, sig * delta[ray, smp])
            lo, step = lo + step, step * MARCH_GROWTH
        if feats is None:  # no occupied sample at all: an empty scene
            feats = sigma.new_zeros(a, s, self._feature_channels(field, triplanes))
            grads = sigma.new_zeros(a, s, 3) if normals else None
        return sigma, feats, grads

    @staticmethod
    def _feature_channels(field: nn.Module, triplanes: Tensor) -> int:
        probe = torch.zeros(triplanes.shape[0], 1, 3, dtype=torch.promote_types(triplanes.dtype, torch.float32),
                            device=triplanes.device)
        return int(field(triplanes, probe, heads=["features"])["features"].shape[-1])

    # -- cameras --------------------------------------------------------------------------------
    def forward(self, field: nn.Module, triplanes: Tensor, cameras: CameraBatch, pixels: Optional[Tensor] = None,
                background: Optional[Sequence[float]] = None, normals: Optional[bool] = None) -> Dict[str, Tensor]:
        """Render V views of each of the B triplanes.

        Args:
            triplanes: (B, 3, C, H, W).
            cameras: one ``Cameras`` of V views used for every batch element, or B of them.
            pixels: None (every pixel) or pixel coordinates (V, R, 2) / (B, V, R, 2) in OpenCV
                convention (centre of the top-left pixel = (0.5, 0.5) as in ``Cameras.pixel_rays``).
        Returns:
            dict of (B, V, H, W, k) images, or (B, V, R, k) for a pixel batch (see module doc).
        """
        b = triplanes.shape[0]
        cams, v, pixels = batch_cameras_pixels(cameras, b, pixels)
        # rays stay at least float32 when the triplanes are half precision (autocast)
        dtype = torch.promote_types(triplanes.dtype, torch.float32)
        rays = [c.to(triplanes.device, dtype).pixel_rays(None if pixels is None else pixels[i].to(dtype))
                for i, c in enumerate(cams)]
        origins = torch.stack([r[0] for r in rays])  # (B, V, R, 3)
        dirs = torch.stack([r[1] for r in rays])
        axis = torch.stack([c.R[:, 2].to(triplanes.device, dtype) for c in cams])  # (B, V, 3) optical axes
        r = origins.shape[2]
        chunks: List[Dict[str, Tensor]] = []
        flat_o, flat_d = origins.reshape(b, v * r, 3), dirs.reshape(b, v * r, 3)
        grid = None
        if self.occupancy and not torch.is_grad_enabled() and \
                (self.grid_resolution(triplanes) + 1) ** 3 <= GRID_BUDGET * v * r * self.num_samples:
            grid = self.occupancy_grid(field, triplanes)
        for s in range(0, v * r, self.chunk_size):
            chunks.append(self.render_rays(field, triplanes, flat_o[:, s:s + self.chunk_size],
                                           flat_d[:, s:s + self.chunk_size], background, normals, occupancy=grid))
        out = {k: torch.cat([c[k] for c in chunks], 1).view(b, v, r, -1) for k in chunks[0]}
        out["depth"] = out["distance"] * (dirs * axis.unsqueeze(2)).sum(-1, keepdim=True)
        if pixels is None:
            h, w = cams[0].height, cams[0].width
            out = {k: x.view(b, v, h, w, -1) for k, x in out.items()}
        return out


def _query(field: nn.Module, triplanes: Tensor, pts: Tensor, normals: bool,
           create_graph: bool) -> Tuple[Tensor, Tensor, Optional[Tensor]]:
    """Field at pts (B, N, 3) -> raw density (B, N, 1), features (B, N, F) and, with ``normals``,
    ∂raw/∂pts (B, N, 3) (``create_graph`` when autograd is on, for losses on normals). Without
    autograd on the CPU the points go in blocks of :data:`NO_GRAD_BLOCK` (a wrapper such as the
    pixel-aligned field then also works on cache-sized tensors)."""
    grad_on = torch.is_grad_enabled()
    if not grad_on and not normals and pts.shape[1] > NO_GRAD_BLOCK and pts.device.type == "cpu":
        parts = [_query(field, triplanes, pts[:, i:i + NO_GRAD_BLOCK], False, False)
                 for i in range(0, pts.shape[1], NO_GRAD_BLOCK)]
        return torch.cat([p[0] for p in parts], 1), torch.cat([p[1] for p in parts], 1), None
    with torch.enable_grad() if normals else contextlib.nullcontext():
        if normals:
            pts = pts.detach().requires_grad_(True)
        f = field(triplanes, pts, heads=["density", "features"])
        grad = None
        if normals:
            (grad,) = torch.autograd.grad(f["density"].sum(), pts, create_graph=create_graph and grad_on)
    return f["density"], f["features"], grad


def _query_at(field: nn.Module, triplanes: Tensor, pts: Tensor, bi: Tensor,
              normals: bool) -> Tuple[Tensor, Tensor, Optional[Tensor]]:
    """Field at M points pts (M, 3) of batch elements bi (M,) (non-decreasing) -> raw density
    (M,), features (M, F), gradients (M, 3) or None. Each batch element's points are packed into
    one (B, max count, 3) query; the padding (the origin) is evaluated and discarded."""
    b = triplanes.shape[0]
    if b == 1:
        raw, feats, grad = _query(field, triplanes, pts.unsqueeze(0), normals, create_graph=False)
        return raw[0, :, 0], feats[0], None if grad is None else grad[0]
    counts = torch.bincount(bi, minlength=b)
    first = torch.cumsum(counts, 0) - counts
    slot = torch.arange(bi.numel(), device=bi.device) - first[bi]  # position within its batch row
    packed = pts.new_zeros(b, int(counts.max()), 3)
    packed[bi, slot] = pts
    raw, feats, grad = _query(field, triplanes, packed, normals, create_graph=False)
    return raw[bi, slot, 0], feats[bi, slot], None if grad is None else grad[bi, slot]


def _composite(sigma: Tensor, delta: Tensor, t: Tensor, feats: Tensor, grad: Optional[Tensor]) -> Dict[str, Tensor]:
    """σ, delta, t (B, n, S), feats (B, n, S, F), grad (B, n, S, 3) or None -> the weighted sums
    features (B, n, F), opacity, distance (B, n, 1) and normal (B, n, 3) when grad is given."""
    w = composite_weights(sigma, delta).unsqueeze(-1)  # (B, n, S, 1)
    out = {"features": (w * feats).sum(2), "opacity": w.sum(2), "distance": (w * t.unsqueeze(-1)).sum(2)}
    if grad is not None:
        out["normal"] = (w * -F.normalize(grad, dim=-1, eps=1e-12)).sum(2)
    return out


def _per_batch(cameras: CameraBatch, b: int) -> List[Cameras]:
    if isinstance(cameras, Cameras):
        return [cameras] * b
    cams = list(cameras)
    if len(cams) != b or not all(isinstance(c, Cameras) for c in cams):
        raise ValueError(f"cameras must be one Cameras or a sequence of {b} Cameras (one per batch element)")
    if len({len(c) for c in cams}) != 1 or len({(c.width, c.height) for c in cams}) != 1:
        raise ValueError("every batch element needs the same number of views and image size")
    return cams
