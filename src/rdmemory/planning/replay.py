"""``rdmemory replay``: tracking, object memory and planning on a recorded RGB-D sequence (a real camera's).

Each frame is unprojected with the recording's intrinsics and camera pose, cropped to the workspace box
and handed to the weights-free tracker together with the recorded action that led to it (the acted-on
object is the track nearest to the action's ``point``). The memory keeps every object the tracker has
seen; after each frame the model decodes the state, so objects out of view still get a position and
relations. With a goal (over track names ``t<ID>``, plus ``table`` and ``shelf``) a plan is made from the
last frame; nothing is executed. Writes a PNG per frame (tracks in view labelled; remembered ones drawn
where the model puts them), ``replay.json`` and ``replay.gif``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from rdmemory.data.recorded import Recording, read_recording
from rdmemory.data.rosbag import BagTopics, read_bag
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import ObjectMemory
from rdmemory.perception.tracking import SHELF_ID, TABLE_ID, GeometricTracker
from rdmemory.planning.agent import Agent, AgentConfig, executed_action
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.rerun_view import MemoryView, require_rerun
from rdmemory.results import write_json
from rdmemory.vocabulary import RELATIONS


@dataclass(frozen=True)
class ReplayConfig:
    """What ``rdmemory replay`` does; the CLI flags are these fields. ``workspace`` is the crop box in the
    robot base frame: x_min x_max y_min y_max z_min z_max (metres)."""

    sequence: str = "examples/sample_sequence"  # recording folder (camera.json, color/, depth/, actions.json)
    bag: str = ""  # a ROS 2 bag folder instead (MCAP or SQLite; data/rosbag.py says which topics)
    color_topic: str = BagTopics.color  # the bag's colour images
    depth_topic: str = BagTopics.depth  # the bag's depth images, aligned to colour
    camera_info_topic: str = BagTopics.camera_info  # the colour camera's CameraInfo
    joints_topic: str = BagTopics.joints  # the arm's JointState (frames with the arm at home are key frames)
    base_frame: str = BagTopics.base_frame  # the robot base's TF frame
    # The camera's pose in the base frame, 16 numbers row-major, where the bag has no TF to the camera
    camera_pose: tuple[float, ...] = ()
    model: str = "checkpoints/doom"  # checkpoint directory
    goal: str = ""  # a goal over track names t<ID>, table and shelf, planned from the last frame
    workspace: tuple[float, ...] = (0.0, 1.0, -0.7, 0.7, -0.05, 0.6)  # crop box, robot base frame (m)
    table_band: float = 0.004  # m around the table top counted as table points
    table_points: int = 2000  # table points kept per frame
    voxel: float = 0.003  # m, one point per voxel above the table
    max_points: int = 30000  # points kept above the table per frame
    seed: int = 0  # thinning and the planner's samples
    # The paper's memory by default: a recording's actions carry no outcome to follow.
    agent: AgentConfig = field(default_factory=lambda: AgentConfig(False, False, False))
    out: str = "out/replay"  # frame_*.png, replay.gif, replay.json
    # Also write a Rerun recording (.rrd) of the frames, the memory and the plan here (rdmemory[rerun])
    rerun: str = ""

    def __post_init__(self) -> None:
        if self.rerun:
            require_rerun()
        w = self.workspace
        if len(w) != 6 or not (w[0] < w[1] and w[2] < w[3] and w[4] < w[5]):
            raise ValueError(f"workspace must be x_min x_max y_min y_max z_min z_max with min < max, got {w}")
        if self.max_points < 100 or self.table_points < 100:
            raise ValueError(f"max_points and table_points must be >= 100, got {self.max_points}, "
                             f"{self.table_points}")
        if not 0 < self.voxel < 0.05:
            raise ValueError(f"voxel must be in (0, 0.05) m, got {self.voxel}")
        if self.camera_pose and len(self.camera_pose) != 16:
            raise ValueError(f"camera_pose must be 16 numbers (a 4x4 pose, row-major), got {len(self.camera_pose)}")
        if not 0 < self.table_band < 0.05:
            raise ValueError(f"table_band must be in (0, 0.05) m, got {self.table_band}")


def frame_cloud(rec: Recording, k: int, cfg: ReplayConfig, rng: np.random.Generator
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame k as (points (P, 3), colours (P, 3) uint8, RGB image) inside the workspace box.

    The point density is brought near the simulator's key frames, which the tracker was tuned on: the table
    top is thinned to ``table_points``, what lies below it (its front face, the floor) is dropped, and the
    rest keeps one point per ``voxel`` cube. Thinning everything alike instead starves small objects of
    points; not thinning lets the dense shelf board outvote the table in the plane fit.
    """
    rgb, depth = rec.frame(k)
    pts, pix = rec.camera.unproject(depth)
    w = cfg.workspace
    keep = ((pts[:, 0] > w[0]) & (pts[:, 0] < w[1]) & (pts[:, 1] > w[2]) & (pts[:, 1] < w[3])
            & (pts[:, 2] > w[4]) & (pts[:, 2] < w[5]))
    pts, pix = pts[keep], pix[keep]
    if len(pts) == 0:
        raise ValueError(f"{rec.color[k]}: no depth reading inside the workspace box {w}")
    hist, edges = np.histogram(pts[:, 2], bins=np.arange(w[4], w[5] + 0.004, 0.004))
    top = edges[np.argmax(hist)] + 0.002  # the most populated height: the table top
    on = np.flatnonzero(np.abs(pts[:, 2] - top) < cfg.table_band)
    above = np.flatnonzero(pts[:, 2] >= top + cfg.table_band)
    if len(on) > cfg.table_points:
        on = rng.choice(on, cfg.table_points, replace=False)
    _, first = np.unique(np.floor(pts[above] / cfg.voxel).astype(np.int64), axis=0, return_index=True)
    above = above[first]
    if len(above) > cfg.max_points:
        above = rng.choice(above, cfg.max_points, replace=False)
    sel = np.sort(np.concatenate([on, above]))
    return pts[sel], rgb.reshape(-1, 3)[pix[sel]], rgb


def _acted_track(tracker: GeometricTracker, point: np.ndarray) -> int:
    objects = {tid: tr for tid, tr in tracker.tracks.items() if tid not in (TABLE_ID, SHELF_ID)}
    if not objects:
        raise ValueError("an action before any object was tracked")
    return min(objects, key=lambda t: float(np.linalg.norm(objects[t].position - point)))


@torch.no_grad()
def decode_memory(model, memory: ObjectMemory, threshold: float = 0.5) -> dict:
    """Positions and true relations the model reads off the memory's state, keyed by track name."""
    ids = memory.in_state()
    slots = [memory.slot_of(t) for t in ids]
    out = model.decode(memory.carry.state[:, slots])  # (1, K, ...) over the objects in the state
    rel = torch.sigmoid(out["relations"][0]).numpy() > threshold  # (K, K, 9)
    names = [_name(t) for t in ids]
    facts = [f"{RELATIONS[r]}({names[i]}, {names[j]})" for i, j, r in zip(*np.nonzero(rel), strict=True) if i != j]
    return {"positions": {n: out["pose"][0, i].tolist() for i, n in enumerate(names)}, "relations": facts}


def _name(track_id: int) -> str:
    return {TABLE_ID: "table", SHELF_ID: "shelf"}.get(track_id, f"t{track_id}")


def replay(cfg: ReplayConfig, progress: bool = True) -> dict:
    """Run the recorded sequence through tracker and memory (and the planner with a goal)."""
    say = print if progress else (lambda *a, **k: None)
    if cfg.bag:
        topics = BagTopics(cfg.color_topic, cfg.depth_topic, cfg.camera_info_topic, cfg.joints_topic, cfg.base_frame)
        rec = read_bag(cfg.bag, topics, cfg.camera_pose)
    else:
        rec = read_recording(cfg.sequence)
    model, _ = load_checkpoint(resolve_checkpoint(cfg.model)[1])
    rng = np.random.default_rng(cfg.seed)
    tracker, agent = GeometricTracker(), Agent(model, cfg.agent)
    view = MemoryView(cfg.rerun, {TABLE_ID: "table", SHELF_ID: "shelf"}) if cfg.rerun else None
    if view is not None:
        c = rec.camera
        view.camera(np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1]]), c.width, c.height, c.T_base_camera)
    actions = {a.frame: a for a in rec.actions}
    frames, images = [], []
    for k in range(len(rec)):
        pts, cols, rgb = frame_cloud(rec, k, cfg, rng)
        fa, mem_action = None, None
        if k in actions:
            a = actions[k]
            tid = _acted_track(tracker, a.point)
            fa, mem_action = executed_action(a.skill, tid, a.params)
        seen = tracker.update(pts, cols, rec.joints[k], fa)
        segments = {ts.track_id: ts.segment.points for ts in seen}
        agent.perceive(segments, mem_action)
        memory = agent.memory
        decoded = decode_memory(model, memory)
        in_view = sorted(_name(ts.track_id) for ts in seen)
        hidden = sorted(_name(t) for t in memory.in_state() if _name(t) not in in_view)
        action_text = f"{a.skill}({_name(tid)})" if k in actions else ""
        frames.append({"frame": k, "action": action_text, "in_view": in_view, "remembered": hidden, **decoded})
        images.append(_draw(rgb, rec, seen, decoded, hidden, f"frame {k}" + (f" after {action_text}"
                                                                              if action_text else "")))
        say(f"frame {k}: {action_text or 'first frame'}; in view {in_view}; remembered {hidden or 'none'}")
        if view is not None:
            view.names.update({ts.track_id: _name(ts.track_id) for ts in seen})
            view.key_frame(f"frame {k}" + (f" after {action_text}" if action_text else ""), segments, agent)
    result = {"sequence": str(rec.root), "model": cfg.model, "frames": frames}
    if cfg.goal:
        names = {_name(t): t for t in memory.in_state()}
        movable = {t for t in memory.in_state() if t not in (TABLE_ID, SHELF_ID)}
        goal = parse_goal(cfg.goal, names, movable)
        plan = agent.plan(goal, movable)
        if view is not None:
            view.plan(plan, goal, segments, agent)
        result["plan"] = {"goal": cfg.goal, "steps": [str(s) for s in plan.steps],
                          "goal_probability": float(plan.goal_probability.min()), "seconds": plan.seconds}
        say(f"plan for {cfg.goal}: {' ; '.join(result['plan']['steps'])} "
            f"(p={result['plan']['goal_probability']:.2f}, {plan.seconds:.2f} s)")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    import imageio.v2 as imageio

    for k, img in enumerate(images):
        imageio.imwrite(out / f"frame_{k:03d}.png", img)
    imageio.mimsave(out / "replay.gif", images, duration=1.2, loop=0)
    write_json(out / "replay.json", result)
    if view is not None:
        view.close()
        say(f"wrote the Rerun recording {cfg.rerun} (open it with: rerun {cfg.rerun})")
    say(f"wrote {out}/replay.json, replay.gif and frame_*.png")
    return result


def _draw(rgb: np.ndarray, rec: Recording, seen, decoded: dict, hidden: list[str], title: str) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = rgb.shape[:2]
    scale = max(1.0, 480 / w)
    fig = plt.figure(figsize=(w * scale / 100, h * scale / 100 + 0.4), dpi=100)
    ax = fig.add_axes((0, 0, 1, h / (h + 40 / scale)))
    ax.imshow(rgb)
    ax.axis("off")
    for ts in seen:
        if ts.track_id in (TABLE_ID, SHELF_ID):
            continue
        uv = rec.camera.project(ts.segment.points.mean(0))
        if uv is not None:
            ax.text(*uv, _name(ts.track_id), color="white", fontsize=8, ha="center",
                    bbox={"facecolor": "black", "alpha": 0.6, "pad": 1})
    for n in hidden:
        uv = rec.camera.project(decoded["positions"][n])
        if uv is not None and n not in ("table", "shelf"):
            ax.plot(*uv, marker="o", markersize=14, markerfacecolor="none", markeredgecolor="orange", mew=2,
                    linestyle="none")
            ax.text(uv[0], uv[1] - 12, f"{n} (remembered)", color="orange", fontsize=8, ha="center")
    fig.text(0.01, 0.98, title, fontsize=9, va="top")
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
