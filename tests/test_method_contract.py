"""The method contract (docs/methods.md): every built-in method and the example plug-in pass
``moremouse.baselines.contract_check``; deliberately broken methods fail it with the right message.

Adding a method: append one ``MethodCase`` to ``BUILTIN_METHOD_CASES`` (a small CPU build, and,
for methods with weights, a factory that builds it where the weights are absent), e.g.::

    MethodCase("triposr", lambda: build("baseline", "triposr", size="tiny"),
               missing_weights=lambda tmp: (lambda: build("baseline", "triposr", ckpt=str(tmp / "none.ckpt")),
                                            [str(tmp / "none.ckpt")])),
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, List, Optional, Sequence, Tuple

import pytest
import torch

from moremouse.baselines.base import ReconstructionMethod
from moremouse.baselines.contract_check import (ContractViolation, check_method, check_missing_weights,
                                                default_calls, output_problems)
from moremouse.errors import ConfigError, InputNotFoundError
from test_data_fakes import centred_square_mask

pytestmark = pytest.mark.usefixtures("one_thread")
ROOT = Path(__file__).resolve().parents[1]
PLUGIN_SRC = ROOT / "plugins" / "moremouse-example-plugin" / "src"


@dataclass
class MethodCase:
    """``build()``: a small instance that runs on the CPU in seconds. ``missing_weights(tmp_path)``
    -> (factory that builds the method without its weights, strings its error must mention);
    None for methods without weights. ``calls()``: own ``ContractCall`` list (default: the
    contract check's synthetic calls)."""

    id: str
    build: Callable[[], Any]
    missing_weights: Optional[Callable[[Path], Tuple[Callable[[], Any], Sequence[str]]]] = None
    calls: Optional[Callable[[], Sequence[Any]]] = None


def _template():
    from moremouse.baselines import TemplateBaseline

    return TemplateBaseline({"name": "procedural"})


def _mean_target():
    from moremouse.baselines import MeanTargetBaseline
    from test_data_fakes import BallSource, tiny_generation

    return MeanTargetBaseline(generation=tiny_generation(resolution=16), num_frames=2, scene_source=BallSource())


def _retrieval():
    from moremouse.baselines import RetrievalBaseline
    from test_data_fakes import BallSource, tiny_generation

    return RetrievalBaseline(generation=tiny_generation(resolution=16), scene_source=BallSource())


def _tiny_net(**overrides):
    from omegaconf import OmegaConf

    import moremouse.configs
    from moremouse.models import MoReMouseNet

    torch.manual_seed(0)
    tiny = OmegaConf.load(Path(moremouse.configs.__file__).parent / "model" / "tiny.yaml")
    return MoReMouseNet.from_config(tiny, **overrides).eval()


def _moremouse(**overrides):
    from moremouse.baselines import MoReMouseMethod

    return MoReMouseMethod(net=_tiny_net(**overrides))


def _moremouse_without_checkpoint(tmp: Path):
    from moremouse.baselines import MoReMouseMethod

    path = tmp / "run" / "checkpoints" / "last.ckpt"
    return (lambda: MoReMouseMethod(ckpt_path=str(path))), [str(path)]


def _example_plugin():
    if str(PLUGIN_SRC) not in sys.path:  # the plug-in's source, as `pip install ./plugins/...` would ship it
        sys.path.insert(0, str(PLUGIN_SRC))
    from moremouse_example_plugin.ellipsoid import EllipsoidBaseline

    return EllipsoidBaseline()


def _model_net(name: str, **overrides):
    """MoReMouseMethod over a random-init ``configs/model/<name>.yaml`` network (the tiny baselines)."""
    from omegaconf import OmegaConf

    import moremouse.configs
    from moremouse.baselines import MoReMouseMethod
    from moremouse.models import MoReMouseNet

    torch.manual_seed(0)
    cfg = OmegaConf.load(Path(moremouse.configs.__file__).parent / "model" / f"{name}.yaml")
    return MoReMouseMethod(net=MoReMouseNet.from_config(cfg, **overrides).eval())


def _silhouette_fit():
    from moremouse.registry import build

    return build("baseline", "silhouette_fit", body={"name": "procedural"}, steps=[4, 2, 2], num_yaws=2, keep=[1, 1])


#: one line per method: every built-in method, the in-framework baselines and the example plug-in
BUILTIN_METHOD_CASES: List[MethodCase] = [
    MethodCase("silhouette_fit", _silhouette_fit),
    MethodCase("triposr_tiny", lambda: _model_net("triposr_tiny")),
    MethodCase("triplane_gs_tiny", lambda: _model_net("triplane_gs_tiny")),
    MethodCase("template", _template),
    MethodCase("mean_target", _mean_target),
    MethodCase("retrieval", _retrieval),  # retrieval_oracle reads a dataset's truth: tests/test_retrieval.py
    MethodCase("moremouse", _moremouse, missing_weights=_moremouse_without_checkpoint),
    MethodCase("moremouse_input_view_frame", lambda: _moremouse(frame="input_view")),
    MethodCase("example_plugin_ellipsoid", _example_plugin),
]


@pytest.mark.parametrize("case", BUILTIN_METHOD_CASES, ids=lambda c: c.id)
def test_method_meets_the_contract(case):
    report = check_method(case.build(), None if case.calls is None else case.calls())
    assert report.ok and len(report.checks) >= 8, report.summary()
    assert report.notes["input_camera=None"]  # the behaviour without an input camera is recorded


@pytest.mark.parametrize("case", [c for c in BUILTIN_METHOD_CASES if c.missing_weights], ids=lambda c: c.id)
def test_missing_weights_is_one_clear_error(case, tmp_path):
    factory, mentions = case.missing_weights(tmp_path)
    report = check_missing_weights(factory, mentions)
    assert report.ok, report.summary()


def test_moremouse_without_input_camera_raises_a_user_error():
    report = check_method(_moremouse())
    assert report.notes["input_camera=None"].startswith("raises ConfigError: this model lifts image features")


# -- deliberately broken methods ------------------------------------------------------------------
class Good(ReconstructionMethod):
    """A valid method: grey everywhere, mask = a centred square, colour from the input's mean."""

    label = "good"

    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        mask = centred_square_mask(cameras, 4)
        return {"rgb": input_rgb.mean((0, 1)).expand(*mask.shape[:3], 3).clone(), "mask": mask}


class WrongShape(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        return {"rgb": out["rgb"][:, :, :-1], "mask": out["mask"]}


class OutOfRange(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        out["rgb"][:, 0, 0] = -0.25
        out["rgb"][:, 1, 1] = 1.5
        return out


class Nondeterministic(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        return {"rgb": torch.rand_like(out["rgb"]), "mask": out["mask"]}


class Mutating(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        input_rgb.mul_(0.5)  # e.g. an in-place normalisation of the caller's tensor
        return out


class IntegerMask(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        return {"rgb": out["rgb"], "mask": out["mask"].to(torch.uint8)}


class NoMask(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        return {"rgb": super().predict(input_rgb, input_mask, cameras, input_camera)["rgb"]}


class NeedsCameraBadly(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        if input_camera is None:
            raise ValueError("no camera")
        return super().predict(input_rgb, input_mask, cameras, input_camera)


class NeedsCameraClearly(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        if input_camera is None:
            raise ConfigError("good needs the input camera (pass input_camera)")
        return super().predict(input_rgb, input_mask, cameras, input_camera)


class BadMesh(Good):
    def predict(self, input_rgb, input_mask, cameras, input_camera=None):
        out = super().predict(input_rgb, input_mask, cameras, input_camera)
        out["mesh"] = {"vertices": torch.zeros(4, 3), "faces": torch.tensor([[0, 1, 7]])}
        return out


def test_a_valid_method_passes():
    report = check_method(Good())
    assert report.ok and report.notes["input_camera=None"] == "works", report.summary()


@pytest.mark.parametrize("method, message", [
    (WrongShape(), "rgb shape (3, 32, 31, 3), expected (3, 32, 32, 3)"),
    (OutOfRange(), "rgb values in [-0.25, 1.5], expected [0, 1]"),
    (Nondeterministic(), "determinism: rgb differs by up to"),
    (Mutating(), "inputs unmodified: predict modified input_rgb"),
    (IntegerMask(), "mask dtype torch.uint8, expected a float dtype"),
    (NoMask(), "missing key 'mask'"),
    (NeedsCameraBadly(), "input_camera=None: raised ValueError (not a MoReMouseError subclass): no camera"),
    (BadMesh(), "mesh.faces index outside the 4 vertices"),
], ids=lambda x: type(x).__name__ if isinstance(x, ReconstructionMethod) else None)
def test_broken_methods_fail_with_the_right_message(method, message):
    with pytest.raises(ContractViolation) as err:
        check_method(method)
    assert message in str(err.value), str(err.value)
    assert not err.value.report.ok


def test_every_failure_is_listed():
    class Twice(Nondeterministic, Mutating):
        pass

    report = check_method(Twice(), raise_on_failure=False)
    text = "\n".join(report.failures)
    assert "determinism" in text and "modified input_rgb" in text
    assert len(report.failures) == 4  # determinism and mutation, for each of the two camera sizes


def test_input_camera_none_may_raise_a_user_error():
    report = check_method(NeedsCameraClearly())
    assert report.notes["input_camera=None"] == "raises ConfigError: good needs the input camera (pass input_camera)"


def test_default_calls_cover_two_sizes_and_several_views():
    calls = default_calls()
    assert {(c.cameras.width, c.cameras.height) for c in calls} == {(32, 32), (28, 20)}
    assert [len(c.cameras) for c in calls] == [3, 2]
    assert check_method(Good(), calls[:1], raise_on_failure=False).failures == [
        "two camera sizes, V >= 2: the calls cover sizes [(32, 32)] and V = [3]"]
    assert output_problems({"rgb": torch.zeros(2, 4, 4, 3), "mask": torch.zeros(2, 4, 4, 1)}, 2, 4, 4) == []


def _multi_line():
    raise InputNotFoundError("weights not found\nput them in /models")


@pytest.mark.parametrize("factory, message", [
    (lambda: Good(), "built Good without its weights"),
    (lambda: open("/nonexistent/weights.pth"), "raised FileNotFoundError, not a MoReMouseError subclass"),
    (_multi_line, "the error message is not one line"),
    (lambda: (_ for _ in ()).throw(ConfigError("something is off")), "says neither what to install nor where"),
])
def test_missing_weights_check_fails_unclear_errors(factory, message):
    with pytest.raises(ContractViolation, match="missing weights") as err:
        check_missing_weights(factory)
    assert message in str(err.value), str(err.value)


def test_missing_weights_message_must_name_what_the_caller_expects():
    def factory():
        raise InputNotFoundError("checkpoint not found: /a/b.ckpt")

    assert check_missing_weights(factory, ["/a/b.ckpt"]).ok
    with pytest.raises(ContractViolation, match="does not mention 'pip install foo'"):
        check_missing_weights(factory, ["pip install foo"])


def test_cuda_variant_compares_with_the_cpu_run(monkeypatch):
    """The CUDA branch's logic, with the move to CUDA replaced by a copy (no GPU here)."""
    from moremouse.baselines.contract_check import ContractCall

    monkeypatch.setattr(ContractCall, "to", lambda self, device: ContractCall(
        self.rgb.clone(), self.mask.clone(), self.cameras, self.input_camera, dict(self.kwargs)))
    report = check_method(Good(), cuda=True)
    assert report.ok and report.notes["cuda outputs on"] == "cpu" and report.checks[-1][0] == "cuda inputs"

    class DriftsOnTheDevice(Good):
        calls = 0

        def predict(self, input_rgb, input_mask, cameras, input_camera=None):
            out = super().predict(input_rgb, input_mask, cameras, input_camera)
            self.calls += 1
            return {"rgb": out["rgb"] * 0.9 if self.calls > 5 else out["rgb"], "mask": out["mask"]}

    failures = check_method(DriftsOnTheDevice(), cuda=True, raise_on_failure=False).failures
    assert len(failures) == 1 and failures[0].startswith("cuda inputs: CUDA vs CPU inputs: rgb differs by up to")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("case", BUILTIN_METHOD_CASES, ids=lambda c: c.id)
def test_method_with_cuda_inputs(case):
    report = check_method(case.build(), cuda=True)
    assert report.ok and "cuda outputs on" in report.notes, report.summary()
