"""``moremouse-capture``: render a synthetic markerless_mouse_1-like multi-view capture.

    moremouse-capture out=DIR num_frames=300 image_size=256 [calibration=label3d_dannce.mat]
    moremouse-capture capture=paper out=DIR      # 18000 frames, 1152x1024, 100 fps

Re-running with the same settings on the same ``out`` resumes (complete frames are skipped).
"""

from __future__ import annotations

import json

from omegaconf import DictConfig, OmegaConf

from ._hydra import hydra_entry


@hydra_entry("capture")
def capture(cfg: DictConfig) -> None:
    """Render a synthetic multi-view capture (docs/capture_format.md)."""
    from ..capture.pipeline import default_out, run_capture

    c = OmegaConf.to_container(cfg, resolve=True)
    stats = run_capture(c, default_out(c))
    print(json.dumps(stats))


main = capture

if __name__ == "__main__":
    main()
