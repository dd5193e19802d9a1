"""``moremouse-reconstruct``: a trained checkpoint turns photos, folders or videos of a mouse into
coloured meshes (OBJ / PLY / GLB), novel-view sheets and turntables (docs/reconstruct.md).

Importing the package registers the built-in ``segmenter`` keys; the rest loads on use.
"""

from . import segmenters, segmenters_weighted  # noqa: F401  (registration)
from .segmenters import Segmenter

__all__ = ["Segmenter", "segmenters", "segmenters_weighted"]
