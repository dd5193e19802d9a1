"""The official TripoSR checkpoint -> ``model=triposr`` (MoReMouseNet) state-dict mapping.

The official weights (Hugging Face model repo ``stabilityai/TripoSR``, file ``model.ckpt``: a plain
``torch.save`` of ``TSR.state_dict()``) are named after TripoSR's module tree. That tree is written
down here as data (:func:`official_key_shapes`, from TripoSR's ``tsr/system.py``,
``tsr/models/tokenizers/*.py``, ``tsr/models/transformer/*.py`` and ``tsr/models/network_utils.py``
with its ``config.yaml`` values in :data:`TRIPOSR_CONFIG`; the ViT part is transformers 4.35's
``ViTModel`` naming, which TripoSR pins), and :data:`KEY_RULES` maps every official key to this
project's modules:

===========================================================  =========================================================
official key (TripoSR)                                        ours (MoReMouseNet)
===========================================================  =========================================================
``image_tokenizer.model.<vit key>``                           ``encoder.model.<vit key>`` (renamed to the installed
                                                              transformers' ViT naming, :data:`VIT_RENAMES`)
``image_tokenizer.model.pooler.dense.*``                      dropped: ViTModel's pooler; TripoSR reads only the last
                                                              hidden state, so the output does not depend on it
``tokenizer.embeddings`` (3, C, P, P)                         ``decoder.tokens`` (1, 3·P·P, C): permute (0,2,3,1)
``backbone.norm.*`` / ``proj_in.*`` / ``proj_out.*``          ``decoder.norm_in.*`` / ``proj_in.*`` / ``proj_out.*``
``backbone.transformer_blocks.i.norm{1,2,3}.*``               ``decoder.blocks.i.norm{1,2,3}.*``
``backbone.transformer_blocks.i.attn1.to_{q,k,v}.weight``     ``decoder.blocks.i.self_attn.to_{q,k,v}.weight``
``backbone.transformer_blocks.i.attn1.to_out.0.*``            ``decoder.blocks.i.self_attn.to_out.*``
``backbone.transformer_blocks.i.attn2.*``                     ``decoder.blocks.i.cross_attn.*`` (same pattern)
``backbone.transformer_blocks.i.ff.net.0.proj.*``             ``decoder.blocks.i.mlp.proj.*`` (GEGLU value | gate)
``backbone.transformer_blocks.i.ff.net.2.*``                  ``decoder.blocks.i.mlp.out.*``
``post_processor.upsample.*``                                 ``decoder.upsampler.*``
``decoder.layers.2j.*`` (hidden layers j < n_hidden)          ``field.trunk.2j.*``
``decoder.layers.2n.*`` (4, width): rows density | r g b      ``field.heads.density.0.*`` = row 0,
                                                              ``field.heads.features.0.*`` = rows 1..3
===========================================================  =========================================================

Strict: an official key no rule knows, a model key left unfilled, or a shape that does not fit
raises one :class:`~moremouse.utils.checkpoint.CheckpointError` line listing them.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

from torch import Tensor, nn

from ..errors import InputNotFoundError
from ..utils.checkpoint import CheckpointError, load_torch_file, state_dict_mismatch

#: TripoSR's config.yaml (HF ``stabilityai/TripoSR``) and facebook/dino-vitb16's config.json
TRIPOSR_CONFIG: Dict[str, Any] = dict(
    vit_hidden=768, vit_layers=12, vit_intermediate=3072, vit_patch=16, vit_image_size=224,  # dino-vitb16
    plane_size=32, num_channels=1024,                          # tokenizer
    num_layers=16, num_heads=16, head_dim=64, cross_attention_dim=768,  # backbone (Transformer1D)
    post_out_channels=40,                                      # post_processor (ConvTranspose2d k=s=2)
    upsample=2, mlp_in_channels=120, n_neurons=64, n_hidden_layers=9,   # decoder (NeRFMLP)
)

DOWNLOAD_HINT = "huggingface-cli download stabilityai/TripoSR --local-dir DIR"
#: file names tried inside a checkpoint folder, in order
CHECKPOINT_FILES = ("model.safetensors", "model.ckpt")
#: transformers 4.x ViT names (the official checkpoint's) -> transformers 5 names, applied in order
VIT_RENAMES = (("encoder.layer.", "layers."), ("attention.attention.query.", "attention.q_proj."),
               ("attention.attention.key.", "attention.k_proj."), ("attention.attention.value.", "attention.v_proj."),
               ("attention.output.dense.", "attention.o_proj."), ("intermediate.dense.", "mlp.fc1."),
               ("output.dense.", "mlp.fc2."))
#: official keys that have no counterpart by design (see the table in the module doc)
DROPPED = (r"image_tokenizer\.model\.pooler\.dense\.(weight|bias)",)
BLOCK = r"backbone\.transformer_blocks\.(\d+)\."
#: (official key regex, our key template, transform): the transform maps the official tensor
KEY_RULES: Tuple[Tuple[str, str, str], ...] = (
    (r"tokenizer\.embeddings", "decoder.tokens", "tokens"),
    (r"backbone\.norm\.(weight|bias)", r"decoder.norm_in.\1", "copy"),
    (r"backbone\.proj_(in|out)\.(weight|bias)", r"decoder.proj_\1.\2", "copy"),
    (BLOCK + r"norm([123])\.(weight|bias)", r"decoder.blocks.\1.norm\2.\3", "copy"),
    (BLOCK + r"attn1\.to_([qkv])\.weight", r"decoder.blocks.\1.self_attn.to_\2.weight", "copy"),
    (BLOCK + r"attn1\.to_out\.0\.(weight|bias)", r"decoder.blocks.\1.self_attn.to_out.\2", "copy"),
    (BLOCK + r"attn2\.to_([qkv])\.weight", r"decoder.blocks.\1.cross_attn.to_\2.weight", "copy"),
    (BLOCK + r"attn2\.to_out\.0\.(weight|bias)", r"decoder.blocks.\1.cross_attn.to_out.\2", "copy"),
    (BLOCK + r"ff\.net\.0\.proj\.(weight|bias)", r"decoder.blocks.\1.mlp.proj.\2", "copy"),
    (BLOCK + r"ff\.net\.2\.(weight|bias)", r"decoder.blocks.\1.mlp.out.\2", "copy"),
    (r"post_processor\.upsample\.(weight|bias)", r"decoder.upsampler.\1", "copy"),
    (r"decoder\.layers\.(\d+)\.(weight|bias)", r"field.\1.\2", "nerf_mlp"),
    (r"image_tokenizer\.model\.(.+)", r"encoder.model.\1", "vit"),
)


def official_key_shapes(cfg: Optional[Mapping[str, Any]] = None) -> Dict[str, Tuple[int, ...]]:
    """Every key of the official TripoSR state dict with its shape, for config ``cfg``
    (:data:`TRIPOSR_CONFIG` by default; smaller values describe a tiny twin)."""
    c = {**TRIPOSR_CONFIG, **(cfg or {})}
    h, inter, p = c["vit_hidden"], c["vit_intermediate"], c["vit_patch"]
    vit = "image_tokenizer.model."
    out: Dict[str, Tuple[int, ...]] = {
        vit + "embeddings.cls_token": (1, 1, h),
        vit + "embeddings.position_embeddings": (1, (c["vit_image_size"] // p) ** 2 + 1, h),
        vit + "embeddings.patch_embeddings.projection.weight": (h, 3, p, p),
        vit + "embeddings.patch_embeddings.projection.bias": (h,)}
    for i in range(c["vit_layers"]):
        pre = f"{vit}encoder.layer.{i}."
        for name in ("attention.attention.query", "attention.attention.key", "attention.attention.value",
                     "attention.output.dense"):
            out.update({pre + name + ".weight": (h, h), pre + name + ".bias": (h,)})
        out.update({pre + "intermediate.dense.weight": (inter, h), pre + "intermediate.dense.bias": (inter,),
                    pre + "output.dense.weight": (h, inter), pre + "output.dense.bias": (h,)})
        for ln in ("layernorm_before", "layernorm_after"):
            out.update({pre + ln + ".weight": (h,), pre + ln + ".bias": (h,)})
    out.update({vit + "layernorm.weight": (h,), vit + "layernorm.bias": (h,),
                vit + "pooler.dense.weight": (h, h), vit + "pooler.dense.bias": (h,)})
    ch, ps = c["num_channels"], c["plane_size"]
    inner, ctx = c["num_heads"] * c["head_dim"], c["cross_attention_dim"]
    out["tokenizer.embeddings"] = (3, ch, ps, ps)
    out.update({"backbone.norm.weight": (ch,), "backbone.norm.bias": (ch,), "backbone.proj_in.weight": (inner, ch),
                "backbone.proj_in.bias": (inner,), "backbone.proj_out.weight": (ch, inner),
                "backbone.proj_out.bias": (ch,)})
    for i in range(c["num_layers"]):
        pre = f"backbone.transformer_blocks.{i}."
        for n in (1, 2, 3):
            out.update({f"{pre}norm{n}.weight": (inner,), f"{pre}norm{n}.bias": (inner,)})
        for attn, kv in (("attn1", inner), ("attn2", ctx)):
            out.update({f"{pre}{attn}.to_q.weight": (inner, inner), f"{pre}{attn}.to_k.weight": (inner, kv),
                        f"{pre}{attn}.to_v.weight": (inner, kv), f"{pre}{attn}.to_out.0.weight": (inner, inner),
                        f"{pre}{attn}.to_out.0.bias": (inner,)})
        out.update({pre + "ff.net.0.proj.weight": (8 * inner, inner), pre + "ff.net.0.proj.bias": (8 * inner,),
                    pre + "ff.net.2.weight": (inner, 4 * inner), pre + "ff.net.2.bias": (inner,)})
    k, co = c["upsample"], c["post_out_channels"]
    out.update({"post_processor.upsample.weight": (ch, co, k, k), "post_processor.upsample.bias": (co,)})
    n, width = c["n_hidden_layers"], c["n_neurons"]
    for j in range(n + 1):
        d_in = c["mlp_in_channels"] if j == 0 else width
        d_out = 4 if j == n else width  # last layer: density 1 + features 3
        out.update({f"decoder.layers.{2 * j}.weight": (d_out, d_in), f"decoder.layers.{2 * j}.bias": (d_out,)})
    return out


def _vit_key(rest: str, new_naming: bool) -> str:
    if new_naming:
        for old, new in VIT_RENAMES:
            rest = rest.replace(old, new)
    return rest


def _nerf_mlp(index: int, last: int, suffix: str, t: Tensor) -> List[Tuple[str, Tensor]]:
    if index < last:
        return [(f"field.trunk.{index}.{suffix}", t)]
    return [(f"field.heads.density.0.{suffix}", t[0:1]), (f"field.heads.features.0.{suffix}", t[1:4])]


def map_official_key(key: str, tensor: Tensor, last_mlp: int, new_vit_naming: bool) -> Optional[List[Tuple[str, Tensor]]]:
    """One official (key, tensor) -> [(our key, tensor)] ([] for a dropped key, None for an unknown one).
    ``last_mlp``: index of the NeRF MLP's output layer (2·n_hidden_layers)."""
    if any(re.fullmatch(p, key) for p in DROPPED):
        return []
    for pattern, template, transform in KEY_RULES:
        m = re.fullmatch(pattern, key)
        if m is None:
            continue
        if transform == "tokens":  # (3, C, P, P) -> (1, 3·P·P, C), token order (plane, row, column)
            return [(template, tensor.permute(0, 2, 3, 1).reshape(1, -1, tensor.shape[1]))]
        if transform == "nerf_mlp":
            return _nerf_mlp(int(m.group(1)), last_mlp, m.group(2), tensor)
        if transform == "vit":
            return [("encoder.model." + _vit_key(m.group(1), new_vit_naming), tensor)]
        return [(m.expand(template), tensor)]
    return None


def map_triposr_state_dict(official: Mapping[str, Tensor], target: Mapping[str, Any],
                           source: Any = "TripoSR checkpoint") -> Dict[str, Tensor]:
    """Official TripoSR state dict -> a state dict of the network whose ``state_dict()`` is
    ``target`` (keys and shapes; meta tensors work). Raises one CheckpointError line listing
    unknown official keys, unfilled model keys and shape mismatches."""
    mlp = [int(m.group(1)) for k in official for m in [re.fullmatch(r"decoder\.layers\.(\d+)\.weight", k)] if m]
    last = max(mlp) if mlp else -1
    new_naming = not any(k.startswith("encoder.model.encoder.layer.") for k in target)
    mapped: Dict[str, Tensor] = {}
    unknown: List[str] = []
    for key, tensor in official.items():
        pairs = map_official_key(key, tensor, last, new_naming)
        if pairs is None:
            unknown.append(key)
        mapped.update(pairs or [])
    problem = state_dict_mismatch(target, {k: v for k, v in mapped.items() if k in target}, limit=4)
    extra = sorted(k for k in mapped if k not in target)
    parts = [problem] if problem else []
    for label, items in (("unknown official keys", unknown), ("mapped keys the model lacks", extra)):
        if items:
            more = f" and {len(items) - 4} more" if len(items) > 4 else ""
            parts.append(f"{len(items)} {label} ({'; '.join(items[:4])}{more})")
    if parts:
        raise CheckpointError(f"{source}: does not fit this model=triposr network: {'; '.join(parts)}")
    return mapped


def checkpoint_file(path_or_dir: Any) -> Path:
    """The weights file of ``path_or_dir`` (a file, or a folder with model.safetensors / model.ckpt)."""
    p = Path(os.path.expanduser(str(path_or_dir)))
    if p.is_dir():
        for name in CHECKPOINT_FILES:
            if (p / name).is_file():
                return p / name
    elif p.is_file():
        return p
    raise InputNotFoundError(f"TripoSR weights not found at {p} (need model.ckpt or model.safetensors): download "
                             f"them with `{DOWNLOAD_HINT}` and set model.pretrained_triposr=DIR")


def load_triposr_checkpoint(path_or_dir: Any) -> Dict[str, Tensor]:
    """The official state dict (key -> tensor) from a ``.safetensors`` file, a ``model.ckpt``
    (``torch.load(weights_only=True)``) or a folder holding one. One-line errors: missing
    (with the download command), unreadable, or not a flat mapping of tensors."""
    f = checkpoint_file(path_or_dir)
    if f.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            state: Any = load_file(str(f), device="cpu")
        except Exception as exc:  # safetensors raises SafetensorError / OSError
            raise CheckpointError(f"{f}: not a readable safetensors file ({type(exc).__name__})") from exc
    else:
        state = load_torch_file(f, "TripoSR checkpoint")
    if not isinstance(state, Mapping) or not state or not all(isinstance(v, Tensor) for v in state.values()):
        raise CheckpointError(f"{f}: not a TripoSR state dict (expected a flat mapping of names to tensors)")
    return dict(state)


def apply_triposr_weights(net: nn.Module, path_or_dir: Any,
                          loader: Callable[[Any], Mapping[str, Tensor]] = load_triposr_checkpoint) -> None:
    """Fill every parameter of a ``model=triposr`` network from the official checkpoint (strict)."""
    official = loader(path_or_dir)
    mapped = map_triposr_state_dict(official, net.state_dict(), source=path_or_dir)
    net.load_state_dict(mapped, strict=True)


__all__ = ["TRIPOSR_CONFIG", "KEY_RULES", "official_key_shapes", "map_official_key", "map_triposr_state_dict",
           "load_triposr_checkpoint", "apply_triposr_weights", "checkpoint_file"]
