"""Which scenes the dense-view dataset holds: frames, view sets, cameras, shards.

Train: every frame of the first third of the pose sequence (optionally an even subset),
``sets_per_frame`` independent sphere view sets each. Eval: frames of the last third with the
4 orthogonal views. Global shard ids = train shards, then eval shards.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..cameras import Cameras, orthogonal_eval_rig, sphere_rig
from ..errors import ConfigError

SPLITS = ("train", "eval")


@dataclass(frozen=True)
class SceneSpec:
    key: str
    split: str
    frame: int
    set: int
    seed: int


def config_hash(*parts: Any, length: int = 12) -> str:
    """Stable hash of JSON-able config parts (the dataset folder name)."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha1(blob).hexdigest()[:length]


def even_subset(frames: Sequence[int], max_frames: Optional[int]) -> List[int]:
    """At most ``max_frames`` evenly spaced entries of ``frames`` (all when None)."""
    frames = list(frames)
    if max_frames is None or max_frames >= len(frames):
        return frames
    if max_frames < 1:
        raise ConfigError(f"max_frames (data.generation.train / eval) must be >= 1 or null, got {max_frames}")
    idx = np.linspace(0, len(frames) - 1, int(max_frames)).round().astype(int)
    return [frames[i] for i in idx]


def split_frames(num_frames: int, split: str) -> List[int]:
    """Frame indices of a split via the pose prior's ``time_split`` (first / last third)."""
    from ..body import time_split

    which = {"train": "train", "eval": "test"}[split]
    return [int(i) for i in np.asarray(time_split(num_frames, which)).reshape(-1)]


def view_set_seed(seed: int, frame: int, set_index: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(frame), int(set_index)]).generate_state(1)[0])


def plan_scenes(gen: Dict[str, Any]) -> Dict[str, List[SceneSpec]]:
    """{split: [SceneSpec]} from the ``generation`` config."""
    n = gen["num_frames"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 3:
        raise ConfigError(f"data.generation.num_frames must be an integer >= 3 (the first and last thirds of the "
                          f"pose sequence are the train and eval frames), got {n!r}")
    tr, ev = gen["train"], gen["eval"]
    out: Dict[str, List[SceneSpec]] = {"train": [], "eval": []}
    for f in even_subset(split_frames(n, "train"), tr.get("max_frames")):
        for s in range(int(tr["sets_per_frame"])):
            out["train"].append(SceneSpec(f"f{f:06d}s{s}", "train", f, s, view_set_seed(gen["seed"], f, s)))
    for f in even_subset(split_frames(n, "eval"), ev.get("max_frames")):
        out["eval"].append(SceneSpec(f"f{f:06d}e", "eval", f, 0, 0))
    if not out["train"]:
        raise ConfigError(f"the dense-view train split has no scenes (data.generation.train.sets_per_frame="
                          f"{tr.get('sets_per_frame')!r}, max_frames={tr.get('max_frames')!r}): both must be >= 1")
    return out


def rig_cameras(rig: Any, common: Dict[str, Any], where: str, resolution: int) -> Cameras:
    """Cameras of the ``rig`` kind component named by ``rig`` (``{name: key, **options}`` or a key).

    ``common`` (radius, fov_deg, resolution, ...) is passed where the rig's signature takes it; the
    rig's own options override it. The rig must return square ``resolution`` px :class:`Cameras`."""
    import inspect

    from ..registry import build, find

    cfg = {"name": rig} if isinstance(rig, str) else dict(rig)
    if "name" not in cfg:
        raise ConfigError(f"{where} needs a 'name' (a rig key, see moremouse-list rig), got {cfg!r}")
    key = cfg.pop("name")
    params = inspect.signature(find("rig", key)).parameters
    kwargs = {k: v for k, v in common.items() if k in params}
    kwargs.update(cfg)
    cams = build("rig", key, **kwargs)
    if not isinstance(cams, Cameras) or (cams.width, cams.height) != (resolution, resolution):
        got = f"{cams.width}x{cams.height} px cameras" if isinstance(cams, Cameras) else type(cams).__name__
        raise ConfigError(f"{where}: the rig must return Cameras of data.generation.resolution² = "
                          f"{resolution}x{resolution} px, got {got}")
    return cams


def scene_cameras(gen: Dict[str, Any], spec: SceneSpec) -> Cameras:
    """A scene's cameras: the ``sphere`` rig (train) / ``eval4`` rig (eval) unless the split's ``rig``
    names another ``rig`` component."""
    res = int(gen["resolution"])
    common = {"radius": float(gen["radius"]), "fov_deg": float(gen["fov_deg"]), "resolution": res}
    if spec.split == "train":
        tr = gen["train"]
        if tr.get("rig") is not None:
            common.update(num_views=int(tr["views_per_scene"]), include_poles=bool(tr.get("include_poles", True)),
                          seed=spec.seed, jitter=float(tr.get("jitter", 0.0)))
            return rig_cameras(tr["rig"], common, "data.generation.train.rig", res)
        return sphere_rig(int(tr["views_per_scene"]), radius=float(gen["radius"]), fov_deg=float(gen["fov_deg"]),
                          resolution=res, include_poles=bool(tr.get("include_poles", True)), seed=spec.seed,
                          jitter=float(tr.get("jitter", 0.0)))
    if gen["eval"].get("rig") is not None:
        return rig_cameras(gen["eval"]["rig"], common, "data.generation.eval.rig", res)
    return orthogonal_eval_rig(radius=float(gen["radius"]), fov_deg=float(gen["fov_deg"]), resolution=res,
                               views=tuple(gen["eval"].get("views", ("front", "back", "left", "right"))))


def shard_table(plan: Dict[str, List[SceneSpec]], scenes_per_shard: int) -> List[Tuple[str, int, List[SceneSpec]]]:
    """Global shard list [(split, shard index within split, scenes)]: train first, then eval."""
    if scenes_per_shard < 1:
        raise ConfigError(f"data.generation.scenes_per_shard must be >= 1, got {scenes_per_shard}")
    table = []
    for split in SPLITS:
        specs = plan[split]
        for j in range(0, len(specs), scenes_per_shard):
            table.append((split, j // scenes_per_shard, specs[j:j + scenes_per_shard]))
    return table


def select_range(n: int, shard_range: Optional[Sequence[int]]) -> range:
    """Global shard ids ``[start, stop)`` (None = all; stop may be null / exceed ``n``)."""
    if shard_range is None:
        return range(n)
    if len(shard_range) != 2:
        raise ConfigError(f"data.shard_range must be [start, stop), got {list(shard_range)}")
    start, stop = shard_range
    start = int(start or 0)
    stop = n if stop is None else min(int(stop), n)
    if start < 0 or start > stop:
        raise ConfigError(f"data.shard_range [{start}, {stop}) is not a valid range of the {n} shards")
    return range(start, stop)
