"""Dense-view dataset: scene sources, sharded storage, generation, the training dataset and
its LightningDataModule, and the input preprocessing shared with inference."""

from .preprocess import invert_points, preprocess_input, transform_intrinsics
from .codec import FIELDS
from .shards import ShardReader, read_manifest, write_shard
from .plan import SceneSpec, plan_scenes, scene_cameras, shard_table
from .sources import MeshBodySource
from .generate import DenseViewGenerator, dataset_root, ensure_dataset
from .dataset import DenseViewDataset, cameras_from_sample, collate_scenes

def __getattr__(name: str):
    # The DataModule imports Lightning (seconds); load it only when it is asked for.
    if name == "DenseViewDataModule":
        from .datamodule import DenseViewDataModule

        return DenseViewDataModule
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["preprocess_input", "transform_intrinsics", "invert_points", "FIELDS", "ShardReader", "read_manifest",
           "write_shard", "SceneSpec", "plan_scenes", "scene_cameras", "shard_table", "MeshBodySource",
           "DenseViewGenerator", "dataset_root", "ensure_dataset", "DenseViewDataset",
           "cameras_from_sample", "collate_scenes", "DenseViewDataModule"]
