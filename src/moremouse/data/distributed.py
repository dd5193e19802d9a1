"""Multi-GPU / multi-process generation through Lightning's predict loop.

Each predict batch is one pending global shard id. Every DDP rank iterates the same list and
writes the ids at positions ``i % world_size == global_rank`` (not Lightning's distributed
sampler: it pads with duplicates, and two ranks must never write the same shard).
The manifest is written by rank 0 after a barrier. Command (docs/dataset_format.md)::

    moremouse-render data.engine.name=lightning data.engine.devices=8 data.engine.accelerator=gpu
"""

from __future__ import annotations

from typing import Any, Dict, List

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from .generate import DenseViewGenerator


class _ShardIds(Dataset):
    def __init__(self, ids: List[int]) -> None:
        self.ids = ids

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, i: int) -> tuple:
        return i, self.ids[i]


class ShardRenderModule(L.LightningModule):
    """``predict_step(shard_id)`` renders and writes one shard on this rank's device."""

    def __init__(self, generator: DenseViewGenerator) -> None:
        super().__init__()
        self.generator = generator
        self._anchor = torch.nn.Parameter(torch.zeros(()), requires_grad=False)  # gives the module a device

    def on_predict_start(self) -> None:
        self.generator.device = str(self.device)
        src = self.generator.source
        if hasattr(src, "to"):
            src.to(self.device)

    def predict_step(self, batch: Any, batch_idx: int) -> Dict[str, int]:
        pos, gid = int(batch[0]), int(batch[1])
        if pos % self.trainer.world_size != self.trainer.global_rank:
            return {"shard": gid, "scenes": 0}  # another rank's shard
        if self.generator.is_complete(gid):  # resumed after another rank / an earlier run wrote it
            return {"shard": gid, "scenes": 0}
        self.generator.write(gid)
        return {"shard": gid, "scenes": len(self.generator.table[gid][2])}


def run_lightning(generator: DenseViewGenerator, shard_range=None, devices: Any = 1, accelerator: str = "auto",
                  num_nodes: int = 1, progress: bool = True) -> Dict[str, Any]:
    """Generate the pending shards with ``Trainer(devices, strategy="ddp").predict``."""
    import time

    t0 = time.time()
    from .plan import select_range

    # assign over the whole range (not just the pending ids): the split must not depend on when
    # each rank looked at the disk; complete shards are skipped in predict_step
    ids = list(select_range(len(generator.table), shard_range))
    generator.claim_root()  # refuse a root generated with other settings (every rank: same answer)
    todo = generator.pending(shard_range)
    multi = (devices not in (1, "1")) or num_nodes > 1
    trainer = L.Trainer(devices=devices, accelerator=accelerator, num_nodes=num_nodes,
                        strategy="ddp" if multi else "auto", logger=False, enable_checkpointing=False,
                        enable_progress_bar=progress, enable_model_summary=False, use_distributed_sampler=False)
    loader = DataLoader(_ShardIds(ids), batch_size=None, shuffle=False)
    out = trainer.predict(ShardRenderModule(generator), loader, return_predictions=True) or []
    trainer.strategy.barrier()
    written = sum(o["scenes"] for o in out if isinstance(o, dict))
    done = generator.finalize() if trainer.is_global_zero else False
    return {"root": str(generator.root), "written_shards": len(todo), "written_scenes_this_rank": written,
            "skipped_shards": len(ids) - len(todo),
            "complete": done, "seconds": round(time.time() - t0, 3)}
