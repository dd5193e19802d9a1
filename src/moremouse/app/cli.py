"""``moremouse-app``: the browser app on this machine.

    moremouse-app                                   # http://127.0.0.1:7860, outputs under ./outputs/app
    moremouse-app --port 0                          # any free port (the address is printed)
    moremouse-app --out /data/recon --ckpt RUN/stage2/checkpoints/last.ckpt --set mesh.resolution=256

Exit status 2 with one line for a bad option (unknown ``--set`` key, a value out of range, a port
in use, an ``--out`` that cannot be written, Gradio not installed).
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import socket
import sys
from pathlib import Path
from typing import List, Optional

from ..errors import ConfigError, MoReMouseError, one_line

log = logging.getLogger("moremouse.app")
DEFAULT_PORT = 7860


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on at ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _check_port(host: str, port: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ConfigError(f"cannot serve on {host}:{port} ({exc.strerror or exc}); choose another --port "
                              "(--port 0 takes any free one)") from None


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="moremouse-app", description="The moremouse browser app: photo, frames or "
                                "video of a mouse in, mesh, views, keypoints and files out (served on this machine).")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT}; 0 = any free port)")
    p.add_argument("--out", default="outputs/app", help="folder for uploads and reconstructions (default outputs/app)")
    p.add_argument("--ckpt", action="append", default=[], metavar="PATH",
                   help="a checkpoint to offer beside the released weights (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="a moremouse-reconstruct setting (configs/reconstruct.yaml), e.g. mesh.resolution=64; "
                   "repeatable")
    return p


def prepare(args: argparse.Namespace):
    """(callbacks, host, port) of the parsed options; MoReMouseError (one line) when one is bad."""
    from ..utils.output_folders import writable_folder
    from ..utils.paths import assets_dir
    from . import adapter
    from .callbacks import AppCallbacks

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must be in 0..65535, got {args.port}")
    try:
        loopback = ipaddress.ip_address(socket.gethostbyname(args.host)).is_loopback
    except (OSError, ValueError):
        raise ConfigError(f"--host {args.host!r} is not an address of this machine") from None
    if not loopback:
        log.warning("serving on %s: anyone who can reach this machine can upload files and run reconstructions",
                    args.host)
    out = Path(args.out).expanduser()
    root = assets_dir()
    if root is not None and (out.resolve() == root.resolve() or root.resolve() in out.resolve().parents):
        raise ConfigError(f"--out {out} is inside the asset folder {root}; choose another folder")
    writable_folder(out, "app folder (--out)")
    for c in args.ckpt:
        if not Path(c).expanduser().is_file():
            raise ConfigError(f"--ckpt {c}: no such file")
    base = adapter.default_settings(args.overrides)
    port = free_port(args.host) if args.port == 0 else args.port
    _check_port(args.host, port)
    return AppCallbacks(out, base, args.ckpt), args.host, port


def main(argv: Optional[List[str]] = None) -> None:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    for noisy in ("httpx", "httpcore", "urllib3"):  # Gradio's own start-up requests
        logging.getLogger(noisy).setLevel(logging.WARNING)
    try:
        cb, host, port = prepare(args)
        os.environ.setdefault("GRADIO_TEMP_DIR", str(cb.work / ".uploads"))  # uploads stay beside the outputs
        try:
            from . import ui
        except ImportError as exc:
            raise ConfigError(f"the app needs Gradio: pip install 'moremouse[app]' ({one_line(exc)})") from None
        demo = ui.build(cb)
        demo.queue(default_concurrency_limit=1)
        demo.launch(server_name=host, server_port=port, prevent_thread_lock=True, quiet=True, share=False,
                    inbrowser=False, allowed_paths=[str(cb.work)], theme=ui.theme(), ssr_mode=False,
                    footer_links=[], mcp_server=False)
    except MoReMouseError as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        sys.exit(2)
    url = f"http://{host}:{port}/"
    print(f"moremouse-app: serving on {url} (outputs in {cb.work}; Ctrl+C to stop)", flush=True)
    try:
        demo.block_thread()
    except KeyboardInterrupt:
        pass
    finally:
        demo.close()


__all__ = ["main", "parser", "prepare", "free_port"]
