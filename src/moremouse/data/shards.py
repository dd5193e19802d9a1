"""Sharded storage of dense-view scenes: WebDataset-style tar shards + one JSON index per shard.

Layout (docs/dataset_format.md)::

    <root>/<split>/shard-000000.tar    scenes 0..S-1: <key>.json + <key>.<view>.<field>.<ext>
    <root>/<split>/shard-000000.json   index: member offsets, scene keys; written *after* the tar,
                                       so its presence (with matching tar size) marks the shard done
    <root>/manifest.json               summary written once every planned shard is done

Both files are written to a temp name then renamed; a crash never leaves a half-written scene.
"""

from __future__ import annotations

import json
import os
import tarfile
import time
from collections import OrderedDict
from io import BytesIO
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence

import numpy as np

from ..errors import InputError, InputNotFoundError
from ..utils.files import read_json
from ..utils.paths import atomic_path
from .codec import FIELDS, decode, encode, member_name

FORMAT = "moremouse-dense-view/1"


def shard_name(index: int) -> str:
    return f"shard-{index:06d}"


def write_shard(split_dir: Path, index: int, scenes: Sequence[dict]) -> dict:
    """Write one shard atomically and return its index dict.

    Args:
        scenes: each ``{"key": str, "meta": json-able dict, "views": {field: (N,H,W,C) array}}``.
    """
    split_dir = Path(split_dir)
    name = shard_name(index)
    tar_path, idx_path = split_dir / f"{name}.tar", split_dir / f"{name}.json"
    entries: List[dict] = []
    with atomic_path(tar_path) as tmp:
        with tarfile.open(tmp, "w", format=tarfile.USTAR_FORMAT) as tar:
            for scene in scenes:
                key = scene["key"]
                if "." in key or "/" in key:
                    raise ValueError(f"scene key {key!r} may not contain '.' or '/'")
                views = {f: np.asarray(v) for f, v in scene["views"].items()}
                counts = {v.shape[0] for v in views.values()}
                if len(counts) != 1:
                    raise ValueError(f"scene {key}: fields have different view counts {counts}")
                n = counts.pop()
                _add(tar, f"{key}.json", json.dumps(scene["meta"]).encode())
                for v in range(n):
                    for field, arr in views.items():
                        _add(tar, member_name(key, v, field), encode(field, arr[v]))
                entries.append({"key": key, "num_views": n, "fields": sorted(views), **_summary(scene["meta"])})
        offsets = {m.name: [m.offset_data, m.size] for m in tarfile.open(tmp, "r").getmembers()}
        size = tmp.stat().st_size
    for e in entries:
        e["members"] = {k[len(e["key"]) + 1:]: v for k, v in offsets.items() if k.split(".", 1)[0] == e["key"]}
    index_doc = {"format": FORMAT, "shard": name, "tar": tar_path.name, "size": size, "scenes": entries,
                 "written": time.strftime("%Y-%m-%dT%H:%M:%S")}
    with atomic_path(idx_path) as tmp:
        tmp.write_text(json.dumps(index_doc))
    return index_doc


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    info.mtime = 0  # deterministic bytes for identical content
    tar.addfile(info, BytesIO(data))


def _summary(meta: dict) -> dict:
    return {k: meta[k] for k in ("frame", "set", "split") if k in meta}


def read_shard_index(split_dir: Path, index: int) -> Optional[dict]:
    """The index of a *complete* shard, or None (missing, unreadable, or tar size mismatch)."""
    name = shard_name(index)
    idx_path, tar_path = Path(split_dir) / f"{name}.json", Path(split_dir) / f"{name}.tar"
    try:
        doc = json.loads(idx_path.read_text())
    except (OSError, ValueError):
        return None
    if doc.get("format") != FORMAT or not tar_path.is_file() or tar_path.stat().st_size != doc.get("size"):
        return None
    return doc


def shard_complete(split_dir: Path, index: int, keys: Sequence[str]) -> bool:
    doc = read_shard_index(split_dir, index)
    return doc is not None and [s["key"] for s in doc["scenes"]] == list(keys)


def remove_stale_temps(split_dir: Path, index: int) -> int:
    """Delete temp files a killed writer left for this shard (only this shard: other ranks may be
    writing theirs right now). Returns how many were removed."""
    name = shard_name(index)
    n = 0
    for p in Path(split_dir).glob(f".{name}.*"):
        p.unlink(missing_ok=True)
        n += 1
    return n


def write_manifest(root: Path, doc: dict) -> Path:
    path = Path(root) / "manifest.json"
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=1))
    return path


def read_manifest(root: Path) -> dict:
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no dense-view manifest (generate the data with moremouse-render)")
    doc = read_json(path, "dense-view manifest")
    got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
    if got != FORMAT:
        raise InputError(f"{path}: expected format {FORMAT!r}, got {got!r}")
    return doc


class ShardReader:
    """Random access to the scenes of one split, straight from the tar bytes via the shard
    indices (``os.pread``: safe to share across DataLoader worker processes).

    Keeps at most ``max_open`` shard files open and ``max_meta`` scene metadata dicts (LRU).
    """

    def __init__(self, split_dir: Path, shards: Optional[Iterable[int]] = None, max_open: int = 8,
                 max_meta: int = 256) -> None:
        self.split_dir = Path(split_dir)
        if shards is None:
            shards = sorted(int(p.stem.split("-")[1]) for p in self.split_dir.glob("shard-*.json"))
        self.scenes: List[dict] = []
        self.tar_of: List[str] = []
        for i in shards:
            doc = read_shard_index(self.split_dir, i)
            if doc is None:
                raise InputNotFoundError(f"{self.split_dir / shard_name(i)}.tar: shard missing or incomplete "
                                        "(re-run moremouse-render to finish it)")
            for s in doc["scenes"]:
                self.scenes.append(s)
                self.tar_of.append(doc["tar"])
        self.max_open, self.max_meta = max_open, max_meta
        self._fds: "OrderedDict[str, int]" = OrderedDict()
        self._meta: "OrderedDict[int, dict]" = OrderedDict()
        self._pid = os.getpid()

    def __len__(self) -> int:
        return len(self.scenes)

    def _read(self, i: int, member: str) -> bytes:
        if os.getpid() != self._pid:  # forked worker: descriptors are fine, but keep the LRU per process
            self._fds, self._meta, self._pid = OrderedDict(), OrderedDict(), os.getpid()
        tar = self.tar_of[i]
        fd = self._fds.pop(tar, None)
        if fd is None:
            fd = os.open(self.split_dir / tar, os.O_RDONLY)
            while len(self._fds) >= self.max_open:
                os.close(self._fds.popitem(last=False)[1])
        self._fds[tar] = fd
        try:
            offset, size = self.scenes[i]["members"][member]
        except KeyError:
            raise InputError(f"{self.where(i, member)}: no such member in the shard index") from None
        data = os.pread(fd, size, offset)
        if len(data) != size:
            raise InputError(f"{self.where(i, member)}: truncated member (re-render this shard with moremouse-render)")
        return data

    def where(self, i: int, member: str) -> str:
        """``<shard tar>: scene <key>, member <name>`` for error messages."""
        key = self.scenes[i]["key"]
        return f"{self.split_dir / self.tar_of[i]}: scene {key}, member {key}.{member}"

    def meta(self, i: int) -> dict:
        if i in self._meta:
            self._meta.move_to_end(i)
            return self._meta[i]
        try:
            m = json.loads(self._read(i, "json"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise InputError(f"{self.where(i, 'json')}: corrupt scene metadata ({type(exc).__name__}); "
                             "re-render this shard with moremouse-render") from exc
        self._meta[i] = m
        while len(self._meta) > self.max_meta:
            self._meta.popitem(last=False)
        return m

    def views(self, i: int, views: Sequence[int], fields: Sequence[str]) -> Dict[str, np.ndarray]:
        """{field: (V,H,W,C) float32} for the chosen views of scene ``i``."""
        out = {}
        for f in fields:
            ext = FIELDS[f][0]
            out[f] = np.stack([decode(f, self._read(i, m), self.where(i, m))
                               for m in (f"{v:03d}.{f}.{ext}" for v in views)])
        return out

    def close(self) -> None:
        for fd in self._fds.values():
            os.close(fd)
        self._fds.clear()

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order
        try:
            self.close()
        except Exception:
            pass

    def __getstate__(self) -> dict:  # picklable for spawn-based DataLoader workers
        d = dict(self.__dict__)
        d["_fds"], d["_meta"] = OrderedDict(), OrderedDict()
        return d
