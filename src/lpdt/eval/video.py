"""Pictures of what the agent does: one short GIF per test task of a real evaluation episode.

``lpdt eval RUN --video DIR`` records, during the evaluation itself (first eval seed), the first
episode of every test task: MuJoCo and Meta-World families are rendered off-screen (``render_mode=
"rgb_array"``; MuJoCo needs a headless GL backend, ``MUJOCO_GL=egl`` or ``osmesa``, which the CLI sets
to ``egl`` when unset), Point-robot is drawn as its 2-D path towards the goal. Each file is named
``<family>_task<id>_<parameter>_return<R>.gif`` and its frames carry the task, the step and the
return so far. When no GL backend works, one line says which system package to install and the
evaluation runs on without videos.

Why by hand: Gymnasium's ``RecordVideo`` wrapper needs moviepy and ffmpeg and wraps one env per
episode; here only the recorded envs render, inside the batched rollout of :func:`run_batched`,
and Pillow (a matplotlib dependency) writes the GIF.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.envs.base import TaskFamily
from lpdt.utils import atomic_path

GL_HINT = ("off-screen MuJoCo rendering needs a GL backend: set MUJOCO_GL=egl (Debian/Ubuntu: apt-get install "
           "libegl1 libgl1) or MUJOCO_GL=osmesa (apt-get install libosmesa6)")
"""What to install when rendering fails."""


def task_tag(fam: TaskFamily, task: int) -> str:
    """A short file-name-safe description of a task's parameter, e.g. ``direction-1`` or ``velocity1.25``."""
    parts = []
    for k, v in fam.task_params(task).items():
        if isinstance(v, (list, tuple, np.ndarray)):
            v = "_".join(f"{float(x):.2f}" for x in np.ravel(v))
        elif isinstance(v, float):
            v = f"{v:.2f}"
        parts.append(f"{k}{v}")
    return "-".join(parts).replace(" ", "") or "task"


class EpisodeRecorder:
    """Records the frames of selected envs of one batched rollout and writes one GIF per env.

    ``run_batched`` makes the recorded envs with :meth:`env_kwargs` and calls :meth:`capture`
    after their reset and after every step while they are active.
    """

    def __init__(self, fam: TaskFamily, out_dir: str | Path, every: int = 2, size: tuple[int, int] = (240, 320),
                 fps: int = 25) -> None:
        self.fam, self.out_dir, self.every, self.size, self.fps = fam, Path(out_dir), max(1, every), size, fps
        self.drawn = fam.name == "point_robot"  # no renderer: the 2-D path is drawn
        self.envs: dict[int, int] = {}  # env index -> task
        self.frames: dict[int, list[np.ndarray]] = {}
        self.paths: dict[int, list[np.ndarray]] = {}  # Point-robot: the positions
        self.rewards: dict[int, list[float]] = {}
        self.returns: dict[int, float] = {}
        self.error: str | None = None
        self.written: list[Path] = []

    def select(self, tasks: Sequence[int], episodes: int) -> list[int]:
        """Record episode 0 of every task (env ``k * episodes``); returns the recorded env indices."""
        self.envs = {k * episodes: int(t) for k, t in enumerate(tasks)}
        self.frames = {i: [] for i in self.envs}
        self.paths = {i: [] for i in self.envs}
        self.rewards = {i: [] for i in self.envs}
        self.returns = {i: 0.0 for i in self.envs}
        return list(self.envs)

    def env_kwargs(self) -> dict[str, Any]:
        """Extra ``make_env`` arguments of a recorded env."""
        if self.drawn:
            return {}
        h, w = self.size
        if self.fam.name in ("cheetah_dir", "cheetah_vel", "ant_dir"):  # gymnasium's MujocoEnv: its frame size
            # the model's "track" camera follows the agent's centre of mass (it runs out of the free camera's view)
            return {"render_mode": "rgb_array", "width": w, "height": h, "camera_name": "track"}
        return {"render_mode": "rgb_array"}  # Meta-World: its own renderer's size

    def capture(self, i: int, env: Any, t: int, obs: np.ndarray, reward: float) -> None:
        """One step of recorded env ``i`` (``t`` = -1 after the reset)."""
        if self.error is not None:
            return
        self.returns[i] += float(reward)
        self.rewards[i].append(float(reward))
        if self.drawn:
            self.paths[i].append(np.asarray(obs, dtype=np.float64)[:2].copy())
            return
        if (t + 1) % self.every:
            return
        try:
            frame = env.render()
        except Exception as e:  # noqa: BLE001 - any GL failure: say what to install, evaluate on
            self.error = f"no video: rendering failed ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"\
                         f"; {GL_HINT}"
            return
        if frame is not None:
            self.frames[i].append(self._caption(np.asarray(frame), i, t + 1))

    def _caption(self, frame: np.ndarray, i: int, step: int) -> np.ndarray:
        from PIL import Image, ImageDraw

        img = Image.fromarray(frame.astype(np.uint8))
        ImageDraw.Draw(img).text((6, 4), f"{self.fam.name} task {self.envs[i]} ({task_tag(self.fam, self.envs[i])})  "
                                          f"step {step}  return {self.returns[i]:.1f}", fill=(255, 255, 255))
        return np.asarray(img)

    def _draw_path(self, i: int) -> list[np.ndarray]:
        """Point-robot: frames of the path growing from the origin towards the goal (a cross)."""
        from PIL import Image, ImageDraw

        h, w = self.size
        goal = np.asarray(self.fam.task_params(self.envs[i]).get("goal", [0.0, 0.0]), dtype=np.float64)
        pts = np.stack(self.paths[i])  # [T+1, 2]
        span = max(1.0, float(np.abs(np.vstack([pts, goal[None]])).max()) * 1.15)

        def px(p: np.ndarray) -> tuple[float, float]:
            return (w / 2 + p[0] / span * (min(h, w) / 2 - 10), h / 2 - p[1] / span * (min(h, w) / 2 - 10))

        frames = []
        rets = np.cumsum(self.rewards[i])  # the return after each recorded step (0 after the reset)
        for k in range(1, len(pts) + 1):
            ret = float(rets[k - 1])
            img = Image.new("RGB", (w, h), (255, 255, 255))
            d = ImageDraw.Draw(img)
            d.ellipse([px(np.zeros(2))[0] - 3, px(np.zeros(2))[1] - 3, px(np.zeros(2))[0] + 3,
                       px(np.zeros(2))[1] + 3], outline=(0, 0, 0))
            gx, gy = px(goal)
            d.line([gx - 6, gy - 6, gx + 6, gy + 6], fill=(200, 0, 0), width=2)
            d.line([gx - 6, gy + 6, gx + 6, gy - 6], fill=(200, 0, 0), width=2)
            if k > 1:
                d.line([px(p) for p in pts[:k]], fill=(0, 90, 200), width=2)
            d.text((6, 4), f"point_robot task {self.envs[i]}  step {k - 1}  return {ret:.2f}", fill=(0, 0, 0))
            frames.append(np.asarray(img))
        return frames

    def finish(self) -> list[Path]:
        """Write one GIF per recorded env (atomically); returns their paths (none after a rendering error)."""
        if self.error is not None:
            return []
        from PIL import Image

        self.out_dir.mkdir(parents=True, exist_ok=True)
        for i, task in self.envs.items():
            frames = self._draw_path(i) if self.drawn else self.frames[i]
            if not frames:
                continue
            fam = self.fam.name.replace("/", "-")
            name = f"{fam}_task{task}_{task_tag(self.fam, task)}_return{self.returns[i]:.1f}.gif"
            path = self.out_dir / name
            imgs = [Image.fromarray(f) for f in frames]
            with atomic_path(path) as tmp:
                imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:],
                             duration=max(20, int(1000 / self.fps)), loop=0)
            path.chmod(0o644)
            self.written.append(path)
        return self.written
