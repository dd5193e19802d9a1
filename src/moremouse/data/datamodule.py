"""LightningDataModule for the dense-view data: generates the configured dataset on first use
(into ``<paths.data_dir>/dense_view-<config hash>``), then serves train / val / test loaders.

val = the first ``loader.val_scenes`` eval scenes with fixed views; test = every eval scene; both
render every held-out view but the input (whatever ``num_target_views`` the training uses).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, Optional

import lightning as L
from torch.utils.data import DataLoader

from ..registry import register
from .dataset import DenseViewDataset, collate_scenes
from ..utils.config import plain_dict
from .generate import dataset_root, ensure_dataset


@register("dataset", "dense_view_datamodule")
class DenseViewDataModule(L.LightningDataModule):
    """Args: ``data`` (configs/data/*.yaml), ``body`` and ``pose_prior`` registry configs (they
    determine the pixels, so they are part of the dataset hash), ``data_dir`` (paths.data_dir)."""

    def __init__(self, data: Any, body: Any, pose_prior: Any, data_dir: str, progress: bool = True) -> None:
        super().__init__()
        self.data, self.body, self.pose_prior = plain_dict(data), plain_dict(body), plain_dict(pose_prior)
        self.data_dir, self.progress = data_dir, progress
        self.sample = dict(self.data.get("sample") or {})
        self.loader = dict(self.data.get("loader") or {})
        self.datasets: Dict[str, DenseViewDataset] = {}

    @classmethod
    def from_config(cls, cfg: Any, **kw: Any) -> "DenseViewDataModule":
        """From a full run config with ``data``, ``body``, ``pose_prior`` and ``paths.data_dir``."""
        return cls(cfg.data, cfg.body, cfg.pose_prior, str(cfg.paths.data_dir), **kw)

    @property
    def root(self) -> Path:
        if self.data.get("root"):
            return Path(self.data["root"])
        return dataset_root(self.data_dir, self.data["generation"], self.body, self.pose_prior)

    def prepare_data(self) -> None:
        # Lightning calls this on one process per node: the only place that writes
        ensure_dataset(self.data, self.body, self.pose_prior, self.data_dir, progress=self.progress)

    def _make(self, split: str, **kw: Any) -> DenseViewDataset:
        s = self.sample
        # held-out scenes have few views (4 orthogonal): validate on every view but the input
        targets = None if split == "eval" else int(s.get("num_target_views", 1))
        return DenseViewDataset(str(self.root), split, num_target_views=targets,
                                input_fraction=float(s.get("input_fraction", 0.75)),
                                input_size=s.get("input_size"), seed=int(s.get("seed", 0)), **kw)

    def setup(self, stage: Optional[str] = None) -> None:
        if not (self.root / "manifest.json").is_file():
            self.prepare_data()  # direct use without a Trainer
        if "train" not in self.datasets:
            self.datasets["train"] = self._make("train")
            test = self._make("eval", deterministic=True)
            n_val = min(int(self.loader.get("val_scenes", 4)), len(test))
            self.datasets["val"] = self._make("eval", deterministic=True, scenes=range(n_val))
            self.datasets["test"] = test

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        self.setup()
        nw = int(self.loader.get("num_workers", 0))
        bs = int(self.loader.get("batch_size", 4))
        return DataLoader(self.datasets[split], batch_size=bs, shuffle=shuffle,
                          num_workers=nw, collate_fn=collate_scenes, drop_last=shuffle and len(self.datasets[split]) > bs,
                          persistent_workers=nw > 0, pin_memory=bool(self.loader.get("pin_memory", False)))

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)
