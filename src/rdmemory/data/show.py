"""A picture of one episode: RGB key frames, the point cloud by segment, actions, changed relations.

RGB frames are not stored; they are re-rendered exactly from the stored scene and simulator
state (``qpos``) of each key frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from rdmemory.data.schema import Episode  # noqa: E402
from rdmemory.sim.camera import RGBDCamera  # noqa: E402
from rdmemory.sim.world import SceneSpec, World  # noqa: E402
from rdmemory.vocabulary import RELATIONS  # noqa: E402


@dataclass(frozen=True)
class ShowConfig:
    """What ``rdmemory show`` does: one episode of a dataset drawn to a PNG."""

    dir: str  # dataset directory
    episode: int = 0  # episode index
    out: str = "episode.png"  # the PNG to write (".png" is added to a name without it)

    def __post_init__(self) -> None:
        if self.episode < 0:
            raise ValueError(f"episode must be >= 0, got {self.episode}")


def render_frames(ep: Episode) -> list[np.ndarray]:
    """(H, W, 3) uint8 RGB of every key frame, re-rendered from the stored state."""
    scene = SceneSpec.from_dict(ep.scene)
    world = World(scene)
    cam = RGBDCamera(world.model, scene.camera)
    try:
        out = []
        for f in range(ep.n_frames):
            world.data.qpos[:] = ep.qpos[f]
            mujoco.mj_forward(world.model, world.data)
            out.append(cam.render(world.data, world.geom_segment).rgb.copy())
        return out
    finally:
        cam.close()


def changed_relations(ep: Episode, frame: int, limit: int = 8) -> list[str]:
    """Relations that flipped between ``frame - 1`` and ``frame``, as text."""
    before, after = ep.relations[frame - 1], ep.relations[frame]
    out = []
    for i, j, k in zip(*np.nonzero(before != after), strict=True):
        sign = "+" if after[i, j, k] else "-"
        out.append(f"{sign}{RELATIONS[k]}({ep.segment_names[i]}, {ep.segment_names[j]})")
    return out[:limit] + ([f"... {len(out) - limit} more"] if len(out) > limit else [])


def show_episode(ep: Episode, out: str | Path) -> Path:
    """Write a PNG: per key frame the RGB image, the segment-coloured cloud and the action."""
    frames = render_frames(ep)
    n = ep.n_frames
    fig = plt.figure(figsize=(3.2 * n, 7.2))
    cmap = plt.get_cmap("tab10")
    for f in range(n):
        ax = fig.add_subplot(3, n, f + 1)
        ax.imshow(frames[f])
        ax.set_axis_off()
        hidden = [ep.segment_names[s] for s in range(ep.n_segments) if ep.occluded[f, s]]
        ax.set_title(f"t={f}" + (f"\nhidden: {', '.join(hidden)}" if hidden else ""), fontsize=8)
        ax3 = fig.add_subplot(3, n, n + f + 1, projection="3d")
        for s in range(ep.n_segments):
            pts, _ = ep.segment_points(f, s)
            if len(pts):
                step = max(1, len(pts) // 400)
                ax3.scatter(
                    pts[::step, 0], pts[::step, 1], pts[::step, 2], s=1, color=cmap(s % 10),
                    label=ep.segment_names[s],
                )
        ax3.view_init(elev=40, azim=0)  # from the camera's side of the table
        ax3.set_xlim(-0.1, 0.9)
        ax3.set_ylim(-0.45, 0.45)
        ax3.set_zlim(-0.05, 0.3)
        ax3.tick_params(labelsize=5)
        if f == 0:
            ax3.legend(fontsize=5, loc="upper left", markerscale=4)
        axt = fig.add_subplot(3, n, 2 * n + f + 1)
        axt.set_axis_off()
        if f > 0:
            a = ep.actions[f - 1]
            params = ", ".join(f"{p:.2f}" for p in a.params)
            lines = [f"{a.skill}({ep.segment_names[a.segment]}, {params})", f"-> {a.status}"]
            lines += changed_relations(ep, f)
        else:
            lines = [f"{ep.split} #{ep.index}", f"scenario: {ep.scenario}", f"distractors: {ep.distractors}"]
        axt.text(0.0, 1.0, "\n".join(lines), va="top", fontsize=6, family="monospace")
    fig.tight_layout()
    out = Path(out)
    if out.suffix.lower() != ".png":  # matplotlib would add it; say the name it gets
        out = out.with_name(out.name + ".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
