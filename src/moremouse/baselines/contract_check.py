"""A reusable check of the method contract (``docs/methods.md``) for built-in and plug-in methods.

A plug-in calls it from its own tests::

    from moremouse.baselines.contract_check import check_method, check_missing_weights

    def test_my_method_meets_the_contract():
        check_method(MyMethod(small=True))          # raises ContractViolation listing every failed check

    def test_my_method_without_weights():
        check_missing_weights(lambda: MyMethod(weights="/nowhere"), mentions=["/nowhere"])

:func:`check_method` calls ``predict`` on small synthetic inputs (a white image with a coloured
ellipse, its mask, a camera 2.22 units in front of the origin) for target cameras of two sizes
(V = 3 and V = 2) and checks: the method's attributes; output keys; shapes ``(V, H, W, C)`` at the
cameras' size; float dtype; finite values; ranges [0, 1] (up to ``RANGE_TOL`` of float rounding);
optional ``mesh`` / ``gaussians`` dicts; the same inputs twice give the same outputs; the inputs
(image, mask, cameras) are left unmodified; CPU inputs give CPU outputs (and, with CUDA, CUDA
inputs work and agree with the CPU run); ``input_camera=None`` either works or raises a
:class:`~moremouse.errors.MoReMouseError` (which one is recorded in the report). Every check runs
even when an earlier one failed, so the report lists all failures at once.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import torch
from torch import Tensor

from ..cameras import Cameras
from ..errors import MoReMouseError
from .base import ReconstructionMethod

#: image outputs: key -> channels (``rgb`` and ``mask`` are required)
IMAGE_KEYS = {"rgb": 3, "mask": 1, "embedding": 3}
REQUIRED_KEYS = ("rgb", "mask")
#: optional geometry outputs: key -> {field: trailing shape} (leading dimension N shared)
GEOMETRY_KEYS = {"mesh": {"vertices": (3,), "faces": (3,)},
                 "gaussians": {"means": (3,), "quats": (4,), "scales": (3,), "opacities": (), "colors": (3,)}}
#: slack on the [0, 1] range for float rounding (e.g. 1 + 1 ulp out of a colour conversion)
RANGE_TOL = 1e-5
#: a missing-weights message must say what to install or where the weights go
WEIGHTS_HINT = re.compile(r"install|download|weights?|checkpoint|ckpt|put |place ", re.IGNORECASE)


class ContractViolation(AssertionError):
    """A method breaks the contract (a bug in the method, not a user error): every failed check."""

    def __init__(self, report: "ContractReport") -> None:
        self.report = report
        super().__init__(report.summary())


@dataclass
class ContractReport:
    """``checks``: (name, passed, detail) in the order run; ``notes``: recorded behaviour (e.g.
    ``input_camera=None``) that is not pass / fail."""

    method: str
    checks: List[Tuple[str, bool, str]] = field(default_factory=list)
    notes: Dict[str, str] = field(default_factory=dict)

    def add(self, name: str, problems: Sequence[str]) -> None:
        self.checks.append((name, not problems, "; ".join(problems)))

    @property
    def failures(self) -> List[str]:
        return [f"{name}: {detail}" for name, ok, detail in self.checks if not ok]

    @property
    def ok(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        head = f"{self.method}: {len(self.checks) - len(self.failures)}/{len(self.checks)} contract checks passed"
        return "\n".join([head, *(f"  FAILED {f}" for f in self.failures),
                          *(f"  note {k}: {v}" for k, v in self.notes.items())])

    def raise_if_failed(self) -> "ContractReport":
        if not self.ok:
            raise ContractViolation(self)
        return self


@dataclass
class ContractCall:
    """One ``predict`` call: ``rgb`` (H,W,3), ``mask`` (H,W,1), target ``cameras`` (V views),
    ``input_camera`` (1 view) and extra keywords (``scene`` / ``target_views`` for ``needs_scene``)."""

    rgb: Tensor
    mask: Tensor
    cameras: Cameras
    input_camera: Optional[Cameras]
    kwargs: Dict[str, Any] = field(default_factory=dict)

    def to(self, device: Any) -> "ContractCall":
        cam = None if self.input_camera is None else self.input_camera.to(device)
        return ContractCall(self.rgb.to(device), self.mask.to(device), self.cameras.to(device), cam, dict(self.kwargs))


def synthetic_input(height: int = 32, width: int = 32) -> Tuple[Tensor, Tensor]:
    """A white (H,W,3) image with an ellipse (half the height, a third of the width) whose colour
    runs from dark red to light blue along x, and its (H,W,1) mask."""
    y, x = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
    inside = ((x / 0.35) ** 2 + (y / 0.5) ** 2 <= 1.0).float()[..., None]
    u = ((x + 1) / 2)[..., None]
    colour = torch.cat([0.6 - 0.4 * u, 0.2 + 0.3 * u, 0.2 + 0.6 * u], -1)
    return inside * colour + (1 - inside), inside


def default_calls(sizes: Sequence[Tuple[int, int]] = ((32, 32), (28, 20)), input_size: Tuple[int, int] = (32, 32),
                  radius: float = 2.22, fov_deg: float = 29.86) -> List[ContractCall]:
    """Calls for target cameras of every ``(width, height)`` in ``sizes``: the orthogonal evaluation
    rig (input = its front camera at ``input_size`` (H, W)); the first size gets V = 3 targets,
    the others V = 2."""
    from ..cameras import orthogonal_eval_rig

    rig = orthogonal_eval_rig(radius=radius, fov_deg=fov_deg, resolution=64)
    h, w = input_size
    rgb, mask = synthetic_input(h, w)
    calls = []
    for i, (tw, th) in enumerate(sizes):
        views = [1, 2, 3] if i == 0 else [3, 1]
        calls.append(ContractCall(rgb, mask, rig[views].resized(int(tw), int(th)), rig[[0]].resized(w, h)))
    return calls


# -- output checks --------------------------------------------------------------------------------
def _image_problems(key: str, x: Any, num_views: int, height: int, width: int, channels: int) -> List[str]:
    if not isinstance(x, Tensor):
        return [f"{key} is {type(x).__name__}, not a Tensor"]
    want = (num_views, height, width, channels)
    problems = [] if tuple(x.shape) == want else [f"{key} shape {tuple(x.shape)}, expected {want} (V,H,W,C)"]
    if not x.is_floating_point():
        return problems + [f"{key} dtype {x.dtype}, expected a float dtype"]
    if not bool(torch.isfinite(x).all()):
        return problems + [f"{key} has {int((~torch.isfinite(x)).sum())} non-finite values"]
    if x.numel() and (float(x.min()) < -RANGE_TOL or float(x.max()) > 1.0 + RANGE_TOL):
        problems.append(f"{key} values in [{float(x.min()):.4g}, {float(x.max()):.4g}], expected [0, 1]")
    return problems


def _geometry_problems(key: str, x: Any) -> List[str]:
    spec = GEOMETRY_KEYS[key]
    if not isinstance(x, Mapping) or any(k not in x for k in spec):
        return [f"{key} must be a dict with {', '.join(spec)}"]
    problems = []
    n = {k: int(x[k].shape[0]) if isinstance(x[k], Tensor) and x[k].dim() else -1 for k in spec}
    for k, tail in spec.items():
        v = x[k]
        if not isinstance(v, Tensor):
            problems.append(f"{key}.{k} is {type(v).__name__}, not a Tensor")
            continue
        if tuple(v.shape[1:]) != tail and not (tail == () and tuple(v.shape[1:]) == (1,)):
            problems.append(f"{key}.{k} shape {tuple(v.shape)}, expected (N, {', '.join(map(str, tail))})")
        if k == "faces":
            if v.is_floating_point():
                problems.append(f"{key}.faces dtype {v.dtype}, expected an integer dtype")
            elif v.numel() and (int(v.min()) < 0 or int(v.max()) >= n["vertices"]):
                problems.append(f"{key}.faces index outside the {n['vertices']} vertices")
        elif not v.is_floating_point() or not bool(torch.isfinite(v).all()):
            problems.append(f"{key}.{k} must be finite floats")
    if key == "gaussians" and len({n[k] for k in spec}) > 1:
        problems.append(f"gaussians fields have different N: {n}")
    return problems


def output_problems(out: Any, num_views: int, height: int, width: int, device: str = "cpu") -> List[str]:
    """What is wrong with one ``predict`` result for V = ``num_views`` cameras of H x W (empty: nothing)."""
    if not isinstance(out, Mapping):
        return [f"predict returned {type(out).__name__}, expected a dict"]
    problems = [f"missing key {k!r}" for k in REQUIRED_KEYS if k not in out]
    for key, channels in IMAGE_KEYS.items():
        if key in out:
            problems += _image_problems(key, out[key], num_views, height, width, channels)
            if isinstance(out[key], Tensor) and out[key].device.type != device:
                problems.append(f"{key} on {out[key].device}, expected {device}")
    for key in GEOMETRY_KEYS:
        if key in out:
            problems += _geometry_problems(key, out[key])
    return problems


# -- the check ------------------------------------------------------------------------------------
def _snapshot(call: ContractCall) -> List[Tensor]:
    cams = [call.cameras] + ([call.input_camera] if call.input_camera is not None else [])
    return [t.detach().clone() for t in (call.rgb, call.mask, *(x for c in cams for x in (c.K, c.R, c.t, c.dist)))]


def _predict(method: Any, call: ContractCall) -> Tuple[Any, Optional[str]]:
    try:
        return method.predict(call.rgb, call.mask, call.cameras, input_camera=call.input_camera, **call.kwargs), None
    except Exception as exc:  # noqa: BLE001 - any exception is a contract failure to report
        return None, f"predict raised {type(exc).__name__}: {' '.join(str(exc).split())[:300]}"


def _differences(a: Mapping[str, Any], b: Mapping[str, Any], atol: float) -> List[str]:
    """Keys whose image outputs differ by more than ``atol`` (max abs) between two results."""
    diffs = []
    for key in IMAGE_KEYS:
        x, y = a.get(key), b.get(key)
        if isinstance(x, Tensor) and isinstance(y, Tensor):
            if x.shape != y.shape:
                diffs.append(f"{key} shape {tuple(x.shape)} then {tuple(y.shape)}")
            elif x.numel() and float((x.detach().cpu().double() - y.detach().cpu().double()).abs().max()) > atol:
                err = float((x.detach().cpu().double() - y.detach().cpu().double()).abs().max())
                diffs.append(f"{key} differs by up to {err:.3g} (> {atol:g})")
        elif (x is None) != (y is None):
            diffs.append(f"{key} present in one result only")
    return diffs


def _check_attributes(method: Any, report: ContractReport) -> None:
    problems = [] if isinstance(method, ReconstructionMethod) else [
        f"{type(method).__name__} is not a moremouse.baselines.ReconstructionMethod subclass"]
    label = getattr(method, "label", None)
    if not isinstance(label, str) or not label.strip():
        problems.append(f"label must be a non-empty str, got {label!r}")
    for attr in ("uses_image", "supports_controls", "needs_scene"):
        if not isinstance(getattr(method, attr, False), bool):
            problems.append(f"{attr} must be a bool, got {getattr(method, attr)!r}")
    report.add("attributes", problems)


def _check_calls(method: Any, calls: Sequence[ContractCall], report: ContractReport, atol: float) -> List[Any]:
    """Shapes / ranges / device per call, determinism and input immutability; the first results."""
    results = []
    for i, call in enumerate(calls):
        before = _snapshot(call)
        first, err = _predict(method, call)
        second, err2 = _predict(method, call) if err is None else (None, None)
        name = f"call {i} (V={len(call.cameras)}, {call.cameras.width}x{call.cameras.height})"
        report.add(f"{name} outputs", [err] if err else output_problems(first, len(call.cameras), call.cameras.height,
                                                                         call.cameras.width))
        if err is None:
            report.add(f"{name} determinism", [err2] if err2 else (
                _differences(first, second, atol) if isinstance(second, Mapping) else ["second call returned no dict"]))
        what = ["input_rgb", "input_mask"] + ["cameras"] * (len(before) - 2)
        changed = [k for k, a, b in zip(what, before, _snapshot(call)) if a.shape != b.shape or not torch.equal(a, b)]
        report.add(f"{name} inputs unmodified", [f"predict modified {k}" for k in dict.fromkeys(changed)])
        results.append(first)
    return results


def _check_no_input_camera(method: Any, call: ContractCall, report: ContractReport) -> None:
    none_call = ContractCall(call.rgb, call.mask, call.cameras, None, dict(call.kwargs))
    try:
        out = method.predict(none_call.rgb, none_call.mask, none_call.cameras, input_camera=None, **none_call.kwargs)
    except MoReMouseError as exc:
        text = str(exc).strip()
        report.notes["input_camera=None"] = f"raises {type(exc).__name__}: {text.splitlines()[0] if text else ''}"
        report.add("input_camera=None", [] if text and "\n" not in text else ["its error message is not one line"])
        return
    except Exception as exc:  # noqa: BLE001
        report.add("input_camera=None", [f"raised {type(exc).__name__} (not a MoReMouseError subclass): "
                                         f"{' '.join(str(exc).split())[:200]}"])
        return
    report.notes["input_camera=None"] = "works"
    report.add("input_camera=None", output_problems(out, len(call.cameras), call.cameras.height, call.cameras.width))


def _check_cuda(method: Any, call: ContractCall, cpu_result: Any, report: ContractReport, atol: float) -> None:
    """CUDA inputs: valid outputs on the CPU or on CUDA that agree with the CPU-input run."""
    cuda = call.to("cuda")
    out, err = _predict(method, cuda)
    if err:
        report.add("cuda inputs", [err])
        return
    dev = next((v.device.type for v in out.values() if isinstance(v, Tensor)), "cpu") if isinstance(out, Mapping) else "cpu"
    problems = output_problems(out, len(call.cameras), call.cameras.height, call.cameras.width, device=dev)
    problems += [] if dev in ("cpu", "cuda") else [f"outputs on {dev}"]
    if isinstance(cpu_result, Mapping) and isinstance(out, Mapping):
        problems += [f"CUDA vs CPU inputs: {d}" for d in _differences(cpu_result, out, atol)]
    report.notes["cuda outputs on"] = dev
    report.add("cuda inputs", problems)


def check_method(method: Any, calls: Optional[Sequence[ContractCall]] = None, *, atol: float = 1e-6,
                 cuda: Optional[bool] = None, device_atol: float = 1e-3, check_no_input_camera: bool = True,
                 raise_on_failure: bool = True, name: Optional[str] = None) -> ContractReport:
    """Check ``method`` against the contract; returns the :class:`ContractReport`, or raises
    :class:`ContractViolation` listing every failed check (``raise_on_failure``).

    Args:
        calls: the ``predict`` calls to make (default :func:`default_calls`: target cameras of
            32x32 (V = 3) and 28x20 (V = 2)); give your own for methods that need particular
            cameras or ``scene`` keywords. At least two sizes are expected.
        atol: largest difference allowed between two identical calls (determinism).
        cuda: also run the first call with every input on CUDA (default: when CUDA is available).
        device_atol: largest difference allowed between the CUDA- and the CPU-input results.
        check_no_input_camera: call once with ``input_camera=None`` (must work or raise a
            MoReMouseError; the report's notes say which).
    """
    calls = list(calls) if calls is not None else default_calls()
    report = ContractReport(name or f"{type(method).__name__} ({getattr(method, 'label', '?')})")
    _check_attributes(method, report)
    sizes = {(c.cameras.width, c.cameras.height) for c in calls}
    report.add("two camera sizes, V >= 2", [] if len(sizes) >= 2 and min(len(c.cameras) for c in calls) >= 2 else
               [f"the calls cover sizes {sorted(sizes)} and V = {[len(c.cameras) for c in calls]}"])
    results = _check_calls(method, calls, report, atol)
    if check_no_input_camera:
        _check_no_input_camera(method, calls[0], report)
    if cuda is None:
        cuda = torch.cuda.is_available()
    if cuda:
        _check_cuda(method, calls[0], results[0], report, device_atol)
    return report.raise_if_failed() if raise_on_failure else report


def check_missing_weights(factory: Callable[[], Any], mentions: Sequence[str] = (), *,
                          raise_on_failure: bool = True, name: str = "missing weights") -> ContractReport:
    """``factory()`` builds the method where its weights (or upstream package) are absent: it must
    raise one :class:`~moremouse.errors.MoReMouseError` whose message is one non-empty line that
    says what to install or where the weights go (``install`` / ``download`` / ``weights`` /
    ``checkpoint`` ...) and contains every string of ``mentions`` (e.g. the path it looked at)."""
    report = ContractReport(name)
    try:
        made = factory()
    except MoReMouseError as exc:
        text = str(exc).strip()
        problems = [] if text else ["the error message is empty"]
        problems += ["the error message is not one line"] if "\n" in text else []
        problems += [] if WEIGHTS_HINT.search(text) else ["the message says neither what to install nor where the "
                                                          "weights go"]
        problems += [f"the message does not mention {m!r}" for m in mentions if str(m).lower() not in text.lower()]
        report.notes["error"] = f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}"
        report.add("missing weights error", problems)
    except Exception as exc:  # noqa: BLE001
        report.add("missing weights error", [f"raised {type(exc).__name__}, not a MoReMouseError subclass: "
                                             f"{' '.join(str(exc).split())[:200]}"])
    else:
        report.add("missing weights error", [f"built {type(made).__name__} without its weights (expected a "
                                             "MoReMouseError)"])
    return report.raise_if_failed() if raise_on_failure else report


__all__ = ["ContractCall", "ContractReport", "ContractViolation", "check_method", "check_missing_weights",
           "default_calls", "output_problems", "synthetic_input"]
