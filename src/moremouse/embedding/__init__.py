"""Geodesic surface embeddings and their HSV colours (paper: Feature Embedding for Surface Consistency).

    from moremouse.embedding import compute_embedding, vertex_embedding_colors
    res = compute_embedding(vertices, faces)        # EmbeddingResult: embedding, colors, stress, ...
    colors = vertex_embedding_colors(body)          # (V,3) in [0,1], cached per body.mesh_key()
"""

from . import objectives  # noqa: F401  (registers the embedding_loss components)
from .api import EmbeddingResult, cache_path, cached_embedding, compute_embedding, vertex_embedding_colors
from .colors import embedding_to_colors
from .geodesic import geodesic_matrix

__all__ = ["EmbeddingResult", "compute_embedding", "cached_embedding", "cache_path", "vertex_embedding_colors",
           "embedding_to_colors", "geodesic_matrix"]
