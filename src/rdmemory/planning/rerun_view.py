"""A 3D view of what the agent sees and remembers, written as a Rerun recording (``--rerun FILE.rrd``).

Per key frame (timeline ``keyframe``):

- ``world/seen/<track>``: the tracked segments' points, one colour per track ID;
- ``world/remembered/<track>``: each object in the memory but not in view, where the memory puts it, drawn grey
  and labelled "not seen now": DOOM's moved cloud (``Carry.cloud``), or for the other memories a box at D_p's
  decoded centre with the extent of the object's last seen cloud (their latent carries no cloud);
- ``world/plan``: the next step of the plan as an arrow from the acted-on object to where the skill sends it;
- ``world/camera``: the camera's pose and pinhole, when given;
- ``log``: the key frame's caption, the executed skill, the plan and the probability the model gives each goal
  literal after it.

Open the file with the Rerun viewer (``rerun FILE.rrd``). Rerun is an optional extra: ``pip install
'rdmemory[rerun]'``; without it, asking for a recording fails before any work starts (:func:`require_rerun`).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from rdmemory.planning.agent import Agent
from rdmemory.planning.goals import Goal
from rdmemory.planning.planner import PlanResult

# One colour per track ID (tab10), so a track keeps its colour from frame to frame.
_PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                     [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], np.uint8)
REMEMBERED_COLOUR = (170, 170, 170, 140)  # grey, translucent: "not seen now"


def require_rerun():
    """The ``rerun`` module, or a RuntimeError that says how to install it."""
    try:
        import rerun
    except ImportError:
        raise RuntimeError("--rerun needs the Rerun SDK: pip install 'rdmemory[rerun]'") from None
    return rerun


def track_colour(track_id: int) -> np.ndarray:
    return _PALETTE[track_id % len(_PALETTE)]


class MemoryView:
    """Writes one Rerun recording to ``path``; call :meth:`key_frame` after each ``Agent.perceive`` and
    :meth:`plan` after each ``Agent.plan``. ``names``: track ID -> a name to label it with (default ``#ID``)."""

    def __init__(self, path: str | Path, names: dict[int, str] | None = None, app_id: str = "rdmemory") -> None:
        rr = require_rerun()
        self.rr, self.path, self.names = rr, Path(path), dict(names or {})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(app_id)
        self.rec.save(str(self.path))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # the robot base frame
        self.frame = -1
        self._shown: set[str] = set()
        self._drawn: dict[str, tuple] = {}  # the current key frame as (kind, data, colour, label), for preview()
        self._caption = ""

    def name(self, track_id: int) -> str:
        return self.names.get(track_id, f"#{track_id}")

    def camera(self, intrinsics: np.ndarray, width: int, height: int, world_from_camera: np.ndarray) -> None:
        """The camera: 3x3 pinhole ``intrinsics`` (pixels) and its 4x4 pose in the world, OpenCV axes (x right,
        y down, z forward). Logged for the current key frame (static before the first)."""
        rr = self.rr
        static = self.frame < 0
        t = np.asarray(world_from_camera, float)
        self.rec.log("world/camera", rr.Transform3D(translation=t[:3, 3], mat3x3=t[:3, :3]), static=static)
        self.rec.log("world/camera", rr.Pinhole(image_from_camera=np.asarray(intrinsics, float),
                                                resolution=[width, height],
                                                camera_xyz=rr.ViewCoordinates.RDF), static=static)

    def key_frame(self, caption: str, segments: dict[int, np.ndarray], agent: Agent) -> None:
        """One key frame: ``segments`` (track ID -> (m, 3) world points in view) as the agent just perceived
        them, and everything its memory holds that is not in view."""
        rr = self.rr
        self.frame += 1
        self.rec.set_time("keyframe", sequence=self.frame)
        for entity in self._shown:  # what the last key frame showed, gone unless logged again
            self.rec.log(entity, rr.Clear(recursive=False))
        self._shown, self._drawn = set(), {}
        self._caption = caption
        self.rec.log("log", rr.TextLog(f"key frame {self.frame}: {caption}"))
        for tid, pts in segments.items():
            if len(pts):
                self._log(f"world/seen/{self._path(tid)}", rr.Points3D(
                    np.asarray(pts, np.float32), colors=track_colour(tid), radii=0.002),
                    ("points", np.asarray(pts), track_colour(tid) / 255, self.name(tid)))
        memory = agent.memory
        if memory.carry is None:
            return
        with torch.no_grad():
            centres = agent.model.pose_decoder(memory.carry.state[0]).numpy()  # (S, 3)
        doom = agent.model.cfg.memory == "doom"
        for tid in memory.remembered(list(segments)):
            slot = memory.slot_of(tid)
            cloud = memory.carry.cloud[0, slot].numpy()  # (n, 3): DOOM's is moved by the memory, the others' not
            label = f"{self.name(tid)} (not seen now)"
            entity = f"world/remembered/{self._path(tid)}"
            has_cloud = bool(np.abs(cloud).sum() > 0)
            lo, hi = (cloud.min(0), cloud.max(0)) if has_cloud else (np.zeros(3), np.zeros(3))
            centre = centres[slot]
            if doom and has_cloud:
                self._log(entity, rr.Points3D(cloud, colors=REMEMBERED_COLOUR, radii=0.003),
                          ("points", cloud, np.array(REMEMBERED_COLOUR) / 255, None))
                centre = (lo + hi) / 2
            half = np.maximum((hi - lo) / 2, 0.01)
            self._log(f"{entity}/box", rr.Boxes3D(centers=[centre], half_sizes=[half], labels=[label],
                                                   colors=[REMEMBERED_COLOUR[:3]]),
                      ("box", (centre, half), np.array(REMEMBERED_COLOUR[:3]) / 255, label))

    def plan(self, plan: PlanResult, goal: Goal, segments: dict[int, np.ndarray], agent: Agent) -> None:
        """The plan made at the current key frame: its steps and per-literal predicted probability as text,
        its first step as an arrow."""
        rr = self.rr
        steps = " ; ".join(str(s) for s in plan.steps)
        odds = ", ".join(f"{lit}: {p:.2f}" for lit, p in zip(goal.literals, plan.goal_probability, strict=True))
        self.rec.log("log", rr.TextLog(f"plan: {steps} (predicted after it: {odds}; {plan.seconds:.2f} s)"))
        step = plan.steps[0]
        start = self._position(step.track_id, segments, agent)
        if start is None:
            return
        if step.skill == "push":
            end = start + step.params[1] * np.array([np.cos(step.params[0]), np.sin(step.params[0]), 0.0])
        else:
            end = np.array([step.params[0], step.params[1], start[2]])
        self._log("world/plan", rr.Arrows3D(origins=[start], vectors=[end - start], labels=[str(step)],
                                            colors=[track_colour(step.track_id)]),
                  ("arrow", (start, end), track_colour(step.track_id) / 255, f"next: {step.skill}"))

    def skill(self, text: str) -> None:
        """What was executed (and how it ended), logged at the current key frame."""
        self.rec.log("log", self.rr.TextLog(text))

    def close(self) -> None:
        """Finish the recording, and draw its last key frame beside it (``FILE.png``) for those without a
        viewer."""
        self.rec.flush()
        self.preview(self.path.with_suffix(".png"))

    def preview(self, png: str | Path) -> None:
        """The current key frame as the recording shows it, drawn in 3D with matplotlib: seen clouds in their
        track colours, remembered objects grey with their boxes, the plan's next step as an arrow."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(6.4, 4.8), dpi=100)
        ax = fig.add_subplot(projection="3d")
        for kind, data, colour, label in self._drawn.values():
            if kind == "points":
                pts = data[:: max(1, len(data) // 1500)]  # thinned: a few thousand points draw in a second
                faint = label in ("table", "shelf")  # the environment, behind what the memory is about
                ax.scatter(*pts.T, s=0.5 if faint else 3, color=colour, alpha=0.25 if faint else 1.0, label=label,
                           depthshade=False)
            elif kind == "box":
                c, h = data
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h + c
                for a in range(8):
                    for b in range(a + 1, 8):
                        if np.sum(np.abs(corners[a] - corners[b]) > 1e-9) == 1:  # an edge
                            ax.plot(*np.stack([corners[a], corners[b]]).T, color="dimgray", lw=1.2)
                ax.text(*(c + [0, 0, h[2] + 0.02]), label, color="dimgray", fontsize=7)
            else:
                (x0, y0, z0), (x1, y1, z1) = data
                ax.quiver(x0, y0, z0, x1 - x0, y1 - y0, z1 - z0, color=colour, lw=2, arrow_length_ratio=0.2)
                ax.text(x1, y1, z1 + 0.02, label, color=colour, fontsize=7)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.view_init(elev=35, azim=-160)  # from in front of the robot, as the camera looks
        ax.set_box_aspect(np.ptp(np.array(ax.get_w_lims()).reshape(3, 2), axis=1))  # metres alike on every axis
        ax.set_title(f"key frame {self.frame}: {self._caption}", fontsize=9)
        ax.legend(loc="upper left", fontsize=6, markerscale=6, ncols=2)
        fig.tight_layout()
        fig.savefig(png)
        plt.close(fig)

    def _log(self, entity: str, archetype, drawn: tuple | None = None) -> None:
        self.rec.log(entity, archetype)
        self._shown.add(entity)
        if drawn is not None:
            self._drawn[entity] = drawn

    def _path(self, track_id: int) -> str:
        return self.rr.escape_entity_path_part(self.name(track_id))

    def _position(self, track_id: int, segments: dict[int, np.ndarray], agent: Agent) -> np.ndarray | None:
        if track_id in segments and len(segments[track_id]):
            return np.asarray(segments[track_id], float).mean(0)
        if track_id in agent.memory.slots and agent.memory.carry is not None:
            with torch.no_grad():
                x = agent.memory.carry.state[0, agent.memory.slot_of(track_id)]
                return agent.model.pose_decoder(x).numpy().astype(float)
        return None


def recorded_entities(path: str | Path) -> dict[str, set[str]]:
    """Entity path -> the archetypes logged to it in the recording at ``path``, read back with the SDK's own
    ``rerun rrd print`` (a check that a file holds what it should, without a viewer)."""
    require_rerun()
    exe = Path(sys.executable).with_name("rerun")
    cmd = [str(exe) if exe.exists() else "rerun", "rrd", "print", str(path)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    found: dict[str, set[str]] = {}
    for entity, columns in re.findall(r" - (/\S+) - data columns: \[([^\]]*)\]", out):
        found.setdefault(entity, set()).update(c.split(":")[0] for c in columns.split())
    return found


def opencv_pose(position: np.ndarray, right: np.ndarray, up: np.ndarray) -> np.ndarray:
    """4x4 world-from-camera pose, OpenCV axes, of a camera at ``position`` whose image right and up point
    along the world vectors ``right`` and ``up``."""
    right, up = np.asarray(right, float), np.asarray(up, float)
    forward = np.cross(up, right)  # right-handed: x right, y down, z = x cross y forward
    t = np.eye(4)
    t[:3, :3] = np.stack([right, -up, forward], axis=1)
    t[:3, 3] = position
    return t
