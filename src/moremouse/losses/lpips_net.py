"""Old import path of :mod:`moremouse.perceptual.lpips_net`, which the losses and the metrics
share (metrics must not import the training losses). This name is the same module object."""

import sys

from ..perceptual import lpips_net as _lpips_net

sys.modules[__name__] = _lpips_net
