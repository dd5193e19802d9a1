"""The real markerless_mouse_1 frame-0 capture: importer + loader on the shared assets."""

import numpy as np
import pytest
import torch

from moremouse.capture import CaptureSequence

FRAME0 = "real/markerless_mouse_1/frame0_mammal"
#: the tests of the imported capture need the frame-0 fit
needs_fit = pytest.mark.assets(f"{FRAME0}/mammal_fits_world_mm/mouse_frame0.obj")


@pytest.fixture(scope="module")
def real_capture(tmp_path_factory):
    from moremouse.capture.real import import_frame0_real

    out = tmp_path_factory.mktemp("real") / "mouse1_frame0"
    return import_frame0_real(out)


@needs_fit
def test_layout_and_sizes(real_capture):
    seq = CaptureSequence(real_capture)
    assert len(seq) == 1 and seq.frame_ids == [0]
    assert seq.cameras.names == [f"Camera{k}" for k in range(1, 7)]
    assert (seq.cameras.width, seq.cameras.height) == (640, 569)
    assert not seq.cameras.has_distortion  # the tiles are undistorted
    fr = seq.frame(0)
    assert fr["images"].shape == (6, 569, 640, 3) and fr["masks"].shape == (6, 569, 640, 1)
    assert fr["params"] is None and fr["vertices"].shape == (14522, 3)
    mesh = seq.mesh()
    assert mesh["faces"].shape == (28800, 3) and mesh["uvs"].shape == (15399, 2)
    assert "fit-derived" in seq.meta["mask_source"]


@needs_fit
def test_fit_mask_lies_on_the_dark_mouse(real_capture):
    fr = CaptureSequence(real_capture).frame(0)
    mask = fr["masks"][..., 0] > 0.5
    lum = fr["images"].mean(-1)
    for c in range(6):
        m = mask[c]
        area = m.float().mean().item()
        assert 0.01 < area < 0.2, f"view {c}: mask covers {area:.3f} of the image"
        dark_in = (lum[c][m] < 0.35).float().mean().item()
        # the same mask shifted by 120 px lands mostly off the (black) mouse
        shifted = torch.roll(m, shifts=120, dims=1)
        dark_shift = (lum[c][shifted & ~m] < 0.35).float().mean().item()
        assert dark_in > 0.7, f"view {c}: only {dark_in:.2f} of the fit's mask is dark mouse pixels"
        assert dark_in > dark_shift + 0.05, f"view {c}: mask no darker than beside it ({dark_in:.2f} vs {dark_shift:.2f})"


@needs_fit
def test_camera_subset_and_resume(real_capture):
    seq = CaptureSequence(real_capture, cameras=["Camera4", 1])
    fr = seq.frame(0)
    full = CaptureSequence(real_capture).frame(0)
    assert torch.equal(fr["images"][0], full["images"][3]) and torch.equal(fr["images"][1], full["images"][1])
    from moremouse.capture.real import import_frame0_real

    stamp = (real_capture / "done" / "000000").stat().st_mtime_ns
    import_frame0_real(real_capture)  # complete: left as it is
    assert (real_capture / "done" / "000000").stat().st_mtime_ns == stamp


def test_refuses_to_write_beside_assets(assets_root):
    from moremouse.capture.real import import_frame0_real

    with pytest.raises(ValueError, match="inside the asset folder"):
        import_frame0_real(assets_root / "real" / "capture_here")
