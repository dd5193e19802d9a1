"""Types and sizes of the command-line configs, checked before any work.

``trainer.max_steps=abc`` used to fail in Lightning after the dataset was set up, and zero sizes
(``model.render_resolution=0``, ``eval.resolution=0``, ``eval.input_fraction=0``) gave singular
matrices, the first only after training had run. :func:`check_config` checks the values every
command reads, by key, and raises one :class:`~moremouse.errors.ConfigError` naming the key, what
it must be and what it got. Keys absent from a config are skipped (each command has its own
groups); component-specific options are checked by the components themselves.

Unknown keys are refused too (a misspelt ``optim``, ``data`` or ``loader`` key used to be silently
ignored): :data:`SCHEMAS` lists every key each fixed node may hold, its defaults stay in the
group's YAML; the options of a component node (``{name: key, ...}``: the dense-view scene source
and renderer here, every other component when it is built) are its constructor's keyword
arguments (:func:`moremouse.registry.unknown_options`); ``trainer`` keys are ``lightning.Trainer``
arguments; :data:`TOP_LEVEL` lists the top-level keys of ``moremouse-train`` (``+foo.bar=1`` is
refused).

Every numeric bound of the commands' configs lives here, in :data:`GROUPS` (sizes, upper limits
that keep an allocation sane, finite numbers, angles): ``moremouse-train`` / ``-eval`` /
``-render`` check their groups before any work, ``moremouse-reconstruct``'s dataclasses
(:mod:`moremouse.reconstruct.config`), ``moremouse-embed`` and ``moremouse-fit-mesh`` check theirs
with :func:`check_config` too. :func:`check_resolvable` turns an interpolation that cannot be
resolved (``~model`` leaves ``${model.field.radius}`` dangling) into one line naming the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Iterable, Optional, Tuple

from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError

_ABSENT = object()


@dataclass(frozen=True)
class Rule:
    """One config value: its type (``int``, ``number``, ``bool`` or ``size2``: null or [H, W] of
    integers >= 1), an inclusive ``min`` / ``max``, an exclusive ``above``, whether null is
    allowed, extra admitted values (``also``), and a hint appended to the message."""

    key: str
    kind: str = "int"
    min: Optional[float] = None
    above: Optional[float] = None
    max: Optional[float] = None
    null: bool = False
    also: Tuple[Any, ...] = ()
    hint: str = ""


#: largest image side (pixels) of any render, input or tile: 8192² RGB float32 is already 0.8 GB
MAX_PIXELS = 8192
_PIXEL_HINT = "the side of an image in pixels"

_DATA = (
    Rule("data.generation.num_frames", min=3, hint="the first and last thirds of the pose sequence are the "
                                                   "train and eval frames"),
    Rule("data.generation.seed"),
    Rule("data.generation.resolution", min=1, max=MAX_PIXELS, hint=_PIXEL_HINT),
    Rule("data.generation.radius", "number", above=0),
    Rule("data.generation.fov_deg", "number", above=0, max=179),
    Rule("data.generation.train.max_frames", min=1, null=True),
    Rule("data.generation.train.sets_per_frame", min=1),
    Rule("data.generation.train.views_per_scene", min=2, hint="one input view and at least one target"),
    Rule("data.generation.eval.max_frames", min=1, null=True),
    Rule("data.generation.scenes_per_shard", min=1),
    Rule("data.sample.num_target_views", min=1),
    Rule("data.sample.input_fraction", "number", above=0, max=1),
    Rule("data.sample.input_size", "size2", null=True),
    Rule("data.sample.seed"),
    Rule("data.loader.batch_size", min=1),
    Rule("data.loader.num_workers", min=0),
    Rule("data.loader.val_scenes", min=1),
)

_EVAL = (
    Rule("eval.max_scenes", min=1, null=True, hint="null evaluates every held-out frame"),
    Rule("eval.hull_resolution", min=2, max=1024),
    Rule("eval.hull_step", "number", above=0),
    Rule("eval.input_fraction", "number", above=0, max=1),
    Rule("eval.input_size", "size2", null=True),
    Rule("eval.seed"),
    Rule("eval.preview_scenes", min=0),
    Rule("eval.resolution", min=1, max=MAX_PIXELS, null=True, hint="null scores at the stored views' size"),
    Rule("eval.controls", "bool"),
    Rule("eval.embedding_scores", "bool"),
    Rule("eval.allow_random_lpips_trunk", "bool"),
)

#: sizes of the model's components (each rule applies when the component has that option)
_MODEL_COMPONENTS = (
    Rule("model.encoder.image_size", min=1, max=MAX_PIXELS),
    Rule("model.encoder.patch_size", min=1),
    Rule("model.encoder.dim", min=1),
    Rule("model.encoder.depth", min=1),
    Rule("model.encoder.heads", min=1),
    Rule("model.decoder.plane_size", min=1),
    Rule("model.decoder.channels", min=1),
    Rule("model.decoder.num_layers", min=1),
    Rule("model.decoder.num_heads", min=1),
    Rule("model.decoder.head_dim", min=1),
    Rule("model.decoder.cross_attention_dim", min=1),
    Rule("model.decoder.out_channels", min=1),
    Rule("model.decoder.upsample", min=1),
    Rule("model.decoder.norm_groups", min=1),
    Rule("model.field.radius", "number", above=0),
    Rule("model.field.width", min=1),
    Rule("model.field.trunk_layers", min=1),
    Rule("model.field.head_layers", min=0),
    Rule("model.field.hidden_layers", min=0),
    Rule("model.field.embedding_channels", min=0),
    Rule("model.renderer.radius", "number", above=0),
    Rule("model.renderer.num_samples", min=1),
    Rule("model.renderer.chunk_size", min=1),
    Rule("model.renderer.density_bias", "number"),
    Rule("model.renderer.grid_resolution", min=2, max=1024),
    Rule("model.renderer.export_resolution", min=2, max=1024),
)

#: Lightning Trainer flags (a string such as ``maybe`` would be read as true)
_TRAINER_FLAGS = tuple(Rule(f"trainer.{k}", "bool", null=True) for k in (
    "enable_progress_bar", "enable_checkpointing", "enable_model_summary", "inference_mode",
    "use_distributed_sampler", "detect_anomaly", "barebones", "sync_batchnorm", "benchmark"))

_TRAIN = (
    Rule("seed"),
    Rule("fg_ray_fraction", "number", min=0, max=1),
    Rule("final_eval", "bool"),
    Rule("trainer.max_steps", min=1, also=(-1,), hint="-1 = no step limit; 0 would train nothing (to score "
                                                      "a checkpoint use moremouse-eval)"),
    Rule("trainer.max_epochs", min=1, null=True, also=(-1,)),
    Rule("trainer.val_check_interval", "number", above=0, null=True),
    Rule("trainer.check_val_every_n_epoch", min=1, null=True),
    Rule("trainer.log_every_n_steps", min=1),
    Rule("trainer.num_sanity_val_steps", min=-1),
    Rule("trainer.accumulate_grad_batches", min=1),
    Rule("trainer.gradient_clip_val", "number", min=0, null=True),
    Rule("trainer.num_nodes", min=1),
    *_TRAINER_FLAGS,
    Rule("trainer.deterministic", "bool", null=True, also=("warn",)),
    Rule("checkpoint.every_n_steps", min=1),
    Rule("checkpoint.keep", min=-1),
    Rule("optim.lr", "number", above=0),
    Rule("optim.weight_decay", "number", min=0),
    Rule("optim.warmup_steps", min=0),
    Rule("optim.total_steps", min=1, null=True),
    Rule("optim.min_lr_ratio", "number", min=0, max=1),
    Rule("model.render_resolution", min=1, max=MAX_PIXELS),
    Rule("model.rays_per_view", min=1, null=True),
    Rule("model.patch_size", min=1, null=True),
    Rule("model.patch_stride", min=1),
    *_MODEL_COMPONENTS,
)

_RENDER = (Rule("preview_scenes", min=0),)

#: the explicit-mesh stage's blocks (``stage2.model`` ...) are merged over the stage-1 ones: same rules
_STAGE2 = tuple(Rule(f"stage2.{r.key}", r.kind, r.min, r.above, r.max, r.null, r.also, r.hint)
                for r in _TRAIN if r.key.split(".")[0] in ("model", "optim", "trainer", "checkpoint"))

#: the Gaussian avatar (system agam, configs/avatar/*.yaml, avatar_data in configs/experiment/agam*.yaml)
_AVATAR = (
    Rule("avatar.uv_resolution", min=2, max=MAX_PIXELS),
    Rule("avatar.depth", min=1),
    Rule("avatar.base_channels", min=1),
    Rule("avatar.style_dim", min=1),
    Rule("avatar_data.holdout_frames", "number", min=0, max=0.99),
    Rule("avatar_data.views_per_step", min=1),
    Rule("avatar_data.val_frames", min=1),
    Rule("avatar_data.eval_frames", min=1, null=True),
    Rule("avatar_data.num_frames", min=1, null=True),
)

#: ``moremouse-reconstruct`` (configs/reconstruct.yaml; checked by the dataclasses of moremouse.reconstruct)
_RECONSTRUCT = (
    Rule("stride", min=1),
    Rule("max_frames", min=1, null=True),
    Rule("turntable", "bool"),
    Rule("progress", "bool"),
    Rule("preprocess.input_fraction", "number", above=0, max=1, null=True),
    Rule("preprocess.input_size", "size2", null=True),
    Rule("preprocess.mask_input", "bool"),
    Rule("camera.elevation_deg", "number", min=-90, max=90),
    Rule("camera.azimuth_deg", "number"),
    Rule("camera.radius", "number", above=0),
    Rule("camera.fov_deg", "number", above=0, max=179),
    Rule("camera.object_extent", "number", above=0),
    Rule("camera.subject_height_mm", "number"),
    Rule("mesh.resolution", min=8, max=1024, hint="the marching-cubes lattice per axis"),
    Rule("mesh.coarse", min=4, max=1024, null=True),
    Rule("mesh.level", "number", above=0, hint="the density σ of the surface"),
    Rule("mesh.bound", "number", above=0, null=True),
    Rule("mesh.chunk", min=1),
    Rule("mesh.dmtet_resolution", min=2, max=1024, null=True),
    Rule("views.resolution", min=8, max=MAX_PIXELS),
    Rule("views.pad", min=0),
    Rule("views.turntable_frames", min=1, max=3600),
    Rule("views.turntable_elevation_deg", "number", min=-90, max=90),
    Rule("views.turntable_fps", min=1, max=240),
    Rule("views.turntable_resolution", min=16, max=MAX_PIXELS),
)

#: ``moremouse-embed`` (configs/embed.yaml)
_EMBED = (
    Rule("dim", min=1, hint="the embedding's dimension (the paper's colours use 3)"),
    Rule("block", min=1),
    Rule("mesh_scale", "number", above=0),
    Rule("preview_size", min=16, max=MAX_PIXELS),
    Rule("cache", "bool"),
    Rule("geodesic.t_coef", "number", above=0),
    Rule("loss.iterations", min=1),
    Rule("loss.tol", "number", min=0),
    Rule("colors.percentile", "number", min=0, max=49.9),
)

#: ``moremouse-fit-mesh`` (configs/fit_mesh.yaml)
_FIT_MESH = (
    Rule("mm_per_unit", "number", above=0),
    Rule("warm_start", "bool"),
    Rule("overwrite", "bool"),
)  # the fit.* options: moremouse.body.fit_mesh.MeshFitOptions

#: rule groups by command
GROUPS: Dict[str, Tuple[Rule, ...]] = {"data": _DATA, "eval": _EVAL, "train": _TRAIN + _STAGE2, "render": _RENDER,
                                       "reconstruct": _RECONSTRUCT, "embed": _EMBED, "fit_mesh": _FIT_MESH}
GROUPS["train"] = GROUPS["train"] + _AVATAR

_KIND_NAMES = {"int": "an integer", "number": "a number", "bool": "true or false",
               "size2": "[H, W] (two integers >= 1)"}


def _lookup(cfg: Any, key: str) -> Any:
    if isinstance(cfg, DictConfig):
        try:
            return OmegaConf.select(cfg, key, default=_ABSENT, throw_on_missing=True)
        except Exception as exc:  # missing mandatory value, unresolvable interpolation
            raise ConfigError(f"{key}: {str(exc).splitlines()[0]}") from exc
    node = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _ABSENT
        node = node[part]
    return node


def _type_ok(kind: str, v: Any) -> bool:
    if kind == "bool":
        return isinstance(v, bool)
    if isinstance(v, bool):
        return False
    if kind == "int":
        return isinstance(v, int)
    if kind == "number":
        return isinstance(v, (int, float)) and math.isfinite(v)
    if kind == "size2":
        seq = list(v) if OmegaConf.is_list(v) or isinstance(v, (list, tuple)) else None
        return seq is not None and len(seq) == 2 and all(isinstance(x, int) and not isinstance(x, bool) and x >= 1
                                                         for x in seq)
    raise AssertionError(f"unknown rule kind {kind!r}")


def _bounds(rule: Rule) -> str:
    parts = []
    if rule.min is not None:
        parts.append(f">= {rule.min:g}")
    if rule.above is not None:
        parts.append(f"> {rule.above:g}")
    if rule.max is not None:
        parts.append(f"<= {rule.max:g}")
    return " and ".join(parts)


def _requirement(rule: Rule) -> str:
    text = _KIND_NAMES[rule.kind]
    bounds = _bounds(rule) if rule.kind in ("int", "number") else ""
    if bounds:
        text += f" {bounds}"
    extras = [repr(a) for a in rule.also] + (["null"] if rule.null else [])
    return text + (f" (or {', '.join(extras)})" if extras else "")


def _in_bounds(rule: Rule, v: Any) -> bool:
    return ((rule.min is None or v >= rule.min) and (rule.above is None or v > rule.above)
            and (rule.max is None or v <= rule.max))


def check_value(rule: Rule, value: Any) -> None:
    """Raise :class:`ConfigError` when ``value`` breaks ``rule``."""
    if value is None and rule.null:
        return
    if value in rule.also and not isinstance(value, bool):
        return
    ok = _type_ok(rule.kind, value) and (rule.kind not in ("int", "number") or _in_bounds(rule, value))
    if not ok:
        shown = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
        hint = f"; {rule.hint}" if rule.hint else ""
        raise ConfigError(f"{rule.key} must be {_requirement(rule)}, got {shown!r}{hint}")


_OPTIM = ("lr", "weight_decay", "betas", "warmup_steps", "total_steps", "min_lr_ratio")
_CHECKPOINT = ("every_n_steps", "keep")

#: every key of each fixed config node; a key not listed is refused
SCHEMAS: Dict[str, Tuple[str, ...]] = {
    "optim": _OPTIM,
    "checkpoint": _CHECKPOINT,
    "stage2.optim": _OPTIM,
    "stage2.checkpoint": _CHECKPOINT,
    # = encoder, decoder, field, renderer + moremouse.models.reconstructor.HINT_KEYS (test_config_schemas)
    "model": ("encoder", "decoder", "field", "renderer", "render_resolution", "rays_per_view", "patch_size",
              "patch_stride", "frame", "input_camera", "lift", "pixel_encoder", "pretrained_triposr"),
    "loss": ("terms",),  # each term: {weight, name?, ...its constructor's arguments} (checked when built)
    "stage2.loss": ("terms",),
    "data": ("name", "root", "generation", "engine", "shard_range", "sample", "loader"),
    "data.generation": ("source", "renderer", "num_frames", "seed", "resolution", "radius", "fov_deg", "train",
                        "eval", "scenes_per_shard"),
    "data.generation.train": ("max_frames", "sets_per_frame", "views_per_scene", "include_poles", "jitter", "rig"),
    "data.generation.eval": ("max_frames", "views", "rig"),
    "data.engine": ("name", "devices", "accelerator", "num_nodes"),
    "data.sample": ("num_target_views", "input_fraction", "input_size", "seed"),
    "data.loader": ("batch_size", "num_workers", "val_scenes", "pin_memory"),
    # = the fields of moremouse.evaluation.runner.EvalConfig (tests/test_config_schemas.py keeps them equal)
    "eval": ("max_scenes", "hull_resolution", "hull_step", "input_fraction", "input_size", "seed", "lpips_trunk",
             "allow_random_lpips_trunk", "preview_scenes", "resolution", "controls", "control_methods",
             "embedding_scores"),
}

# the avatar: = the options of moremouse.avatar.model.AGAMAvatar (+ loss) / AvatarLoss / the avatar data
# module (tests/test_avatar.py keeps them equal)
SCHEMAS["avatar"] = ("uv_resolution", "networks", "base_channels", "depth", "style_dim", "max_channels", "pose_code",
                     "embedding", "texel_bias", "bias_gain", "offset_scale_mm", "init_opacity", "init_scale",
                     "init_thickness", "init_color", "init_texture", "background", "splatter", "init_size",
                     "supersample", "loss")
SCHEMAS["avatar.loss"] = ("l1", "ssim", "lpips", "tv", "offset", "mask", "lpips_trunk")
SCHEMAS["avatar_data"] = ("root", "synthetic", "frame_range", "num_frames", "holdout_frames", "holdout_cameras",
                          "views_per_step", "val_frames", "eval_frames", "lpips_trunk", "num_workers", "seed")
SCHEMAS["avatar_data.synthetic"] = ("num_frames", "fps", "seed", "image_size", "calibration", "calibration_size",
                                    "keep_distortion", "arena_center", "background", "frames_per_call",
                                    "save_vertices", "progress", "renderer", "preview")

#: component nodes checked against their component's constructor: node -> (kind, arguments the code passes)
COMPONENT_NODES: Dict[str, Tuple[str, Tuple[str, ...]]] = {
    "data.generation.source": ("scene_source", ("body", "poses", "renderer")),
    "data.generation.renderer": ("renderer", ()),
    "model.encoder": ("encoder", ()),
    "model.decoder": ("triplane_decoder", ()),
    "model.field": ("field", ()),
    "model.renderer": ("volume_renderer", ()),
    "stage2.model.renderer": ("volume_renderer", ()),
}

_SCHEMA_GROUPS = {"data": [k for k in SCHEMAS if k.startswith("data")] + [k for k in COMPONENT_NODES
                                                                          if k.startswith("data")],
                  "eval": ["eval"], "train": ["optim", "checkpoint", "stage2.optim", "stage2.checkpoint", "loss", "stage2.loss",
                            "trainer", "model", "model.encoder", "model.decoder", "model.field", "model.renderer",
                            "stage2.model.renderer"]}

_SCHEMA_GROUPS["train"] += ["avatar", "avatar.loss", "avatar_data", "avatar_data.synthetic"]

#: top-level keys of each command's config (``hydra`` is Hydra's own); a key not listed is refused
TOP_LEVEL: Dict[str, Tuple[str, ...]] = {
    # configs/train.yaml and its groups; avatar / avatar_data / holdout_camera: the AGAM experiments
    "train": ("task_name", "experiment_name", "seed", "system", "fg_ray_fraction", "ckpt_path", "checkpoint",
              "final_eval", "eval_baselines", "eval_viewpoint", "pose_estimator", "paths", "body", "pose_prior", "data", "model", "loss", "optim",
              "trainer", "stage2", "eval", "logger", "avatar", "avatar_data", "holdout_camera", "hydra"),
}

#: Trainer arguments moremouse sets itself (build_trainer) or reads from another key
_TRAINER_OWN = {"default_root_dir": "the run folder (hydra.run.dir)", "logger": "logger=csv|tensorboard|wandb|none",
                "callbacks": "set by moremouse-train", "resume_from_checkpoint": "ckpt_path=..."}


def _node_keys(cfg: Any, key: str) -> Optional[list]:
    node = _lookup(cfg, key)
    if node is _ABSENT or node is None:
        return None
    if OmegaConf.is_dict(node) or isinstance(node, dict):
        return [str(k) for k in node.keys()]
    raise ConfigError(f"{key} must be a mapping of options, got {node!r}")


def _refuse(key: str, unknown: Iterable[str], known: Iterable[str]) -> None:
    unknown = sorted(unknown)
    if unknown:
        raise ConfigError(f"{key}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(known))}")


def _check_trainer(cfg: Any) -> None:
    keys = _node_keys(cfg, "trainer")
    if keys is None:
        return
    import inspect

    import lightning.pytorch as L

    for k in keys:
        if k in _TRAINER_OWN:
            raise ConfigError(f"trainer.{k} cannot be set: {_TRAINER_OWN[k]}")
    known = set(inspect.signature(L.Trainer.__init__).parameters) - {"self"} | {"progress_refresh_rate"}
    _refuse("trainer", set(keys) - known, known)


def _check_component(cfg: Any, key: str) -> None:
    if _node_keys(cfg, key) is None:
        return
    from ..registry import unknown_options
    from .config import plain_dict

    kind, passed = COMPONENT_NODES[key]
    node = plain_dict(_lookup(cfg, key))
    if "name" in node:
        unknown, known = unknown_options(kind, node["name"], set(node) - {"name"})
        _refuse(key, unknown, sorted(set(known) - set(passed)) + ["name"])


def _check_loss_terms(cfg: Any, key: str) -> None:
    """Each ``{label: {weight, name?, ...}}`` term takes only its loss component's options."""
    if _node_keys(cfg, key) is None:
        return
    from ..registry import unknown_options
    from .config import plain_dict

    for label, spec in plain_dict(_lookup(cfg, key)).items():
        if isinstance(spec, dict):
            opts = set(spec) - {"weight", "name"}
            unknown, known = unknown_options("loss", spec.get("name", label), opts)
            _refuse(f"{key}.{label}", unknown, list(known) + ["weight", "name"])


def check_top_level(cfg: Any, command: str) -> None:
    """Refuse a top-level key that ``command``'s config (:data:`TOP_LEVEL`) does not have."""
    known = TOP_LEVEL[command]
    keys = [str(k) for k in cfg.keys()] if cfg is not None else []
    unknown = sorted(set(keys) - set(known))
    if unknown:
        raise ConfigError(f"unknown top-level key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} (a typo, or "
                          f"an override such as +{unknown[0]}=... that nothing reads); known: "
                          f"{', '.join(sorted(set(known) - {'hydra'}))}")


def check_keys(cfg: Any, groups: Iterable[str]) -> None:
    """Refuse keys that no schema of ``groups`` admits (one :class:`ConfigError` naming key and known keys)."""
    for group in groups:
        if group in TOP_LEVEL and isinstance(cfg, DictConfig):
            check_top_level(cfg, group)
        for key in _SCHEMA_GROUPS.get(group, ()):
            if key == "trainer":
                _check_trainer(cfg)
            elif key in ("loss", "stage2.loss"):
                _refuse(key, set(_node_keys(cfg, key) or ()) - set(SCHEMAS[key]), SCHEMAS[key])
                _check_loss_terms(cfg, f"{key}.terms")
            elif key in COMPONENT_NODES:
                _check_component(cfg, key)
            else:
                keys = _node_keys(cfg, key)
                if keys is not None:
                    _refuse(key, set(keys) - set(SCHEMAS[key]), SCHEMAS[key])


#: bodies that read ``texture_path`` images in MAMMAL's UV layout (textures.txt / faces_tex.txt)
MAMMAL_UV_BODIES = ("mammal",)


def check_body_texture(cfg: Any) -> None:
    """A ``body.texture_path`` / ``texture_rows`` on a body without MAMMAL's UVs is refused in one line
    (the procedural body has its own UV atlas, so a MAMMAL-UV image would land on the wrong surface)."""
    body = _lookup(cfg, "body")
    if body is _ABSENT or body is None or not (OmegaConf.is_dict(body) or isinstance(body, dict)):
        return
    name = body.get("name")
    given = [k for k in ("texture_path", "texture_rows") if body.get(k) is not None]
    if given and name not in MAMMAL_UV_BODIES:
        raise ConfigError(f"body.{given[0]}: textures are read in MAMMAL's UV layout, and body {name!r} has "
                          "its own, different UVs; use body=mammal with body.texture_path (or drop the option)")
    path = body.get("texture_path")
    if path is not None:
        from pathlib import Path

        from ..body.texture import MAMMAL_UV_TEXTURES
        from ..errors import InputNotFoundError

        if str(path) not in MAMMAL_UV_TEXTURES and not Path(str(path)).expanduser().is_file():
            raise InputNotFoundError(f"body.texture_path: texture image not found: {path} (an image path, or one of "
                                     f"{', '.join(MAMMAL_UV_TEXTURES)}: a texture of the real-asset folder)")


def _step_limits(cfg: Any) -> None:
    """``trainer.max_steps=-1`` (no step limit) with ``max_epochs=-1`` (no epoch limit) would train
    forever (the schedule's length overflows); the stage-2 trainer inherits unset limits."""
    blocks = [("", None)]
    s2 = _lookup(cfg, "stage2.enabled")
    if s2 is not _ABSENT and s2:
        blocks.append(("stage2.", ""))
    for prefix, base in blocks:
        limits = []
        for key in ("max_steps", "max_epochs"):
            v = _lookup(cfg, f"{prefix}trainer.{key}")
            if v is _ABSENT and base is not None:
                v = _lookup(cfg, f"{base}trainer.{key}")
            limits.append(v)
        steps, epochs = limits
        if steps == -1 and epochs == -1:
            raise ConfigError(f"{prefix}trainer.max_steps=-1 (no step limit) needs {prefix}trainer.max_epochs >= 1 "
                              "(or null: Lightning's 1000 epochs), got -1 (no epoch limit either): the run would "
                              "never end")


def check_resolvable(cfg: Any, skip: Iterable[str] = ("hydra",)) -> None:
    """Resolve every interpolation of ``cfg`` (a DictConfig; top-level ``skip`` nodes aside); the first
    that names a key that is not there (a group deleted with ``~``, a misspelt key) is one
    :class:`ConfigError` naming the key that holds it. Other resolver failures (``${hydra:...}``
    outside a Hydra run) are left to whoever reads the value."""
    if not isinstance(cfg, DictConfig):
        return
    from omegaconf.errors import InterpolationKeyError, InterpolationToMissingValueError, OmegaConfBaseException

    for key in cfg.keys():
        if key in skip:
            continue
        try:
            value = cfg[key]
            if OmegaConf.is_config(value):
                OmegaConf.to_container(value, resolve=True)
        except (InterpolationKeyError, InterpolationToMissingValueError) as exc:
            where = getattr(exc, "full_key", None) or key
            raise ConfigError(f"{where}: {str(exc).splitlines()[0]} (a group removed with ~, or a misspelt "
                              "interpolation: restore the group or set the key)") from None
        except (OmegaConfBaseException, ValueError):
            continue


#: config nodes each command cannot run without (``~model`` would otherwise fail deep in the code)
REQUIRED: Dict[str, Tuple[str, ...]] = {
    "train": ("paths", "body", "pose_prior", "data", "model", "loss", "optim", "trainer", "eval"),
    "eval": ("paths", "body", "pose_prior", "data", "eval"),
}


def check_required(cfg: Any, command: str) -> None:
    """Refuse a config that lacks one of ``command``'s :data:`REQUIRED` nodes (one line naming it)."""
    for key in REQUIRED.get(command, ()):
        if _lookup(cfg, key) in (_ABSENT, None):
            raise ConfigError(f"{key} is missing (removed with ~{key}?): this command needs it; choose one with "
                              f"{key}=<name>, or drop the override")


def check_config(cfg: Any, groups: Iterable[str]) -> None:
    """Check the keys (:func:`check_keys`) and values of ``groups`` (keys of :data:`GROUPS`) that ``cfg``
    has; the first bad one raises :class:`ConfigError` (``<key> must be <what>, got <value>``)."""
    groups = list(groups)
    check_resolvable(cfg)
    for group in groups:
        if isinstance(cfg, DictConfig):
            check_required(cfg, group)
    check_keys(cfg, groups)
    if "data" in groups:
        check_body_texture(cfg)
    for group in groups:
        for rule in GROUPS[group]:
            value = _lookup(cfg, rule.key)
            if value is not _ABSENT:
                check_value(rule, value)
    if "train" in groups:
        _step_limits(cfg)


__all__ = ["COMPONENT_NODES", "GROUPS", "MAMMAL_UV_BODIES", "MAX_PIXELS", "Rule", "SCHEMAS", "TOP_LEVEL",
           "REQUIRED", "check_body_texture", "check_config", "check_keys", "check_required", "check_resolvable",
           "check_top_level", "check_value"]
