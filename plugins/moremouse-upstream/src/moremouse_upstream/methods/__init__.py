"""One adapter per upstream method (registry kind ``baseline``)."""

from .fauna import Fauna3DMethod
from .instantmesh import InstantMeshMethod
from .lgm import LGMMethod
from .tgs import TriplaneGSOfficial
from .trellis import TrellisMethod
from .triposr import TripoSROfficial

#: registry key -> adapter class, in the paper's order (Table 1, then the supplementary's)
METHODS = {c.key: c for c in (TripoSROfficial, TriplaneGSOfficial, LGMMethod, InstantMeshMethod, Fauna3DMethod,
                              TrellisMethod)}

__all__ = ["METHODS", "TripoSROfficial", "TriplaneGSOfficial", "LGMMethod", "InstantMeshMethod", "Fauna3DMethod",
           "TrellisMethod"]
