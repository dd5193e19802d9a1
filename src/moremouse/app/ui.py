"""The page of ``moremouse-app`` (Gradio Blocks): inputs and mask preview on the left, the result
on the right. Every callback is a method of :class:`moremouse.app.callbacks.AppCallbacks`; this
module only turns widget values into its arguments and its results into widget updates.

Element ids (``elem_id``) used by the browser test: ``input-files``, ``mask-choice``, ``box``,
``preview``, ``run-btn``, ``status``, ``viewer``, ``colour``, ``frame-slider``, ``downloads``,
``run-downloads``, ``sheet``, ``frames-table``.
"""

from __future__ import annotations

import os
from typing import Any, List

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")  # nothing leaves this machine

import gradio as gr  # noqa: E402

from ..registry import REGISTRY  # noqa: E402
from . import adapter as A  # noqa: E402
from .callbacks import AppCallbacks, RunUpdate  # noqa: E402

TITLE = "moremouse: a mouse in 3D from one photo or a video"
INTRO = (f"# {TITLE}\n"
         "Upload a photo, several frames (or a .zip of them) or a video of one mouse, check the mask, press "
         "**Reconstruct**. The same code as `moremouse-reconstruct` runs on this machine; nothing is uploaded "
         "anywhere else. Outputs: a mesh you can turn (RGB or the geodesic embedding), the four-view sheet, "
         "a turntable, keypoints when the reconstruction writes them, and every file to download.")
MASK_HELP = ("auto: the image's alpha channel, else GrabCut (photos) / median background (videos); "
             "box: GrabCut inside a box you draw on the preview; file: a mask image for every frame; "
             "or any segmenter (`moremouse-list segmenter`).")
COLOURS = ["RGB", "embedding"]
#: background of the 3D view (RGBA in [0, 1]); the browser test measures the mesh against it
CLEAR = (0.96, 0.96, 0.96, 1.0)


def theme():
    """The default theme with the system's fonts (no font is fetched from the internet)."""
    return gr.themes.Default(font=["ui-sans-serif", "system-ui", "sans-serif"],
                             font_mono=["ui-monospace", "monospace"])


def build(cb: AppCallbacks) -> gr.Blocks:
    """The page, wired to ``cb``."""
    d = cb.defaults()
    mask_choices = [A.MASK_AUTO, A.MASK_BOX, A.MASK_FILE, *REGISTRY.keys("segmenter")]
    import torch

    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    with gr.Blocks(title="moremouse", analytics_enabled=False) as demo:
        state = gr.State({})
        tracks = gr.State(None)
        gr.Markdown(INTRO)
        with gr.Row():
            with gr.Column(scale=2, min_width=320):
                files = gr.File(label="Photo, frames (several files or a .zip) or a video", file_count="multiple",
                                elem_id="input-files")
                preview = gr.Image(label="Mask preview (click two corners to draw a box)", interactive=False,
                                   type="numpy", format="png", height=280, elem_id="preview")
                ckpt = gr.Dropdown(cb.checkpoints, value=cb.checkpoints[0], allow_custom_value=True,
                                   label="Checkpoint (or type the path of a moremouse-train checkpoint)",
                                   elem_id="ckpt")
                mask = gr.Dropdown(mask_choices, value=A.MASK_AUTO, label="Mask", info=MASK_HELP,
                                   elem_id="mask-choice")
                box = gr.Textbox(label="Box x0, y0, x1, y1 (pixels; or click two corners on the preview)",
                                 elem_id="box")
                mask_file = gr.File(label="Mask image (white = mouse)", file_count="single", visible=False,
                                    elem_id="mask-file")
                with gr.Accordion("Calibration (optional)", open=False):
                    calib = gr.File(label="cameras.json (capture layout or DANNCE)", file_count="single",
                                    file_types=[".json"], elem_id="calibration")
                    view = gr.Dropdown([], label="The photo's camera (view)", allow_custom_value=True,
                                       elem_id="view")
                with gr.Accordion("Settings", open=False):
                    mesh_res = gr.Number(d["mesh.resolution"], label="Mesh resolution (marching cubes, per axis)",
                                         precision=0, elem_id="mesh-resolution")
                    views_res = gr.Number(d["views.resolution"], label="Sheet tile size (pixels)", precision=0,
                                          elem_id="views-resolution")
                    turntable = gr.Checkbox(d["turntable"], label="Turntable (GIF and MP4)", elem_id="turntable")
                    stride = gr.Number(d["stride"], label="Every n-th frame (folders, videos)", precision=0)
                    max_frames = gr.Number(d["max_frames"], label="At most this many frames (0 = all)", precision=0)
                    device = gr.Dropdown(devices, value=d["device"] if d["device"] in devices else "cpu",
                                         label="Device", allow_custom_value=True)
                with gr.Row():
                    run_btn = gr.Button("Reconstruct", variant="primary", elem_id="run-btn")
                    stop_btn = gr.Button("Stop", elem_id="stop-btn")
                status = gr.Markdown("Upload a photo, several frames, a .zip of frames or a video.",
                                     elem_id="status")
            with gr.Column(scale=3, min_width=420):
                with gr.Tab("3D"):
                    colour = gr.Radio(COLOURS, value="RGB", label="Colour", elem_id="colour")
                    viewer = gr.Model3D(label="Mesh (drag to turn, scroll to zoom)", clear_color=CLEAR,
                                        camera_position=(-50, 72, None), height=440, interactive=False,
                                        elem_id="viewer")
                with gr.Tab("Views"):
                    sheet = gr.Image(label="Front / back / left / right x RGB / embedding / normals", type="filepath",
                                     interactive=False, elem_id="sheet")
                    turn = gr.Image(label="Turntable", type="filepath", interactive=False, elem_id="turntable-view")
                with gr.Tab("Keypoints"):
                    kp_img = gr.Image(label="Keypoints and skeleton", type="filepath", interactive=False,
                                      elem_id="keypoints")
                    with gr.Row():
                        axis = gr.Radio(list(A.AXES), value="x", label="Coordinate (x, y, z; u, v = photo pixels)")
                        smoothed = gr.Checkbox(False, label="Smoothed (keypoints_smoothed.csv)")
                    kp_pick = gr.Dropdown([], value=[], multiselect=True, label="Keypoints")
                    plot = gr.LinePlot(x="frame", y="value", color="keypoint", label="Keypoint trajectories",
                                       elem_id="trajectories")
                    kp_note = gr.Markdown("Keypoints appear here when the reconstruction writes them "
                                          "(keypoints.png, keypoints.csv).")
                slider = gr.Slider(0, 1, value=0, step=1, label="Frame", visible=False, elem_id="frame-slider")
                info = gr.Markdown("", elem_id="frame-info")
                downloads = gr.File(label="Files of this frame", file_count="multiple", interactive=False,
                                    elem_id="downloads")
                run_downloads = gr.File(label="Whole run (frames.json, keypoints, everything as .zip)",
                                        file_count="multiple", interactive=False, elem_id="run-downloads")
                table = gr.Dataframe(headers=["frame", "status", "reason", "seconds"], label="Frames",
                                     interactive=False, wrap=True, elem_id="frames-table")

        settings = [mesh_res, views_res, turntable, stride, max_frames, device]
        mask_inputs = [ckpt, mask, box, mask_file, calib, view]

        def do_upload(files_, st, *args):
            return cb.upload(files_, st, *args[:6], list(args[6:]))

        def do_preview(st, *args):
            return cb.preview(st, *args[:6], list(args[6:]))

        files.upload(do_upload, [files, state, *mask_inputs, *settings], [state, preview, status])
        files.clear(lambda: ({}, None, "Upload a photo, several frames, a .zip of frames or a video."), None,
                    [state, preview, status])
        for ev in (mask.change, box.submit, box.blur, mask_file.upload, mask_file.clear):
            ev(do_preview, [state, *mask_inputs, *settings], [preview, status])
        mask.change(lambda m: gr.update(visible=m == A.MASK_FILE), mask, mask_file)

        def do_click(st, box_, evt: gr.SelectData):
            x, y = evt.index[:2]
            return cb.click(st, x, y, box_)

        preview.select(do_click, [state, box], [state, box, mask]).then(
            do_preview, [state, *mask_inputs, *settings], [preview, status])

        def do_calibration(c):
            names, first, msg = cb.calibration(c)
            return gr.update(choices=names, value=first), msg

        calib.upload(do_calibration, calib, [view, status])
        calib.clear(do_calibration, calib, [view, status])

        frame_outputs = [viewer, sheet, turn, kp_img, downloads, info]

        def frame_updates(fv, shown_model: Any = None) -> List[Any]:
            """Widget values of a frame view. The 3D view is left alone when it already shows that
            file: Gradio's Model3D drops a model whose viewer is still loading when the same value
            arrives again, and the view would stay empty."""
            if fv is None:
                return [gr.skip()] * len(frame_outputs)
            model = gr.skip() if fv.model == shown_model else fv.model
            return [model, fv.sheet, fv.turntable, fv.keypoints, fv.downloads, fv.info]

        def track_updates(tr, ax, picked):
            table_, names, picked, note = cb.trajectories(tr, ax, picked)
            return table_, gr.update(choices=names, value=picked), note

        def do_run(st, ax, col, *args, progress=gr.Progress()):
            upd: RunUpdate
            shown = None
            for upd in cb.run(st, *args[:6], list(args[6:]), colour=col):
                if upd.progress is not None:
                    done, total = upd.progress
                    progress((done, total), desc="reconstructing", unit="frames")
                n = len(upd.frames)
                slider_upd = gr.update(maximum=max(n - 1, 1), value=max(n - 1, 0) if not upd.finished else 0,
                                       visible=n > 1)
                tail = [gr.skip()] * 5
                if upd.finished:
                    tail = [upd.run_downloads or None, upd.tracks, *track_updates(upd.tracks, ax, None)]
                views = frame_updates(upd.frame, shown)
                shown = upd.frame.model if upd.frame is not None else shown
                yield (st, upd.status, upd.table, slider_upd, *views, *tail)

        run_outputs = [state, status, table, slider, *frame_outputs, run_downloads, tracks, plot, kp_pick, kp_note]
        run_btn.click(do_run, [state, axis, colour, *mask_inputs, *settings], run_outputs)
        stop_btn.click(cb.stop, state, status)

        def do_frame(st, i, c):
            return frame_updates(cb.frame_view(st, i, c))

        # user input only: a programmatic slider change (the run's own updates) must not resend the model
        slider.input(do_frame, [state, slider, colour], frame_outputs)
        colour.input(do_frame, [state, slider, colour], frame_outputs)

        def do_tracks(tr, ax, picked):
            tab, _, note = track_updates(tr, ax, picked)
            return tab, note

        def do_smoothed(st, sm, ax, picked):
            tr = cb.tracks(st, sm)
            return (tr, *track_updates(tr, ax, picked))

        axis.change(do_tracks, [tracks, axis, kp_pick], [plot, kp_note])
        kp_pick.input(do_tracks, [tracks, axis, kp_pick], [plot, kp_note])
        smoothed.change(do_smoothed, [state, smoothed, axis, kp_pick], [tracks, plot, kp_pick, kp_note])
    return demo


__all__ = ["build", "theme", "TITLE"]
