"""Videos of evaluation episodes, rendered offscreen from the task's camera on a CPU machine.

``eval --video K`` renders the first K seeds of every method after the evaluation: each episode
is run again in this process with a frame taken every ``every`` steps, and its record is
compared with the evaluation's (the same seed gives the same episode: ``matches`` in
``videos/index.json`` says whether it did). Rendering therefore never enters the evaluation's
timings, and its own cost is reported per frame. Per seed it writes one clip per method
(``<method>_seed<seed>.mp4``), the methods side by side (``side_by_side_seed<seed>.mp4``) and
a strip of frames at fixed steps of the transport, one row a method (``strip_seed<seed>.png``).

The GL backend is MuJoCo's, chosen by ``MUJOCO_GL`` before MuJoCo is first imported
(``eval.tasks.gl.choose_backend``): EGL where a GPU is, OSMesa elsewhere, or what the user set. The video
dependencies are the ``[video]`` extra (imageio with its own ffmpeg); OSMesa is a system
package (Debian: ``apt-get install libosmesa6``).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from diffsim_guide.types import SetupError
from eval.tasks.gl import LIBRARIES

WIDTH, HEIGHT = 320, 240  # multiples of 16: the encoder's macro blocks
FPS = 10
def _video_modules():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401 - the encoder imageio's ffmpeg plugin runs
    except ImportError:
        raise SetupError("--video needs imageio and imageio-ffmpeg: pip install -e '.[video]'") from None
    return imageio


class Camera:
    """Frames of one environment's live MuJoCo data from a named camera (None: a free camera
    framing the model). It only reads the data: the physics is not touched."""

    def __init__(self, model, camera: str | None, width: int = WIDTH, height: int = HEIGHT):
        import mujoco

        if camera is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"the scene has no camera {camera!r}")
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        try:
            self.renderer = mujoco.Renderer(model, height, width)
        except Exception as e:  # noqa: BLE001 - every backend fails in its own way; say which and what to do
            gl = os.environ.get("MUJOCO_GL", "(unset)")
            need = LIBRARIES.get(gl, ("", "libosmesa6"))[1]
            raise SetupError(f"offscreen rendering with MUJOCO_GL={gl} failed ({type(e).__name__}: {e}); "
                               f"install {need} (Debian) or set MUJOCO_GL to osmesa or egl") from None
        self.camera = camera
        self.option = mujoco.MjvOption()
        self.option.sitegroup[:] = 0  # sites are markers (robosuite's grip cylinders), not the scene
        self.free = None
        if camera is None:
            self.free = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(model, self.free)
        self.seconds, self.frames = 0.0, 0

    def __call__(self, data) -> np.ndarray:
        t = time.perf_counter()
        self.renderer.update_scene(data, camera=self.free if self.camera is None else self.camera,
                                   scene_option=self.option)
        frame = self.renderer.render().copy()
        self.seconds += time.perf_counter() - t
        self.frames += 1
        return frame

    def close(self) -> None:
        self.renderer.close()


@dataclass
class Clip:
    """One episode's frames and what is written on them."""

    method: str
    seed: int
    steps: list = field(default_factory=list)  # the step of each frame (0: after reset)
    frames: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    signals: dict = field(default_factory=dict)  # the formula's signals at every state of the episode

    def frame_at(self, step: int) -> tuple[np.ndarray, bool]:
        """The frame at ``step`` or the last one before it, and whether the episode had ended."""
        i = int(np.searchsorted(self.steps, step, side="right")) - 1
        return self.frames[max(i, 0)], step > self.steps[-1]


def label(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """``frame`` with ``lines`` written on a dark band at its top."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    try:
        font = ImageFont.load_default(size=12)
    except TypeError:  # Pillow < 10.1: the bitmap font only
        font = ImageFont.load_default()
    draw.rectangle([0, 0, img.width, 4 + 14 * len(lines)], fill=(0, 0, 0, 150))
    for i, text in enumerate(lines):
        draw.text((4, 2 + 14 * i), text, fill=(255, 255, 255, 255), font=font)
    return np.asarray(img)


def chunk_robustness(runner, record: dict, states: np.ndarray) -> np.ndarray:
    """The run's formula's robustness (in the signals' scales) at every chunk start of the
    task's span, over the chunk's executed window: the receding reading of ``eval.scoring``."""
    from eval.scoring import score_episode

    c = runner.policy.config
    return np.asarray(score_episode(runner.formula, runner.task.signals(states), record["success_step"],
                                    c.n_action_steps, c.horizon, runner.scales, per_chunk=True,
                                    after_success=runner.task.span_after_success)["receding"]["per_chunk"])


def annotate(clip: Clip, rho: np.ndarray, every: int, spec: str) -> list[np.ndarray]:
    """The clip's frames with the method and seed, the step, the phase and the robustness of
    the executed window that holds the step (the chunk started at or before it)."""
    out = []
    for step, frame, phase in zip(clip.steps, clip.frames, clip.phases):
        k = max(step - 1, 0) // every  # state ``step`` is in the window of chunk start (step - 1) // every
        r = f"{rho[k]:+.2f}" if k < len(rho) else "-"
        out.append(label(frame, [f"{clip.method}  seed {clip.seed}", f"step {step}  {phase}  rho {r}  {spec}"]))
    return out


def side_by_side(clips: list[Clip], labeled: list[list[np.ndarray]]) -> list[np.ndarray]:
    """One frame per step of the longest clip, the methods left to right; an episode that has
    ended holds its last frame."""
    steps = sorted(set().union(*(c.steps for c in clips)))
    out = []
    for step in steps:
        row = []
        for c, frames in zip(clips, labeled):
            i = int(np.searchsorted(c.steps, step, side="right")) - 1
            row.append(frames[max(i, 0)])
        out.append(np.concatenate(row, axis=1))
    return out


def write_clip(path: Path, frames: list[np.ndarray], fps: int = FPS) -> None:
    imageio = _video_modules()
    with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=16) as w:
        for f in frames:
            w.append_data(f)


def strip(clips: list[Clip], path: Path, columns: int = 6, phase: str = "transport") -> list[int]:
    """A PNG of frames at ``columns`` fixed steps, one row a method (the first clip on top):
    the steps spread over the span in which any clip is in ``phase`` (the whole episode where
    none is). Saved with a 256-colour palette (a third of the RGBA size; the frames and labels
    read the same). Returns the steps."""
    import io

    from matplotlib.figure import Figure
    from PIL import Image

    inside = [s for c in clips for s, p in zip(c.steps, c.phases) if p == phase]
    lo, hi = (min(inside), max(inside)) if inside else (0, max(c.steps[-1] for c in clips))
    steps = sorted({int(round(x)) for x in np.linspace(lo, hi, columns)})
    fig = Figure(figsize=(1.9 * len(steps), 1.75 * len(clips) + 0.3))
    axes = fig.subplots(len(clips), len(steps), squeeze=False)
    for r, c in enumerate(clips):
        for j, step in enumerate(steps):
            ax = axes[r, j]
            frame, ended = c.frame_at(step)
            ax.imshow(frame)
            ax.set_xticks([]), ax.set_yticks([])
            at = min(step, c.steps[-1])
            ax.set_xlabel("  ".join(f"{k} {float(v[at]):.3g}" for k, v in c.signals.items() if at < len(v)), fontsize=7)
            if r == 0:
                ax.set_title(f"step {step}", fontsize=8)
            if ended:
                ax.text(0.5, 0.5, "ended", transform=ax.transAxes, ha="center", color="white", fontsize=9,
                        bbox=dict(facecolor="black", alpha=0.5, lw=0))
        axes[r, 0].set_ylabel(c.method, fontsize=8)
    fig.suptitle(f"seed {clips[0].seed}: {phase}" if inside else f"seed {clips[0].seed}", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    Image.open(buf).convert("RGB").quantize(256).save(path, optimize=True)
    return steps


def same_episode(a: dict, b: dict) -> bool:
    """Whether two records of one (method, seed) are the same episode: length, success step,
    the first chunk's actions and the run's scores."""
    return (a["steps"] == b["steps"] and a["success_step"] == b["success_step"]
            and np.array_equal(np.asarray(a["first_actions"], np.float32), np.asarray(b["first_actions"], np.float32))
            and _scores(a) == _scores(b))


def _scores(r: dict) -> dict:
    return {k: (v["receding"]["satisfied"], round(float(v["episode"]["robustness"]), 6)) for k, v in r["scores"].items()}


def render_run(task, config, methods: list[str], seeds: list[int], out_dir, every: int, stored: list[dict] | None = None,
               progress=None, groups: list[list[int]] | None = None) -> dict:
    """Render ``seeds`` of every method into ``out_dir`` (see the module's docstring); returns
    the index written to ``out_dir/index.json``: per clip its frames, rendering seconds and
    whether its episode matches the stored one of the same method and seed. ``groups``: the
    run's lockstep groups (lists of seeds) that hold ``seeds``, each run again whole so that
    its episodes are the run's to the bit (a batch's rounding is its own); None: one by one."""
    from diffsim_guide import jsonio
    from eval.runner import Runner

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _video_modules()
    runner = Runner(task, config)
    model, _ = runner.env.model_data()
    camera = Camera(model, task.camera)
    by_key = {(e["method"], e["seed"]): e for e in stored or []}
    shown = set(seeds)
    groups = groups or [[s] for s in seeds]
    index = {"backend": os.environ.get("MUJOCO_GL"), "camera": task.camera, "size": [WIDTH, HEIGHT], "every": every,
             "fps": FPS, "groups": groups, "clips": [], "side_by_side": [], "strips": []}
    clips: dict = {}  # (method, seed) -> (Clip, its frames labeled)
    try:
        for method in methods:
            for group in groups:
                taken = {s: (Clip(method, s), []) for s in group if s in shown}  # seed -> (clip, every state)

                def take(seed, env, step):
                    clip = taken[seed][0]
                    clip.steps.append(step)
                    clip.frames.append(camera(env.model_data()[1]))
                    clip.phases.append(task.phase_of(env))

                def on_step(seed, env, step):  # step 0: after reset; then after each action
                    if seed in taken:
                        taken[seed][1].append(env.state())
                        if step % every == 0:
                            take(seed, env, step)

                t0, s0 = time.perf_counter(), camera.seconds
                records = runner.run_many(method, list(group), on_step=on_step)
                for slot, (seed, record) in enumerate(zip(group, records)):
                    if seed not in taken:
                        continue
                    if "error" in record:
                        raise RuntimeError(f"{method} seed {seed} failed while rendering: {record['error']}")
                    clip, states = taken[seed]
                    if clip.steps[-1] != record["steps"]:  # the episode's last state, whatever the stride
                        take(seed, runner.slot_env(slot), record["steps"])
                    rho = chunk_robustness(runner, record, np.array(states))
                    clip.signals = {k: np.asarray(v) for k, v in task.signals(np.array(states)).items()
                                    if k in runner.formula.signals}
                    frames = annotate(clip, rho, runner.policy.config.n_action_steps, config.spec)
                    name = f"{method}_seed{seed}.mp4"
                    write_clip(out_dir / name, frames)
                    old = by_key.get((method, seed))
                    index["clips"].append({"file": name, "method": method, "seed": seed, "frames": len(frames),
                                           "steps": record["steps"], "success": record["success"],
                                           "matches": None if old is None else same_episode(old, record)})
                    clips[(method, seed)] = (clip, frames)
                render_s = camera.seconds - s0
                n = sum(len(taken[s][0].frames) for s in taken)
                for c in index["clips"][-len(taken):]:  # the group's rendering and wall time, shared by its clips
                    c.update(render_s=round(render_s * c["frames"] / max(n, 1), 3),
                             ms_per_frame=round(1e3 * render_s / max(n, 1), 1),
                             group_s=round(time.perf_counter() - t0, 2))
                    if progress is not None:
                        progress(c)
        for seed in seeds:
            row = [clips[(m, seed)] for m in methods]
            if len(row) > 1:
                name = f"side_by_side_seed{seed}.mp4"
                write_clip(out_dir / name, side_by_side([c for c, _ in row], [f for _, f in row]))
                index["side_by_side"].append(name)
            name = f"strip_seed{seed}.png"
            index["strips"].append({"file": name, "steps": strip([c for c, _ in row], out_dir / name)})
    finally:
        camera.close()
    n = sum(c["frames"] for c in index["clips"])
    index["ms_per_frame"] = round(1e3 * sum(c["render_s"] for c in index["clips"]) / n, 1) if n else math.nan
    (out_dir / "index.json").write_text(jsonio.dumps(index, indent=1))
    return index
