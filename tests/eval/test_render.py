"""Videos of episodes (``eval --video``): offscreen frames of the toy task and of Can, the clips,
the side-by-side and the strip, and episodes that are the same with and without rendering.

Rendering runs in a child process: MuJoCo reads ``MUJOCO_GL`` once, when it is first imported,
and this process imported it long before."""

import ctypes.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from eval import render
from eval.cli import main
from eval.tasks import gl

GL = [b for b, (lib, _) in gl.LIBRARIES.items() if ctypes.util.find_library(lib)]
needs_gl = pytest.mark.skipif(not GL, reason="no offscreen GL library (Debian: apt-get install libosmesa6)")
try:
    import imageio_ffmpeg  # noqa: F401

    ENCODER = True
except ImportError:
    ENCODER = False
needs_encoder = pytest.mark.skipif(not ENCODER, reason="no video encoder: pip install -e '.[video]'")


def _child(code: str, **env) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                          env={**environ, **env})


@needs_gl
@pytest.mark.parametrize("task", ["toy", "can"])
def test_three_frames_of_a_task_render_offscreen_and_leave_the_physics_alone(task):
    code = f"""
from eval.tasks.gl import choose_backend
choose_backend()
from eval import render
import numpy as np
from eval.tasks import get_task as get
t = get({task!r}); env = t.make_env(); env.reset(t.eval_seed_base)
model, data = env.model_data()
cam = render.Camera(model, t.camera, 64, 48)
frames, states = [], []
for i in range(3):
    before = env.get_state().data.qpos.copy()
    frames.append(cam(data))
    assert np.array_equal(before, data.qpos), "rendering moved the physics"
    states.append(env.step(np.ones(t.action_dim) * 0.5)[0])
cam.close()
f = np.stack(frames)
print(f.shape, f.dtype, float(f.std()), float(np.abs(f[0].astype(int) - f[2]).mean()))
"""
    r = _child(code)
    assert r.returncode == 0, r.stderr[-2000:]
    shape, dtype, spread, moved = r.stdout.split(")")[0] + ")", *r.stdout.split(")")[1].split()
    assert shape == "(3, 48, 64, 3" + ")" and dtype == "uint8"
    assert float(spread) > 5  # a scene, not a blank buffer
    assert float(moved) > 0  # the frames follow the motion


def test_no_gl_library_is_one_line_naming_the_package(monkeypatch):
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if not yet imported
    monkeypatch.delitem(sys.modules, "mujoco")
    with pytest.raises(RuntimeError, match="apt-get install libosmesa6"):
        gl.choose_backend()


@pytest.mark.parametrize("argv, message", [
    (["--video", "3", "--episodes", "2"], "the run has 2 episodes"),
    (["--video", "-1"], "--video must be"),
    (["--video", "1", "--video-every", "0"], "--video-every must be"),
    (["--video", "1", "--spec-file", "eval/tasks/can/specs.toml"], "one formula's run"),
])
def test_bad_video_options_are_refused_before_any_work(argv, message, tmp_path, capsys):
    assert main(["eval", *argv, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_labels_the_side_by_side_and_the_strip(tmp_path):
    frame = np.full((48, 64, 3), 90, np.uint8)
    labeled = render.label(frame, ["base  seed 1", "step 4"])
    assert labeled.shape == frame.shape and (labeled != frame).any() and (labeled[-10:] == frame[-10:]).all()
    a = render.Clip("base", 1, [0, 4, 8], [frame + i for i in range(3)], ["free", "transport", "transport"])
    b = render.Clip("guided", 1, [0, 4], [frame + 10 + i for i in range(2)], ["free", "transport"])
    both = render.side_by_side([a, b], [a.frames, b.frames])
    assert len(both) == 3 and both[0].shape == (48, 128, 3)
    assert (both[2][:, 64:] == b.frames[-1]).all()  # an episode that ended holds its last frame
    assert b.frame_at(8)[1] and not a.frame_at(8)[1]
    steps = render.strip([a, b], tmp_path / "strip.png", columns=3)
    assert steps == [4, 6, 8] and (tmp_path / "strip.png").stat().st_size > 0  # over the transport only


def test_same_episode_tells_another_run_apart():
    rec = {"steps": 10, "success_step": 8, "first_actions": [[0.1, 0.2]], "scores": {
        "G(x > 0)": {"receding": {"satisfied": True}, "episode": {"robustness": 0.5}}}}
    assert render.same_episode(rec, json.loads(json.dumps(rec)))
    assert not render.same_episode(rec, {**rec, "first_actions": [[0.1, 0.2000001]]})
    assert not render.same_episode(rec, {**rec, "steps": 11})


@needs_gl
@needs_encoder
def test_eval_video_writes_clips_of_the_same_episodes(toy_run, tmp_path):
    out = tmp_path / "eval"
    code = f"""
import sys
from eval.cli import main
sys.exit(main(["eval", "--task", "toy", "--policy", {str(toy_run / 'policy.pt')!r}, "--wm", {str(toy_run / 'wm.pt')!r},
               "--methods", "base", "guided-learned", "--episodes", "2", "--spec", "G(hand_y < 0)",
               "--video", "1", "--video-every", "10", "--lockstep", "2", "--out", {str(out)!r}]))
"""
    r = _child(code)
    assert r.returncode == 0, r.stderr[-3000:]
    index = json.loads((out / "videos" / "index.json").read_text())
    assert index["backend"] in GL and len(index["clips"]) == 2 and len(index["groups"]) == 1  # the lockstep pair, rerun whole
    eps = {(e["method"], e["seed"]): e for e in map(json.loads, (out / "episodes.jsonl").read_text().splitlines())}
    import imageio.v2 as imageio

    for clip in index["clips"]:
        assert clip["matches"] is True  # the rendered run is the evaluation's episode
        ep = eps[(clip["method"], clip["seed"])]
        assert clip["steps"] == ep["steps"] and clip["frames"] == ep["steps"] // 10 + 1 + (ep["steps"] % 10 > 0)
        frames = [f for f in imageio.get_reader(out / "videos" / clip["file"])]  # (list() asks its infinite length)
        assert len(frames) == clip["frames"] and frames[0].shape == (render.HEIGHT, render.WIDTH, 3)
    seed = index["clips"][0]["seed"]
    both = [f for f in imageio.get_reader(out / "videos" / f"side_by_side_seed{seed}.mp4")]
    assert both[0].shape == (render.HEIGHT, 2 * render.WIDTH, 3)
    assert (out / "videos" / f"strip_seed{seed}.png").stat().st_size > 0
    assert "videos in" in r.stdout and "ms a frame" in r.stdout
