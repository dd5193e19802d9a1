"""Loading pickles that came with a downloaded model without running the code they could name.

``pickle.load`` calls whatever callables a file names (``__reduce__`` can name ``os.system``), so
the MAMMAL model folder's pickles go through :func:`load_pickle`, whose unpickler resolves only an
allow-list: numpy arrays, dtypes and scalars, scipy sparse matrices, and the plain containers
(list, tuple, dict, set, ...; most need no global at all). Any other global is refused, with one
:class:`UnsafePickleError` line naming the file and the global, before anything is called.
"""

from __future__ import annotations

import _compat_pickle
import importlib
import os
import pickle
from typing import Any, Callable, Dict, Tuple

from ..errors import InputError
from .files import existing_file

#: numpy's private pickle helpers moved from numpy.core to numpy._core in numpy 2
_NUMPY_CORE = ("numpy.core", "numpy._core")
_SPARSE_CLASSES = ("csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array")
_SPARSE_MODULES = ("scipy.sparse", "scipy.sparse._csc", "scipy.sparse._csr", "scipy.sparse._coo",
                   "scipy.sparse.csc", "scipy.sparse.csr", "scipy.sparse.coo", "scipy.sparse._arrays")

ALLOWED = frozenset(
    {("numpy", "ndarray"), ("numpy", "dtype")}
    | {(f"{core}.multiarray", name) for core in _NUMPY_CORE for name in ("_reconstruct", "scalar")}
    | {(f"{core}.numeric", "_frombuffer") for core in _NUMPY_CORE}
    | {("builtins", name) for name in ("set", "frozenset", "complex", "bytes", "bytearray", "slice")}
    | {("collections", "OrderedDict"), ("_codecs", "encode")}  # _codecs.encode: bytes in protocol-2 files
    | {(mod, name) for mod in _SPARSE_MODULES for name in _SPARSE_CLASSES}
)


class UnsafePickleError(InputError):
    """A pickle names a global outside the allow-list (it could run arbitrary code)."""


def _import(module: str) -> Any:
    """``module``, read from numpy's new location when the file names the old one."""
    candidates = [module]
    if module.startswith("numpy.core."):
        candidates.insert(0, "numpy._core." + module[len("numpy.core."):])
    for name in candidates:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise ImportError(module)


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals in :data:`ALLOWED`."""

    def __init__(self, file, source: Any = "pickle", **kwargs: Any) -> None:
        super().__init__(file, **kwargs)
        self.source = source
        self._cache: Dict[Tuple[str, str], Callable] = {}

    def find_class(self, module: str, name: str) -> Any:
        # Python 2 names (__builtin__.set, ...) as pickle maps them for protocols < 3 (no Python 3
        # module has a Python 2 name, so mapping every protocol changes nothing else)
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        if (module, name) not in ALLOWED:
            raise UnsafePickleError(f"{self.source}: refusing to unpickle the global {module}.{name} (only numpy "
                                    "arrays, scipy sparse matrices and plain containers are loaded; a pickle "
                                    "naming other code could run it)")
        key = (module, name)
        if key not in self._cache:
            self._cache[key] = getattr(_import(module), name)
        return self._cache[key]

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"{self.source}: refusing a pickle with persistent ids (not a plain data pickle)")


def load_pickle(path: os.PathLike, what: str = "pickle file") -> Any:
    """The object in ``path``, unpickled with :class:`RestrictedUnpickler`.

    Raises:
        InputNotFoundError: no such file.
        UnsafePickleError: the file names a global outside the allow-list (nothing was run).
        InputError: an empty, truncated or corrupt file.
    """
    p = existing_file(path, what)
    with open(p, "rb") as fh:
        try:
            # latin1: numpy arrays pickled by Python 2 store their bytes as str
            return RestrictedUnpickler(fh, source=p, encoding="latin1").load()
        except UnsafePickleError:
            raise
        except Exception as exc:  # EOFError, UnpicklingError, ValueError, ... of a damaged file
            detail = " ".join(str(exc).split())[:120] or type(exc).__name__
            raise InputError(f"{p}: not a readable {what} ({type(exc).__name__}: {detail})") from exc


__all__ = ["ALLOWED", "RestrictedUnpickler", "UnsafePickleError", "load_pickle"]
