"""moremouse-app end to end in a real headless browser (issue #23): Debian's Chromium driven by
Playwright. The app runs as its console script on a free loopback port; the test uploads a synthetic
render (always) and a real frame-0 view (with the assets), waits for the mesh, measures that the 3D
canvas is not blank (pixel statistics of a screenshot, RGB and embedding colouring), downloads the
GLB and reads it with trimesh, and checks that a corrupt upload gives one error line while the app
stays up. Screenshots go to the test's temporary folder.

Needs ``playwright`` (PyPI; its own browser download is not used) and a Chromium binary
(``apt-get install chromium``, or ``$MOREMOUSE_CHROMIUM``); skips with the reason otherwise.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.slow

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
pytest.importorskip("gradio", reason="gradio is not installed (pip install 'moremouse[app]')")

from moremouse.app.screenshot import CHROMIUM_ARGS, chromium_binary, held_out_render, save_rgb, start_app  # noqa: E402


CHROMIUM = chromium_binary()
if CHROMIUM is None:
    pytest.skip("no Chromium binary (apt-get install chromium, or set MOREMOUSE_CHROMIUM)", allow_module_level=True)

#: small reconstruct settings: the whole module stays well under three minutes on two cores
SETTINGS = ["mesh.resolution=64", "views.resolution=128", "turntable=false"]
#: the closing status line of a run (after the progress timer is gone)
RUN_END = r"^(Error: )?(Done|Stopped): "


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    """The app's console entry in a subprocess on a free port: (url, process, work folder)."""
    tmp = tmp_path_factory.mktemp("app")
    work = tmp / "work"
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", GRADIO_TEMP_DIR=str(tmp / "gradio"))
    try:
        proc, url, _ = start_app(work, SETTINGS, env=env)
    except RuntimeError as exc:
        pytest.fail(str(exc))
    yield url, proc, work
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def synthetic_photo(shared_cache, tmp_path_factory):
    """A held-out synthetic render (never seen in training) as a PNG."""
    return save_rgb(held_out_render(Path(shared_cache)), tmp_path_factory.mktemp("synthetic") / "synthetic_mouse.png")


@pytest.fixture
def page(app, browser):
    """A fresh tab (a new session of the app), closed after the test whatever happened."""
    pg = browser.new_page(viewport={"width": 1280, "height": 900})
    pg.goto(app[0])
    pg.wait_for_selector("#input-files")
    yield pg
    pg.close()


def status(page) -> str:
    return page.locator("#status").inner_text().strip()


def wait_status(page, pattern: str, timeout_s: float = 120, other_than: str = None) -> str:
    """The status text once it matches ``pattern`` (and differs from ``other_than``)."""
    page.wait_for_function("(a) => { const t = document.querySelector('#status').innerText.trim();"
                           " return t !== a.prev && new RegExp(a.p, 'm').test(t); }",
                           arg={"p": pattern, "prev": other_than}, timeout=timeout_s * 1000)
    return status(page)


def run(page, timeout_s: float = 150) -> str:
    """Press Reconstruct; the closing status line."""
    before = status(page)
    page.click("#run-btn")
    return wait_status(page, RUN_END, timeout_s, other_than=before)


def upload(page, path: Path) -> str:
    before = status(page)
    page.locator("#input-files input[type=file]").set_input_files(str(path))
    return wait_status(page, r"Press Reconstruct|^Error: |Click two", 90, other_than=before)


def canvas_stats(page, path: Path):
    """(fraction of pixels away from the background, std of the pixels) of a screenshot of the canvas."""
    page.locator("#viewer canvas").screenshot(path=str(path))
    px = np.asarray(Image.open(path).convert("RGB"), np.float32)
    from moremouse.app.ui import CLEAR

    bg = np.asarray(CLEAR[:3], np.float32) * 255
    away = np.abs(px - bg).max(-1) > 40
    return float(away.mean()), float(px.std())


def wait_mesh(page, path: Path, timeout_s: float = 60):
    """Poll screenshots of the 3D canvas until the mesh covers some of it (the viewer loads asynchronously)."""
    t0, stats = time.time(), (0.0, 0.0)
    while time.time() - t0 < timeout_s:
        if page.locator("#viewer canvas").count():
            stats = canvas_stats(page, path)
            if stats[0] > 0.01 and stats[1] > 5:
                return stats
        time.sleep(1)
    page.screenshot(path=str(path.with_name(path.stem + "_page.png")), full_page=True)
    raise AssertionError(f"the 3D view stayed blank for {timeout_s} s: {stats} (screenshot {path})")


def reconstruct_and_check(page, tmp_path: Path, tag: str, work: Path):
    t0 = time.time()
    text = run(page)
    assert text.startswith("Done: 1 reconstructed"), text
    t1 = time.time()
    rgb_stats = wait_mesh(page, tmp_path / f"{tag}_rgb.png")
    page.screenshot(path=str(tmp_path / f"{tag}_page.png"), full_page=True)
    # the embedding colouring renders other colours on the same canvas
    page.locator("#colour label", has_text="embedding").click()
    t2 = time.time()
    rgb_px = np.asarray(Image.open(tmp_path / f"{tag}_rgb.png").convert("RGB"), np.float32)
    while True:
        emb = wait_mesh(page, tmp_path / f"{tag}_embedding.png")
        emb_px = np.asarray(Image.open(tmp_path / f"{tag}_embedding.png").convert("RGB"), np.float32)
        if emb_px.shape == rgb_px.shape and np.abs(emb_px - rgb_px).mean() > 2:
            break
        assert time.time() - t2 < 60, "the embedding colouring looks like the RGB one"
        time.sleep(1)
    # the GLB as a user downloads it
    link = page.locator("#downloads a[download='mesh.glb']")
    with page.expect_download() as info:
        link.click()
    glb = tmp_path / f"{tag}_download.glb"
    info.value.save_as(str(glb))
    import trimesh

    scene = trimesh.load(str(glb), process=False)
    mesh = list(scene.geometry.values())[0]
    assert len(mesh.faces) > 100 and "_EMBEDDING" in mesh.vertex_attributes
    on_disk = sorted(work.rglob("mesh.glb"), key=lambda p: p.stat().st_mtime)[-1]
    assert glb.read_bytes() == on_disk.read_bytes()
    # keypoint files, whenever the reconstruction wrote them: the skeleton picture and the run's files
    if (on_disk.parent / "keypoints.png").is_file():
        page.get_by_role("tab", name="Keypoints").click()
        page.wait_for_selector("#keypoints img", timeout=30000)
        for name in sorted(p.name for p in on_disk.parent.parent.glob("keypoints*") if p.is_file()):
            assert page.locator(f"#run-downloads a[download='{name}']").count() == 1, name
        page.get_by_role("tab", name="3D").click()
    print(f"{tag}: run {t1 - t0:.1f} s, 3D views and download {time.time() - t1:.1f} s")
    return rgb_stats, emb


def test_synthetic_render_to_a_mesh_in_the_browser(app, page, synthetic_photo, tmp_path):
    url, proc, work = app
    text = upload(page, synthetic_photo)
    assert "Press Reconstruct" in text and "grabcut" in text, text
    assert page.locator("#preview img").count() == 1
    rgb, emb = reconstruct_and_check(page, tmp_path, "synthetic", work)
    print(f"synthetic: canvas covered {rgb[0]:.3f} (RGB) / {emb[0]:.3f} (embedding); screenshots in {tmp_path}")


def test_corrupt_upload_is_one_error_line_and_the_app_stays_up(app, page, synthetic_photo, tmp_path):
    url, proc, work = app
    bad = tmp_path / "corrupt.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(256))
    text = upload(page, bad)
    assert text.startswith("Error: InputError: cannot read image") and "\n" not in text.strip(), text
    text = run(page, 60)
    assert text.startswith("Error: Done: 0 reconstructed") and "failed corrupt: InputError: cannot read image" in text
    page.screenshot(path=str(tmp_path / "corrupt_page.png"), full_page=True)
    assert proc.poll() is None
    page.locator("#input-files button[aria-label='Clear']").click()  # the same page goes on working
    wait_status(page, r"^Upload a photo", 30)
    text = upload(page, synthetic_photo)
    assert "Press Reconstruct" in text, text
    assert run(page).startswith("Done: 1 reconstructed")


@pytest.mark.assets
def test_real_frame_with_a_drawn_box(app, page, assets_root, tmp_path):
    view = "real/markerless_mouse_1/frame0_mammal/frame0_6views_640x569"
    photo, fit = assets_root / view / "view0_orig.png", assets_root / view / "view0_mammal_render_textured.png"
    if not photo.is_file() or not fit.is_file():
        pytest.skip(f"{view} not available")
    render = np.asarray(Image.open(fit).convert("RGB")).astype(int)
    fg = np.abs(render - 255).max(-1) > 10
    fg[:40] = False  # the render's caption
    ys, xs = np.nonzero(fg)
    box = (xs.min() - 10, ys.min() - 10, xs.max() + 10, ys.max() + 10)  # around the MAMMAL fit
    url, proc, work = app
    upload(page, photo)
    img = page.locator("#preview img")
    bb = img.bounding_box()
    natural = page.evaluate("(e) => [e.naturalWidth, e.naturalHeight]", img.element_handle())
    scale = min(bb["width"] / natural[0], bb["height"] / natural[1])
    ox, oy = (bb["width"] - natural[0] * scale) / 2, (bb["height"] - natural[1] * scale) / 2
    for x, y in (box[:2], box[2:]):  # two clicks on the preview draw the box
        img.click(position={"x": ox + x * scale, "y": oy + y * scale})
        time.sleep(1.5)
    text = wait_status(page, r"covers|Error", 60)
    assert "covers" in text and "grabcut" in text, text
    drawn = [int(v) for v in re.findall(r"\d+", page.locator("#box textarea, #box input").first.input_value())]
    assert len(drawn) == 4 and max(abs(a - b) for a, b in zip(drawn, box)) <= 3, (drawn, box)
    rgb, emb = reconstruct_and_check(page, tmp_path, "real_view0", work)
    print(f"real view 0: canvas covered {rgb[0]:.3f} (RGB) / {emb[0]:.3f} (embedding)")
