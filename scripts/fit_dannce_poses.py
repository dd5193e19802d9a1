"""Fit the body model's Ψ to the 81 labelled DANNCE frames of markerless_mouse_1 and print the residuals.

    python scripts/fit_dannce_poses.py [--body procedural|mammal] [--refit] [--json]
    python scripts/fit_dannce_poses.py --holdout 0.1 [--body ...]   # how well unlabelled keypoints are predicted

Needs the real assets (``real/markerless_mouse_1/labels.npz``; MAMMAL also ``mammal_mouse/``). The fit
is cached in the user cache (``~/.cache/moremouse/fits`` or ``$MOREMOUSE_CACHE/fits``), which is what
``pose_prior=dannce`` reads; ``--refit`` fits again. Prints the per-keypoint residual table (mm,
visible keypoints: median and 90th percentile over frames), the rearing count and the split sizes.

``--holdout F`` hides a random fraction F of the labelled keypoints (seed 0), fits the rest (not
cached) and prints the distance of the hidden keypoints' predictions to their labels, by body part.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

GROUPS = {"head (ears, nose)": [0, 1, 2], "trunk (neck, spine, tail base, shoulders)": [3, 4, 5, 11, 15],
          "tail (middle, end)": [6, 7], "fore limbs": [8, 9, 10, 12, 13, 14], "hind limbs": [16, 17, 18, 19, 20, 21]}


def holdout(body, fraction: float, say) -> str:
    """Hide ``fraction`` of the visible labels, fit, report the hidden keypoints' errors (Markdown)."""
    import torch

    from moremouse.body.dannce_poses import load_labels
    from moremouse.body.fit_keypoints import fit_body_to_keypoints

    y = load_labels()["keypoints"]
    vis = np.isfinite(y[..., 0])
    hide = vis & (np.random.default_rng(0).random(vis.shape) < fraction)
    y_fit = y.copy()
    y_fit[hide] = np.nan
    params, _ = fit_body_to_keypoints(body, y_fit, progress=say)
    with torch.no_grad():
        kp = body(params).keypoints.double().numpy()
    d = np.linalg.norm(kp - np.nan_to_num(y), axis=-1)
    rows = ["| hidden keypoints | n | median (mm) | p90 (mm) |", "|---|---:|---:|---:|"]
    for name, ks in list(GROUPS.items()) + [("**all hidden**", list(range(22)))]:
        m = hide & np.isin(np.arange(22), ks)[None]
        rows.append(f"| {name} | {int(m.sum())} | {np.median(d[m]):.2f} | {np.percentile(d[m], 90):.2f} |")
    kept = vis & ~hide
    rows.append(f"| (labelled, fitted) | {int(kept.sum())} | {np.median(d[kept]):.2f} | "
                f"{np.percentile(d[kept], 90):.2f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    from moremouse.body.dannce_poses import dannce_poses, format_report
    from moremouse.errors import MoReMouseError
    from moremouse.registry import build_from_cfg

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--body", default="procedural", choices=("procedural", "mammal"),
                   help="body model (mammal: configs/body/mammal.yaml defaults, mouth interior dropped)")
    p.add_argument("--refit", action="store_true", help="fit again even when the cache holds the fit")
    p.add_argument("--holdout", type=float, default=None, metavar="F",
                   help="hide this fraction of the labels and score their prediction (no cache)")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON as the last line")
    a = p.parse_args(argv)
    body = {"name": "procedural"} if a.body == "procedural" else {"name": "mammal", "drop_mouth_interior": True}
    say = lambda line: print(line, file=sys.stderr)  # noqa: E731
    try:
        model = build_from_cfg("body", body)
        if a.holdout is not None:
            if not 0 < a.holdout < 1:
                raise SystemExit("error: --holdout must be in (0, 1)")
            print(holdout(model, a.holdout, say))
            return 0
        _, _, report = dannce_poses(model, refit=a.refit, progress=say)
    except MoReMouseError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_report(report))
    if a.json:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
