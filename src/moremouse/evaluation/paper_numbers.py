"""The paper's own numbers (MoReMouse, AAAI 2026), cited for the tables beside ours — never computed.

``PAPER_TABLES[name] = {"caption", "source", "rows": {method: {psnr, ssim, lpips[, iou]}}}``:
Table 1 (synthetic and real 4-view, main text), Table 2 (TripoSR fine-tuned), Table 3 (w/o
embedding), Table A1 (original 6-view ``markerless_mouse_1`` frames, with visual-hull IoU) and
Table A2 (real 4-view data, with IoU). Our ``synthetic`` set corresponds to Table 1's synthetic
rows (our data: a procedural / MAMMAL mesh, not the paper's AGAM renders); our ``real`` set
(markerless_mouse_1 frame 0 in its 6 original views) to Table A1.
"""

from __future__ import annotations

from typing import Dict, Mapping

_T1_SYN = {"MoReMouse (Ours)": (22.027, 0.9660, 0.05279), "TripoSR": (13.673, 0.8032, 0.18255),
           "Triplane-GS": (18.049, 0.9268, 0.10151), "LGM": (14.460, 0.8805, 0.13274),
           "InstantMesh": (15.821, 0.8987, 0.11312)}
_T1_REAL = {"MoReMouse (Ours)": (18.422, 0.9478, 0.08674), "TripoSR": (11.518, 0.8114, 0.19672),
            "Triplane-GS": (16.789, 0.9298, 0.11002), "LGM": (15.215, 0.9197, 0.12838),
            "InstantMesh": (15.631, 0.9175, 0.11339)}
_TA1 = {"MoReMouse (Ours)": (17.987, 0.9352, 0.1001, 0.6071), "Ours w/o embed": (17.929, 0.9346, 0.1010, 0.6001),
        "TripoSR": (15.837, 0.9202, 0.1453, 0.4474), "TripoSR-Tuned": (17.788, 0.9333, 0.1060, 0.5993),
        "Triplane-GS": (15.703, 0.9182, 0.1398, 0.4682), "Triplane-GS-Tuned": (17.549, 0.9293, 0.1117, 0.5966),
        "LGM": (14.079, 0.9051, 0.1519, 0.3230), "InstantMesh": (14.876, 0.9127, 0.1313, 0.4080),
        "Fauna": (14.261, 0.9086, 0.1488, 0.4030), "Fauna-Tuned": (14.054, 0.9089, 0.1481, 0.2956),
        "TRELLIS": (13.199, 0.9146, 0.1304, 0.1242)}
_TA2 = {"MoReMouse (Ours)": (18.422, 0.9478, 0.08674, 0.6353), "Ours w/o embedding": (18.250, 0.9469, 0.08767, 0.6291),
        "TripoSR": (11.518, 0.8114, 0.19672, 0.4741), "TripoSR-Tuned": (18.162, 0.9461, 0.09354, 0.6215),
        "Triplane-GS": (16.789, 0.9298, 0.11002, 0.5743), "Triplane-GS-Tuned": (18.628, 0.9469, 0.09239, 0.6099),
        "LGM": (15.215, 0.9197, 0.12838, 0.4138), "InstantMesh": (15.631, 0.9175, 0.11339, 0.5466),
        "3D Fauna": (13.284, 0.8837, 0.12890, 0.4467), "3D Fauna-Tuned": (13.726, 0.8977, 0.12038, 0.4254),
        "TRELLIS": (15.087, 0.9279, 0.10968, 0.3095)}
_T2 = {"synthetic": {"MoReMouse (Ours)": (22.027, 0.9660, 0.05279), "TripoSR-Tuned": (21.996, 0.9676, 0.06333)},
       "real": {"MoReMouse (Ours)": (18.422, 0.9478, 0.08674), "TripoSR-Tuned": (18.162, 0.9461, 0.09354)}}
_T3 = {"synthetic": {"full model": (22.027, 0.9660, 0.05279), "w/o embedding": (21.805, 0.9655, 0.05467)},
       "real": {"full model": (18.422, 0.9478, 0.08674), "w/o embedding": (18.250, 0.9469, 0.08767)}}

_KEYS = ("psnr", "ssim", "lpips", "iou")


def _rows(table: Mapping[str, tuple]) -> Dict[str, Dict[str, float]]:
    return {m: dict(zip(_KEYS, v)) for m, v in table.items()}


PAPER_TABLES = {
    "table1_synthetic": {"caption": "Table 1, synthetic (AGAM-rendered held-out frames)", "source": "main text, Table 1",
                         "rows": _rows(_T1_SYN)},
    "table1_real": {"caption": "Table 1, real (4-view PointGrey capture)", "source": "main text, Table 1",
                    "rows": _rows(_T1_REAL)},
    "table2_synthetic": {"caption": "Table 2, synthetic", "source": "main text, Table 2", "rows": _rows(_T2["synthetic"])},
    "table2_real": {"caption": "Table 2, real", "source": "main text, Table 2", "rows": _rows(_T2["real"])},
    "table3_synthetic": {"caption": "Table 3, synthetic", "source": "main text, Table 3", "rows": _rows(_T3["synthetic"])},
    "table3_real": {"caption": "Table 3, real", "source": "main text, Table 3", "rows": _rows(_T3["real"])},
    "tableA1": {"caption": "Table A1, original 6-view markerless_mouse_1 frames (IoU vs visual hulls)",
                "source": "appendix, Table A1", "rows": _rows(_TA1)},
    "tableA2": {"caption": "Table A2, real 4-view dataset (IoU vs visual hulls)", "source": "appendix, Table A2",
                "rows": _rows(_TA2)},
}

#: which paper table each of our evaluation sets is compared with
COMPARABLE = {"synthetic": "table1_synthetic", "real": "tableA1"}

__all__ = ["PAPER_TABLES", "COMPARABLE"]
