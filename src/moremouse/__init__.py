"""moremouse: monocular dense 3D reconstruction of the laboratory mouse (MoReMouse, AAAI 2026).

Pipeline stages live in sub-packages: ``body`` (articulated models, pose priors), ``cameras``,
``render`` (mesh rasterizer, Gaussian splatting), ``embedding`` (geodesic surface embeddings),
``capture`` (multi-view captures), ``data`` (dense-view dataset), ``models`` (triplane LRM),
``losses``, ``metrics``, ``baselines`` and ``cli``. Components are found by key in
:mod:`moremouse.registry`.
"""

__version__ = "0.1.0"
