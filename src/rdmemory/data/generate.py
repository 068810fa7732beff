"""Dataset generation: the paper's splits, seeded episodes, parallel workers, resume.

Episode ``i`` of a split is generated from ``SeedSequence([seed, i])`` alone, so the same seed
gives the same files whatever the worker count or the order in which workers finish. Each
episode is written atomically; re-running the same command skips the files already there.
Workers are local processes by default; ``backend="ray"`` runs the same tasks on a Ray cluster.
"""

from __future__ import annotations

import ast
import hashlib
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rdmemory.data.schema import Action, Episode
from rdmemory.data.storage import episode_path, write_episode
from rdmemory.sim import assets
from rdmemory.sim.camera import NOVEL_CAMERA, TRAIN_CAMERA, RGBDCamera, jittered
from rdmemory.sim.observation import KeyFrame, observe
from rdmemory.sim.scenarios import EpisodeConfig, episode_actions, sample_scene
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import World

# "train-carry" / "test-carry": episodes of the ``carry`` scenario, in which hidden objects move (extra
# training data; a test of the memories where they should matter most). "train-near": the ``near`` scenario's
# near misses (extra training data: where a placement or push stops making its relation hold). "train-contained":
# the ``contained`` scenario (extra training data: an object set down on one hidden in a moved pitcher, or beside).
# "train-pushed": the ``pushed`` scenario (extra training data: pushes of a pitcher that holds an object).
# "train-edge": the ``edge`` scenario (extra training data: pushes towards the table's edges, short of the
# boundary band, into it and past the edge).
SPLITS = ("train", "train-carry", "train-near", "train-contained", "train-pushed", "train-edge", "test-objects",
          "test-distractors", "test-carry")
BACKENDS = ("process", "ray")
_OCCLUSION_SCENARIOS = ("shelf", "container", "behind")


@dataclass(frozen=True)
class GenerateConfig:
    """What ``rdmemory generate`` does; the CLI flags are these fields."""

    # which scenes: train, train-carry, train-near, train-contained, train-pushed, train-edge, test-objects,
    # test-distractors, test-carry
    split: str = "train"
    episodes: int = 10  # episodes in the split; episodes already written are kept (a rerun resumes)
    workers: int = 1  # simulator processes; the same seed gives the same files whatever the count
    seed: int = 0  # episode i is drawn from (seed, i)
    out: str = "data/train"  # dataset directory
    backend: str = "process"  # process (local worker processes) or ray (a Ray cluster; the ray extra)

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")
        if not 1 <= self.episodes <= MAX_EPISODES:
            raise ValueError(f"episodes must be in [1, {MAX_EPISODES}], got {self.episodes}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")


MAX_EPISODES = 10_000_000  # per split: far more than any run makes, and a typo's extra digits fail at once


def episode_config(split: str, index: int, rng: np.random.Generator) -> EpisodeConfig:
    """The scenario, size and distractor count of episode ``index`` of ``split``."""
    if split == "train-carry":
        return EpisodeConfig("carry", int(rng.integers(3, 6)), 0, assets.TRAIN_SHAPES)
    if split == "train-near":
        # 4-6 segments: with the table, the shelf and the container, at least one object to place.
        return EpisodeConfig("near", int(rng.integers(4, 7)), 0, assets.TRAIN_SHAPES)
    if split == "train-contained":
        # 4-6 segments: with the table and the pitcher, at least the hidden object and the one set down on it.
        return EpisodeConfig("contained", int(rng.integers(4, 7)), 0, assets.TRAIN_SHAPES)
    if split == "train-pushed":
        # 3-5 segments, as in ``train``: the table, the pitcher, the hidden object and up to two more.
        return EpisodeConfig("pushed", int(rng.integers(3, 6)), 0, assets.TRAIN_SHAPES)
    if split == "train-edge":
        # 3-5 segments, as in ``train``: the table and 2-4 objects to push towards the edges and past them.
        return EpisodeConfig("edge", int(rng.integers(3, 6)), 0, assets.TRAIN_SHAPES)
    if split == "train":
        # No distractor actions in training, as in the paper; at most 5 segments.
        scenario = rng.choice(["random", "shelf", "container", "behind"], p=[0.4, 0.2, 0.2, 0.2])
        return EpisodeConfig(str(scenario), int(rng.integers(3, 6)), 0, assets.TRAIN_SHAPES)
    if split == "test-carry":
        return EpisodeConfig("carry", 4 + index % 2, 0, assets.TEST_SHAPES)
    scenario = _OCCLUSION_SCENARIOS[(index // 4) % 3]
    if split == "test-objects":
        return EpisodeConfig(scenario, 4 + index % 4, 0, assets.TEST_SHAPES)
    return EpisodeConfig(scenario, int(rng.integers(4, 6)), 1 + index % 3, assets.TEST_SHAPES)


def stack_frames(frames: list[KeyFrame]) -> dict[str, np.ndarray]:
    n = frames[0].n_segments
    pts, cols, offsets = [], [], np.zeros((len(frames), n + 1), dtype=np.int64)
    total = 0
    robot, robot_off = [], [0]
    for f, kf in enumerate(frames):
        for s in range(n):
            offsets[f, s] = total
            pts.append(kf.points[s])
            cols.append(kf.colors[s])
            total += kf.points[s].shape[0]
        offsets[f, n] = total
        robot.append(kf.robot_points)
        robot_off.append(robot_off[-1] + kf.robot_points.shape[0])
    return {
        "poses": np.stack([k.poses for k in frames]),
        "boxes": np.stack([k.boxes for k in frames]),
        "visible_pixels": np.stack([k.visible_pixels for k in frames]),
        "occluded": np.stack([k.occluded for k in frames]),
        "relations": np.stack([k.relations for k in frames]),
        "is_env": frames[0].is_env,
        "qpos": np.stack([k.qpos for k in frames]),
        "points": np.concatenate(pts).astype(np.float16),
        "colors": np.concatenate(cols),
        "point_offsets": offsets,
        "robot_points": np.concatenate(robot).astype(np.float16),
        "robot_offsets": np.asarray(robot_off, dtype=np.int64),
    }


def simulate_episode(split: str, seed: int, index: int) -> Episode:
    """Build the scene of episode ``index``, run its scripted skills, label every key frame."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    cfg = episode_config(split, index, rng)
    camera = jittered(TRAIN_CAMERA if split.startswith("train") else NOVEL_CAMERA, rng)
    scene = sample_scene(rng, cfg, camera)
    world = World(scene)
    world.settle(0.3)
    world.settle_still()  # the first key frame sees the scene at rest
    cam = RGBDCamera(world.model, camera)
    try:
        ctrl = Controller(world)
        frames = [observe(world, cam, rng)]
        actions: list[Action] = []
        for skill, name, params in episode_actions(rng, world, cfg):
            result = execute(ctrl, skill, name, params)
            world.settle(0.2)
            actions.append(
                Action(skill, scene.segment_names.index(name), params, result.success, result.status)
            )
            frames.append(observe(world, cam, rng))
    finally:
        cam.close()
    return Episode(
        split=split, index=index, seed=seed, scenario=cfg.scenario, distractors=cfg.distractors,
        scene=scene.to_dict(), segment_names=scene.segment_names, actions=actions,
        **stack_frames(frames),
    )


def generate_one(split: str, seed: int, index: int, out: str) -> dict:
    """Worker task: simulate and write episode ``index``; returns a small summary."""
    t0 = time.perf_counter()
    ep = simulate_episode(split, seed, index)
    write_episode(episode_path(out, index), ep)
    return {
        "index": index,
        "skills": len(ep.actions),
        "succeeded": int(sum(a.success for a in ep.actions)),
        "seconds": time.perf_counter() - t0,
    }


def code_text(source: str) -> str:
    """What of a Python module's source decides what it does: its syntax tree without comments (the parser drops
    them) and without docstrings, so that editing either leaves a dataset's fingerprint as it was."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def generator_fingerprint() -> str:
    """A hash of the code that decides what an episode holds (the simulator, its scenarios and skills, this
    module, the shared vocabulary), comments and docstrings left out (``code_text``). A dataset resumed by other
    code would mix episodes of two scenario mixes or simulators under one name, so ``prepare_output`` refuses
    it."""
    root = Path(__file__).resolve().parents[1]
    files = sorted((root / "sim").rglob("*.py")) + [root / "data" / "generate.py", root / "vocabulary.py"]
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + code_text(f.read_text()).encode() + b"\0")
    return h.hexdigest()[:16]


def _manifest(cfg: GenerateConfig) -> dict:
    from rdmemory.data.schema import SCHEMA_VERSION

    return {"schema_version": SCHEMA_VERSION, "split": cfg.split, "seed": cfg.seed,
            "generator": generator_fingerprint()}


def prepare_output(cfg: GenerateConfig) -> list[int]:
    """Create ``cfg.out`` (or check it holds the same split and seed); the indices still to do."""
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a dataset directory")
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / "dataset.json"
    want = _manifest(cfg)
    have = _read_manifest(manifest_path) if manifest_path.exists() else None
    if have is not None:
        for key in ("schema_version", "split", "seed"):
            if have.get(key) != want[key]:
                raise ValueError(
                    f"{manifest_path}: field {key!r} is {have.get(key)!r} but this command asks "
                    f"for {want[key]!r}; use another --out to keep both"
                )
        if have.get("generator") != want["generator"] and any(out.glob("ep_*.h5")):
            raise ValueError(
                f"{manifest_path}: its episodes were made by other simulator or scenario code (generator "
                f"{have.get('generator')!r}, this one {want['generator']!r}); resuming would mix the two. Use "
                f"another --out, or remove {out} to regenerate it")
    if have != want:
        manifest_path.write_text(json.dumps(want, indent=2) + "\n")
    remove_stale_temporaries(out)
    return [i for i in range(cfg.episodes) if not episode_path(out, i).exists()]


def _read_manifest(path: Path) -> dict:
    try:
        have = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable dataset manifest ({exc}); remove it or use another --out") from None
    if not isinstance(have, dict):
        raise ValueError(f"{path}: a dataset manifest is a JSON object, got {type(have).__name__}")
    return have


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Delete the half-written ``.ep_*.h5.<pid>.tmp`` files of writers that no longer run (a killed generate);
    a live writer's are kept. Returns what was removed."""
    removed = []
    for tmp in out.glob(".ep_*.tmp"):
        pid = tmp.name.rsplit(".", 2)[-2]
        try:
            os.kill(int(pid), 0)
            continue  # that writer is alive
        except (ValueError, ProcessLookupError):
            pass
        except PermissionError:
            continue  # alive, another user's
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def _init_worker() -> None:
    try:  # one thread per worker: two busy workers on two cores otherwise slow each other down
        import threadpoolctl

        threadpoolctl.threadpool_limits(1)
    except ImportError:
        pass


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """Worker processes for simulation or rendering, one thread each."""
    # "spawn": a forked child inherits the parent's GL context, and EGL then hangs.
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker)


def _run_process(cfg: GenerateConfig, todo: list[int]) -> Iterable[dict]:
    if cfg.workers == 1:
        for i in todo:
            yield generate_one(cfg.split, cfg.seed, i, cfg.out)
        return
    with spawn_pool(cfg.workers) as pool:
        futures = [pool.submit(generate_one, cfg.split, cfg.seed, i, cfg.out) for i in todo]
        for fut in as_completed(futures):
            yield fut.result()


def _run_ray(cfg: GenerateConfig, todo: list[int]) -> Iterable[dict]:
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("backend 'ray' needs Ray: pip install 'rdmemory[ray]'") from exc
    if not ray.is_initialized():
        if os.environ.get("RAY_ADDRESS"):  # an existing cluster: it decides the CPUs
            ray.init(log_to_driver=False)
        else:
            ray.init(num_cpus=cfg.workers, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1)(generate_one)
    pending = [task.remote(cfg.split, cfg.seed, i, str(Path(cfg.out).resolve())) for i in todo]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


def generate(cfg: GenerateConfig, progress: Callable[[dict], None] | None = None) -> dict:
    """Generate every missing episode of ``cfg``; returns totals."""
    todo = prepare_output(cfg)
    runner = _run_ray if cfg.backend == "ray" else _run_process
    totals = {"episodes": 0, "skills": 0, "succeeded": 0, "skipped": cfg.episodes - len(todo)}
    t0 = time.perf_counter()
    for summary in runner(cfg, todo):
        totals["episodes"] += 1
        totals["skills"] += summary["skills"]
        totals["succeeded"] += summary["succeeded"]
        if progress is not None:
            progress(summary)
    totals["seconds"] = time.perf_counter() - t0
    (Path(cfg.out) / "last_run.json").write_text(json.dumps({**asdict(cfg), **totals}, indent=2))
    return totals
