"""moremouse-reconstruct inputs and segmenters: image modes, folders, videos, mask files, the built-in
segmenters on a synthetic dark blob on a light floor (IoU against the true blob), the weighted
segmenters' one-line errors."""

import sys
import types

import numpy as np
import pytest
from PIL import Image

from moremouse.errors import ConfigError, InputError
from moremouse.reconstruct.inputs import InputSet, MaskFolder, read_mask, read_photo
from moremouse.reconstruct.masks import MaskSource, build_segmenter
from moremouse.reconstruct.config import SegmenterConfig
from moremouse.registry import REGISTRY

pytestmark = pytest.mark.usefixtures("one_thread")


def blob_scene(h=96, w=128, cx=64.0, cy=50.0, rx=24.0, ry=14.0, seed=0, floor=215):
    """(H,W,3) uint8 light floor with noise and a darker ring, a dark elliptic blob; (H,W) bool blob."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    img = np.clip(floor + rng.normal(0, 6, (h, w, 3)), 0, 255)
    img[(np.abs(yy - 0.8 * h) < 2)] = 170  # a floor marking
    blob = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 < 1
    img[blob] = np.clip(np.array([45, 38, 34]) + rng.normal(0, 8, (int(blob.sum()), 3)), 0, 255)
    return img.astype(np.uint8), blob


def iou(a, b):
    return float((a & b).sum() / (a | b).sum())


def moving_blob_frames(n=10):
    """A fixed camera, a blob crossing the floor: each pixel is covered in at most ~3 of the frames."""
    return [blob_scene(w=256, cx=26 + 204 * i / max(n - 1, 1), cy=40 + 2 * i, seed=i) for i in range(n)]


# -- segmenters ------------------------------------------------------------------------------------------
def test_segmenter_keys_are_registered():
    assert {"grabcut", "median_background", "mog2", "sam", "rembg"} <= set(REGISTRY.keys("segmenter"))


@pytest.mark.parametrize("options", [{}, {"box": [30, 25, 100, 75]}])
def test_grabcut_finds_the_dark_blob(options):
    img, blob = blob_scene()
    m = build_segmenter("grabcut", options)(img)
    assert m.shape == blob.shape and m.dtype == np.float32
    assert iou(m > 0.5, blob) > 0.8


def test_grabcut_downscales_large_images():
    img, blob = blob_scene(h=300, w=400, cx=200, cy=150, rx=70, ry=40)
    m = build_segmenter("grabcut", {"max_side": 128})(img)
    assert m.shape == blob.shape and iou(m > 0.5, blob) > 0.8


def test_grabcut_without_an_animal_fails_clearly():
    with pytest.raises(InputError, match="no dark animal"):
        build_segmenter("grabcut", {})(np.full((40, 50, 3), 200, np.uint8))
    with pytest.raises(ConfigError, match="prior"):
        build_segmenter("grabcut", {"prior": "green"})


@pytest.mark.parametrize("key", ["median_background", "mog2"])
def test_background_models_find_the_moving_blob(key):
    frames = moving_blob_frames()
    seg = build_segmenter(key, {})
    assert seg.needs_sequence
    seg.fit(f for f, _ in frames)
    for img, blob in frames:
        assert iou(seg(img) > 0.5, blob) > 0.8


def test_background_model_needs_a_sequence_of_one_camera():
    img, _ = blob_scene()
    with pytest.raises(ConfigError, match="at least 3 frames"):
        build_segmenter("median_background", {}).fit([img])
    with pytest.raises(InputError, match="fixed camera"):
        build_segmenter("median_background", {}).fit([img, img, img[:50]])


def test_unknown_segmenter_options_are_one_line():
    with pytest.raises(ConfigError, match="segmenter.options"):
        build_segmenter("grabcut", {"nonsense": 1})


def _one_line(exc):
    return "\n" not in str(exc) and len(str(exc)) < 400


def test_weighted_segmenters_without_the_library(monkeypatch):
    for key, module in (("sam", "segment_anything"), ("rembg", "rembg")):
        monkeypatch.setitem(sys.modules, module, None)  # import fails as if not installed
        with pytest.raises(ConfigError) as e:
            build_segmenter(key, {})
        assert "pip install" in str(e.value) and _one_line(e.value)


def test_weighted_segmenters_without_weights(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "segment_anything", types.SimpleNamespace(sam_model_registry={"vit_b": None}))
    monkeypatch.setitem(sys.modules, "rembg", types.SimpleNamespace(new_session=None, remove=None))
    monkeypatch.delenv("MOREMOUSE_SAM_CHECKPOINT", raising=False)
    monkeypatch.setenv("U2NET_HOME", str(tmp_path / "u2net"))
    with pytest.raises(ConfigError) as e:
        build_segmenter("sam", {})
    assert "MOREMOUSE_SAM_CHECKPOINT" in str(e.value) and _one_line(e.value)
    with pytest.raises(ConfigError) as e:
        build_segmenter("rembg", {})
    assert str(tmp_path / "u2net" / "u2net.onnx") in str(e.value) and _one_line(e.value)


def test_rembg_calls_the_library_when_weights_are_there(monkeypatch, tmp_path):
    (tmp_path / "u2net.onnx").write_bytes(b"stub")
    img, blob = blob_scene()
    calls = {}

    def remove(image, session, only_mask):
        calls["args"] = (image.shape, session, only_mask)
        return (blob * 255).astype(np.uint8)

    fake = types.SimpleNamespace(new_session=lambda m: f"session:{m}", remove=remove)
    monkeypatch.setitem(sys.modules, "rembg", fake)
    monkeypatch.setenv("U2NET_HOME", str(tmp_path))
    m = build_segmenter("rembg", {})(img)
    assert calls["args"] == (img.shape, "session:u2net", True) and iou(m > 0.5, blob) == 1.0


# -- images, masks, folders, videos ---------------------------------------------------------------------
def test_image_modes(tmp_path):
    img, blob = blob_scene()
    rgba = np.dstack([img, (blob * 255).astype(np.uint8)])
    Image.fromarray(rgba).save(tmp_path / "a.png")
    rgb, alpha, notes = read_photo(tmp_path / "a.png")
    assert rgb.shape == img.shape and np.array_equal(alpha > 0.5, blob) and notes["mode"] == "RGBA"
    Image.fromarray(img[..., 0]).save(tmp_path / "g.png")
    rgb, alpha, notes = read_photo(tmp_path / "g.png")
    assert rgb.shape == img.shape and alpha is None and notes["converted"] == "grayscale to RGB"
    assert np.array_equal(rgb[..., 1], img[..., 0])
    Image.fromarray((img[..., 0].astype(np.uint16) * 257)).save(tmp_path / "g16.png")
    rgb16, _, _ = read_photo(tmp_path / "g16.png")
    assert np.abs(rgb16[..., 0].astype(int) - img[..., 0]).max() <= 1
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="cannot read image"):
        read_photo(tmp_path / "bad.png")


def test_mask_files(tmp_path):
    _, blob = blob_scene()
    Image.fromarray(blob.astype(np.uint8)).save(tmp_path / "labels.png")  # 0/1 label image
    Image.fromarray((blob * 255).astype(np.uint8)).save(tmp_path / "gray.png")
    for name in ("labels.png", "gray.png"):
        assert np.array_equal(read_mask(tmp_path / name) > 0.5, blob)


def test_folder_inputs_and_mask_folder(tmp_path):
    img, blob = blob_scene()
    for name in ("b.png", "a.jpg", "a.png", "notes.txt", ".hidden.png"):
        (tmp_path / name).write_bytes(b"x")
    inputs = InputSet(str(tmp_path))
    assert inputs.kind == "folder" and [f.name for f in inputs] == ["a_jpg", "a_png", "b"]
    assert [f.name for f in InputSet(str(tmp_path), pattern="b*")] == ["b"]
    assert len(list(InputSet(str(tmp_path), stride=2))) == 2 and inputs.total == 3
    masks = tmp_path / "m"
    masks.mkdir()
    Image.fromarray((blob * 255).astype(np.uint8)).save(masks / "b.png")
    frames = {f.name: f for f in inputs}
    assert MaskFolder(masks).find(frames["b"]) == masks / "b.png"
    with pytest.raises(InputError, match="no mask named a"):
        MaskFolder(masks).find(frames["a_png"])
    with pytest.raises(InputError, match="no images"):
        InputSet(str(masks), pattern="*.jpg")


def test_video_frames_and_default_segmenter(tmp_path):
    import imageio.v3 as iio

    frames = moving_blob_frames(8)
    path = tmp_path / "v.mp4"
    iio.imwrite(path, np.stack([f for f, _ in frames]), fps=10, macro_block_size=1, quality=9)
    inputs = InputSet(str(path), stride=3)
    got = list(inputs)
    assert inputs.kind == "video" and [f.name for f in got] == ["frame_000000", "frame_000003", "frame_000006"]
    assert got[1].load()[0].shape == frames[0][0].shape and len(list(InputSet(str(path), max_frames=2))) == 2
    src = MaskSource(None, InputSet(str(path)), SegmenterConfig())
    assert src.describe()["segmenter"] == "median_background"
    fr = got[1]
    mask, where = src.mask_for(fr, fr.pixels, None)
    assert where == "segmenter median_background" and iou(mask > 0.5, frames[3][1]) > 0.8


def test_mask_spec_resolution(tmp_path):
    img, blob = blob_scene()
    Image.fromarray(img).save(tmp_path / "a.png")
    inputs = InputSet(str(tmp_path / "a.png"))
    with pytest.raises(ConfigError, match="not a file, a folder, nor a segmenter key"):
        MaskSource("no_such_thing", inputs, SegmenterConfig())
    assert MaskSource("mog2", inputs, SegmenterConfig()).describe()["segmenter"] == "mog2"
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(tmp_path / "small.png")
    src = MaskSource(str(tmp_path / "small.png"), inputs, SegmenterConfig())
    with pytest.raises(InputError, match="mask size mismatch"):
        src.mask_for(next(iter(inputs)), img, None)
    Image.fromarray(np.zeros(blob.shape, np.uint8)).save(tmp_path / "empty.png")
    with pytest.raises(InputError, match="empty mask"):
        MaskSource(str(tmp_path / "empty.png"), inputs, SegmenterConfig()).mask_for(next(iter(inputs)), img, None)


# -- determinism (issue #22 item 4) ----------------------------------------------------------------------
def mottled_scene(seed=1, h=120, w=160):
    """A floor of four colours and a mottled dark animal with a soft edge: GrabCut's k-means
    initialisation matters here (with OpenCV's generator in other states the mask differed by 38 px)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    floor = rng.choice(np.array([[215, 210, 200], [190, 185, 180], [230, 228, 220], [170, 160, 150]]), size=(h, w))
    floor = floor + rng.normal(0, 18, (h, w, 3))
    fur = rng.choice(np.array([[50, 45, 40], [90, 80, 70], [30, 28, 26], [120, 100, 90]]), size=(h, w))
    fur = fur + rng.normal(0, 20, (h, w, 3))
    a = np.clip((1.3 - ((xx - 80) / 34) ** 2 - ((yy - 62) / 20) ** 2) / 0.6, 0, 1)[..., None]
    return (floor * (1 - a) + fur * a).clip(0, 255).astype(np.uint8)


def test_grabcut_mask_does_not_depend_on_what_ran_before():
    import cv2

    img, seg = mottled_scene(), build_segmenter("grabcut", {})
    masks = []
    for state in (1, 7920, 15839, 23758):  # OpenCV's global generator as other code may leave it
        cv2.setRNGSeed(state)
        masks.append(seg(img))
    masks.append(seg(img))  # right after itself
    seg(mottled_scene(seed=4))  # ... and after another image
    masks.append(seg(img))
    assert all(np.array_equal(masks[0], m) for m in masks[1:]), [int((masks[0] != m).sum()) for m in masks]
    other = build_segmenter("grabcut", {"seed": 3})(img)  # the seed is an option (recorded in run.json)
    assert other.shape == img.shape[:2]
    with pytest.raises(ConfigError, match="grabcut seed"):
        build_segmenter("grabcut", {"seed": -1})
