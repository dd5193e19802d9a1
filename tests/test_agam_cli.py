"""``moremouse-train experiment=agam`` end to end on a tiny synthetic capture: 2 steps, checkpoint,
validation pictures, held-out evaluation, resume to step 3, refused resume with other settings, and
the avatar rebuilt from its checkpoint alone renders any cameras."""

import json
import os
import subprocess
import sys

import pytest
import torch

TINY = ["avatar_data.synthetic.num_frames=5", "avatar_data.synthetic.image_size=48", "avatar_data.val_frames=1",
        "avatar.uv_resolution=16", "avatar.depth=1", "avatar.base_channels=4", "avatar.style_dim=8",
        "avatar.embedding=false", "body.target_vertices=500", "trainer.val_check_interval=2",
        "checkpoint.every_n_steps=2", "trainer.enable_progress_bar=false", "logger=csv"]


def _train(args, tmp, cache):
    env = dict(os.environ, MOREMOUSE_CACHE=str(cache), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-m", "moremouse.cli.train", "experiment=agam", *args], capture_output=True,
                          text=True, env=env, cwd=tmp, timeout=600)


@pytest.mark.slow
def test_agam_train_resume_and_rebuild(tmp_path, shared_cache):
    run = tmp_path / "run"
    r = _train([*TINY, "trainer.max_steps=2", f"hydra.run.dir={run}"], tmp_path, shared_cache)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert "[train] stage1_s=" in r.stdout and "[eval] wrote " in r.stdout
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 2 and ckpt["hyper_parameters"]["avatar"]["uv_resolution"] == 16
    assert list((run / "val_images").glob("val_step*.png"))
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert set(summary["groups"]) == {"novel_view", "novel_pose", "novel_both"}  # 5 frames: 1 held out; camera 5
    assert summary["split"]["holdout_cameras"] == [5] and len(summary["split"]["holdout_frames"]) == 1
    for g in summary["groups"].values():
        assert g["psnr"] > 0 and 0 <= g["iou"] <= 1
    assert summary["lpips_status"].startswith("absent") or summary["lpips_status"] == "imagenet"
    assert (run / "eval" / "views.png").is_file() and (run / "eval" / "per_view.csv").is_file()
    # resume: continues to step 3 in the same run folder
    last = run / "checkpoints" / "last.ckpt"
    r = _train([*TINY, "trainer.max_steps=3", f"ckpt_path={last}"], tmp_path, shared_cache)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    assert torch.load(last, weights_only=True)["global_step"] == 3 and (run / "config-resume-1.yaml").is_file()
    # a resume with other avatar settings is refused in one line, naming the key
    r = _train([*[a for a in TINY if "uv_resolution" not in a], "avatar.uv_resolution=32", "trainer.max_steps=4",
                f"ckpt_path={last}"], tmp_path, shared_cache)
    assert r.returncode != 0 and "avatar.uv_resolution" in (r.stdout + r.stderr)
    # the checkpoint alone rebuilds the avatar, which renders any cameras for any pose
    from moremouse.avatar.system import load_avatar
    from moremouse.cameras import dannce_like_rig

    avatar = load_avatar(last)
    pose = avatar.body.rest_params(1)
    pose.translation = torch.tensor([[0.0, 0.0, 30.0]])
    with torch.no_grad():
        out = avatar.render(pose, dannce_like_rig().resized(32, 28)[:2])
    assert out["rgb"].shape == (2, 28, 32, 3) and float(out["mask"].max()) > 0.5


@pytest.mark.slow
def test_agam_unknown_key_refused(tmp_path, shared_cache):
    r = _train(["+avatar.uv_resolutoin=16", f"hydra.run.dir={tmp_path / 'bad'}"], tmp_path, shared_cache)
    assert r.returncode != 0 and "uv_resolutoin" in r.stderr and "Traceback" not in r.stderr
