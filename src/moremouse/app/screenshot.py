"""The README's picture of the app, made from a synthetic input (never from real frames):

    python -m moremouse.app.screenshot docs/images/app_example.png

starts ``moremouse-app`` on a free loopback port, uploads view 0 of the first held-out scene of the
embedded default's dense-view set (:func:`held_out_render`), reconstructs it with the released weights
and saves a screenshot of the page. Needs ``playwright`` (PyPI) and a Chromium binary (Debian's
``chromium``, or ``$MOREMOUSE_CHROMIUM``); the browser test (tests/test_app_browser.py) uses the same
helpers.
"""

from __future__ import annotations

import argparse
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np

#: software WebGL for a headless Chromium without a GPU
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]


def chromium_binary() -> Optional[str]:
    """``$MOREMOUSE_CHROMIUM``, else the first of chromium / chromium-browser / google-chrome on PATH."""
    for cand in (os.environ.get("MOREMOUSE_CHROMIUM"), shutil.which("chromium"), shutil.which("chromium-browser"),
                 shutil.which("google-chrome")):
        if cand and Path(cand).is_file():
            return cand
    return None


def held_out_render(cache: Path) -> np.ndarray:
    """(H,W,3) float in [0,1]: view 0 of the first held-out scene of the embedded default's dense-view
    set (``experiment=full``), rendered alone by the data set's own generator: the same pixels as that
    scene's stored view, without generating the whole set. ``cache`` is the moremouse cache (the body's
    embedding is computed there once)."""
    from unittest import mock

    from hydra import compose, initialize_config_dir

    from .. import configs
    from ..data.generate import DenseViewGenerator
    from ..utils.config import plain_dict

    configs.register_resolvers()
    with mock.patch.dict(os.environ, {"MOREMOUSE_CACHE": str(cache)}):
        with initialize_config_dir(str(Path(configs.__file__).resolve().parent), version_base=None):
            cfg = compose("train", overrides=["experiment=full", f"paths.cache_dir={cache}"])
        gen = DenseViewGenerator(plain_dict(cfg.data)["generation"], cfg.body, cfg.pose_prior,
                                 root=Path(cache) / "unused", device="cpu")
        spec = next(s for split, _, specs in gen.table if split == "eval" for s in specs)
        return gen.render(spec)["views"]["rgb"][0]


def save_rgb(rgb: np.ndarray, path: Path) -> Path:
    from PIL import Image

    Image.fromarray((np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path)
    return Path(path)


def start_app(work: Path, settings: List[str], env: Optional[dict] = None,
              timeout_s: float = 120) -> Tuple[subprocess.Popen, str, List[str]]:
    """``python -m moremouse.app --port 0 --out work --set ...`` in a subprocess; (process, its
    address, its output lines so far). RuntimeError with the output when no address comes."""
    cmd = [sys.executable, "-m", "moremouse.app", "--port", "0", "--out", str(work)]
    for s in settings:
        cmd += ["--set", s]
    env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines: "queue.Queue[str]" = queue.Queue()
    log: List[str] = []

    def pump():
        for line in proc.stdout:
            log.append(line)
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        try:
            line = lines.get(timeout=1)
        except queue.Empty:
            if proc.poll() is not None:
                break
            continue
        m = re.search(r"serving on (http://127\.0\.0\.1:\d+/)", line)
        if m:
            return proc, m.group(1), log
    proc.kill()
    raise RuntimeError("moremouse-app did not print its address:\n" + "".join(log)[-3000:])


def main(argv: Optional[List[str]] = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", help="PNG to write (e.g. docs/images/app_example.png)")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=1000)
    args = p.parse_args(argv)
    from playwright.sync_api import sync_playwright

    chromium = chromium_binary()
    if chromium is None:
        sys.exit("error: no Chromium binary (apt-get install chromium, or set MOREMOUSE_CHROMIUM)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        photo = save_rgb(held_out_render(tmp / "cache"), tmp / "synthetic_mouse.png")
        proc, url, _ = start_app(tmp / "work", ["mesh.resolution=128"],
                                 env=dict(os.environ, GRADIO_TEMP_DIR=str(tmp / "gradio")))
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": args.width, "height": args.height})
                page.goto(url)
                page.locator("#input-files input[type=file]").set_input_files(str(photo))
                page.wait_for_function("() => /Press Reconstruct/.test(document.querySelector('#status').innerText)",
                                       timeout=120000)
                page.click("#run-btn")
                page.wait_for_function("() => /^Done: /m.test(document.querySelector('#status').innerText.trim())",
                                       timeout=300000)
                page.wait_for_selector("#viewer canvas", timeout=60000)
                time.sleep(8)  # the viewer loads the GLB asynchronously
                page.evaluate("window.scrollTo(0, 0)")
                time.sleep(1)
                page.screenshot(path=args.out)
                browser.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
