"""LightningDataModule for the dense-view data: generates the configured dataset on first use
(into ``<paths.data_dir>/dense_view-<config hash>``), then serves train / val / test loaders.

val = the first ``loader.val_scenes`` eval scenes with fixed views; test = every eval scene; both
render every held-out view but the input (whatever ``num_target_views`` the training uses).
train = :class:`ResumableLoader` over :class:`EpochShuffle`: the order is a function of (seed, epoch)
and the loader's position travels with Lightning checkpoints, so a run resumed mid-epoch (or after
a kill) trains on what the uninterrupted run would have (tests/test_resume_equivalence.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, Optional

import lightning as L
import torch
from torch.utils.data import DataLoader, Sampler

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
        data = self.datasets[split]
        common = dict(batch_size=bs, num_workers=nw, collate_fn=collate_scenes, persistent_workers=nw > 0,
                      pin_memory=bool(self.loader.get("pin_memory", False)))
        if not shuffle:
            return DataLoader(data, shuffle=False, **common)
        # the order and the loader's worker seeds come from their own generators (seeded by the
        # run's seed), not from the global RNG stream, so a resumed run draws what the run would have
        seed = torch.initial_seed()
        return ResumableLoader(data, sampler=EpochShuffle(len(data), seed), drop_last=len(data) > bs,
                               generator=torch.Generator().manual_seed(seed), **common)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)


class EpochShuffle(Sampler):
    """The training order: epoch ``epoch`` visits the scenes in a permutation drawn from a generator
    seeded by (``seed``, ``epoch``), skipping its first ``start`` samples (both set by
    :class:`ResumableLoader` before each pass). Unlike ``shuffle=True`` it draws nothing from the
    global RNG."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.seed, self.epoch, self.start = int(n), int(seed), 0, 0

    def order(self, epoch: int) -> list:
        g = torch.Generator().manual_seed((self.seed * 1_000_003 + int(epoch)) % (2 ** 63))
        return torch.randperm(self.n, generator=g).tolist()

    def __iter__(self):
        # each pass moves to the next epoch: under DDP Lightning wraps this sampler (its
        # DistributedSamplerWrapper iterates it once per epoch), and ResumableLoader does not set it
        order = self.order(self.epoch)[self.start:]
        self.epoch, self.start = self.epoch + 1, 0
        return iter(order)

    def __len__(self) -> int:
        return self.n


class ResumableLoader(DataLoader):
    """The training loader, resumable mid-epoch. It counts its own passes over the data and the
    samples of the current pass it has handed out; Lightning stores :meth:`state_dict` in every
    checkpoint and gives it back to :meth:`load_state_dict` before a resumed run iterates, so the
    resumed run continues the interrupted pass in its order (a plain shuffling loader would start
    a new permutation there, and the global-RNG draws of the following steps would shift)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._epoch, self._pos = 0, 0

    def _pass_size(self) -> int:
        n, bs = len(self.sampler), int(self.batch_size)
        return (n // bs) * bs if self.drop_last else n

    def __iter__(self):
        sampler = self.sampler
        if self._pos >= self._pass_size():  # the previous pass is complete
            self._epoch, self._pos = self._epoch + 1, 0
        if isinstance(sampler, EpochShuffle):
            sampler.epoch, sampler.start = self._epoch, self._pos
        else:  # a sampler Lightning substituted (DDP): no mid-epoch skip
            self._pos = 0
        for batch in super().__iter__():
            self._pos = min(self._pos + int(self.batch_size), self._pass_size())
            yield batch

    def state_dict(self) -> Dict[str, int]:
        return {"epoch": self._epoch, "samples": self._pos}

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        if state:
            self._epoch, self._pos = int(state["epoch"]), int(state["samples"])
