"""Settings of ``moremouse-reconstruct`` (``configs/reconstruct.yaml``) as dataclasses."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Dict, List, Optional

from ..errors import ConfigError
from ..utils.config import dataclass_from
from .camera import CameraConfig
from .mesh import MeshConfig
from .views import ViewsConfig


@dataclass
class PreprocessConfig:
    """``preprocess`` node: null = the checkpoint run's data config, else the defaults of
    :func:`moremouse.evaluation.real_frame.preprocess_settings` (0.75, the encoder's size)."""

    input_fraction: Optional[float] = None
    input_size: Optional[List[int]] = None
    mask_input: bool = True  # composite the photo over the training background with the mask


@dataclass
class PoseConfig:
    """``pose`` node: the pose estimator (:mod:`moremouse.pose`) that gives the viewpoint
    (``camera.viewpoint: estimate``) and the 22 keypoints. ``estimator``: a ``moremouse-train-pose``
    checkpoint, null = the released one (:data:`moremouse.weights.POSE_DEFAULT`); ``keypoints``:
    write the keypoint files (``keypoints.csv``, ``keypoints.png`` and the run's files)."""

    estimator: Optional[str] = None
    keypoints: bool = True


@dataclass
class SegmenterConfig:
    """``segmenter`` node: the default key for frames without a mask, and the keyword arguments
    of whichever segmenter runs (``mask=KEY`` or the default)."""

    image: str = "grabcut"  # default for one image or a folder of images
    video: str = "median_background"  # default for a video (one fixed camera)
    options: Dict[str, Any] = field(default_factory=dict)


@dataclass
class ReconstructConfig:
    """Everything the run needs besides the network (see ``configs/reconstruct.yaml``)."""

    ckpt_path: Optional[str] = None
    input: Optional[str] = None
    out: Optional[str] = None
    mask: Optional[str] = None
    pattern: Optional[str] = None
    stride: int = 1
    max_frames: Optional[int] = None
    device: str = "cpu"
    turntable: bool = False
    progress: bool = True
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    views: ViewsConfig = field(default_factory=ViewsConfig)

    NODES = {"preprocess": PreprocessConfig, "segmenter": SegmenterConfig, "camera": CameraConfig,
             "pose": PoseConfig, "mesh": MeshConfig, "views": ViewsConfig}
    #: top-level keys of configs/reconstruct.yaml that are not settings of the run
    HYDRA_KEYS = ("paths", "task_name", "ckpt", "hydra")

    def __post_init__(self) -> None:
        from ..utils.config_checks import check_config

        top = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in self.NODES}
        check_config(top, ["reconstruct"])  # stride, max_frames, flags: moremouse.utils.config_checks

    @classmethod
    def from_any(cls, cfg: Any) -> "ReconstructConfig":
        """From a DictConfig / dict with the keys of this class (and the Hydra tree's own ``paths``,
        ``hydra``, ``task_name``, ``ckpt``: ignored); any other key is refused in one line."""
        from ..utils.config import plain_dict

        d = plain_dict(cfg)
        top = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - top - set(cls.HYDRA_KEYS))
        if unknown:
            raise ConfigError(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for "
                              f"moremouse-reconstruct; known: {', '.join(sorted(top))}")
        kw = {k: v for k, v in d.items() if k in top and k not in cls.NODES}
        for name, node_cls in cls.NODES.items():
            kw[name] = dataclass_from(node_cls, d.get(name), name)
        if kw.get("mask") is not None:
            kw["mask"] = str(kw["mask"])
        return cls(**kw)

    def output_settings(self) -> Dict[str, Any]:
        """The settings that change a frame's outputs (the run record compares them on resume):
        everything but the paths, the frame selection, the device and the progress bar."""
        d = asdict(self)
        for k in ("ckpt_path", "input", "out", "pattern", "stride", "max_frames", "device", "progress"):
            d.pop(k)
        return d


__all__ = ["ReconstructConfig", "PreprocessConfig", "PoseConfig", "SegmenterConfig"]
