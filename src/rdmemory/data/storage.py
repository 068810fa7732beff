"""Reading and writing episodes as HDF5 files, atomically, with schema checks.

Writes go to a temporary file in the same folder that is renamed into place only when complete,
so a process killed mid-write leaves no half episode under the final name (and the next run
re-does that episode). Reads check the schema version, every field's presence, dtype and shape,
and name the file and the field when something is wrong.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from rdmemory.data.schema import (
    ATTRS,
    FIELDS,
    SCHEMA_VERSION,
    Action,
    DatasetError,
    Episode,
    expected_shape,
)
from rdmemory.vocabulary import SKILL_PARAMS, SKILLS

EPISODE_GLOB = "ep_*.h5"
_CHUNKED = {"points", "colors", "robot_points"}


def episode_path(root: str | Path, index: int) -> Path:
    return Path(root) / f"ep_{index:06d}.h5"


def write_episode(path: str | Path, ep: Episode) -> None:
    """Write ``ep`` to ``path`` atomically (temporary file + rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    params = np.full((len(ep.actions), 3), np.nan, dtype=np.float32)
    for t, a in enumerate(ep.actions):
        params[t, : len(a.params)] = a.params
    arrays = {
        "poses": ep.poses, "boxes": ep.boxes, "visible_pixels": ep.visible_pixels,
        "occluded": ep.occluded, "relations": ep.relations, "is_env": ep.is_env,
        "qpos": ep.qpos, "points": ep.points, "colors": ep.colors,
        "point_offsets": ep.point_offsets, "robot_points": ep.robot_points,
        "robot_offsets": ep.robot_offsets,
        "action_skill": np.array([SKILLS.index(a.skill) for a in ep.actions], dtype=np.int8),
        "action_segment": np.array([a.segment for a in ep.actions], dtype=np.int16),
        "action_params": params,
        "action_success": np.array([a.success for a in ep.actions], dtype=bool),
    }
    try:
        with h5py.File(tmp, "w") as f:
            for name, (dtype, _) in FIELDS.items():
                arr = np.asarray(arrays[name], dtype=dtype)
                if name in _CHUNKED and arr.shape[0] > 0:
                    f.create_dataset(
                        name, data=arr, chunks=(min(arr.shape[0], 8192), 3),
                        compression="gzip", compression_opts=4, shuffle=True,
                    )
                else:
                    f.create_dataset(name, data=arr, compression="gzip" if arr.size > 64 else None)
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["split"] = ep.split
            f.attrs["episode_index"] = ep.index
            f.attrs["seed"] = ep.seed
            f.attrs["scenario"] = ep.scenario
            f.attrs["distractors"] = ep.distractors
            f.attrs["scene_json"] = json.dumps(ep.scene)
            f.attrs["segment_names_json"] = json.dumps(ep.segment_names)
            f.attrs["action_status_json"] = json.dumps([a.status for a in ep.actions])
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _read_raw(path: Path, f: h5py.File) -> tuple[dict[str, np.ndarray], dict]:
    """Every field and attribute of an open episode file, the schema version checked."""
    for attr in ATTRS:
        if attr not in f.attrs:
            raise DatasetError(f"{path}: missing attribute {attr!r}")
    try:
        version = int(f.attrs["schema_version"])
    except (TypeError, ValueError):
        raise DatasetError(f"{path}: attribute 'schema_version' is not a number") from None
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{path}: field 'schema_version' is {version}, this rdmemory reads version {SCHEMA_VERSION} "
            "(labels or simulation changed since; see CHANGELOG.md); regenerate the split with `rdmemory "
            "generate --config configs/data/SPLIT.toml` or `./scripts/reproduce.sh data`"
        )
    arrays: dict[str, np.ndarray] = {}
    for name in FIELDS:
        if name not in f:
            raise DatasetError(f"{path}: missing field {name!r}")
        try:
            arrays[name] = f[name][()]
        except (OSError, ValueError, KeyError) as exc:
            raise DatasetError(f"{path}: field {name!r} is corrupt or truncated ({exc})") from exc
    attrs = {k: f.attrs[k] for k in ATTRS}
    return arrays, attrs


def read_episode(path: str | Path) -> Episode:
    """Read and validate one episode file; raises :class:`DatasetError` naming file and field."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable HDF5 episode file ({exc})") from exc
    try:
        with f:
            arrays, attrs = _read_raw(path, f)
    except DatasetError:
        raise
    except (OSError, ValueError, KeyError, RuntimeError, TypeError) as exc:  # h5py on a damaged file
        raise DatasetError(f"{path}: corrupt or truncated HDF5 structure ({type(exc).__name__}: {exc})") from None
    dims = {
        "F": arrays["poses"].shape[0] if arrays["poses"].ndim == 3 else -1,
        "N": arrays["is_env"].shape[0],
        "P": arrays["points"].shape[0],
        "R": arrays["robot_points"].shape[0],
        "Q": arrays["qpos"].shape[-1],
    }
    dims["T"] = dims["F"] - 1
    for name, (dtype, spec) in FIELDS.items():
        want = expected_shape(spec, dims)
        if arrays[name].shape != want:
            raise DatasetError(
                f"{path}: field {name!r} has shape {arrays[name].shape}, expected {want}"
            )
        if arrays[name].dtype != np.dtype(dtype):
            raise DatasetError(f"{path}: field {name!r} has dtype {arrays[name].dtype}, expected {dtype}")
    offs = arrays["point_offsets"]
    if offs.size and (offs[-1, -1] != dims["P"] or np.any(np.diff(offs.reshape(-1)) < 0)):
        raise DatasetError(f"{path}: field 'point_offsets' does not index 'points' consistently")
    check_values(path, arrays, dims)
    try:
        scene = json.loads(attrs["scene_json"])
        names = json.loads(attrs["segment_names_json"])
        statuses = json.loads(attrs["action_status_json"])
    except (json.JSONDecodeError, TypeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: a JSON attribute is malformed ({exc})") from exc
    if len(names) != dims["N"]:
        raise DatasetError(f"{path}: field 'segment_names_json' has {len(names)} names, N={dims['N']}")
    if not isinstance(statuses, list) or len(statuses) != dims["T"] or not all(isinstance(x, str) for x in statuses):
        raise DatasetError(f"{path}: field 'action_status_json' must be a list of {dims['T']} status words")
    if not isinstance(scene, dict) or not isinstance(scene.get("objects"), list):
        raise DatasetError(f"{path}: field 'scene_json' is not a scene (a dict with a list of objects)")
    actions = []
    for t in range(dims["T"]):
        k = int(arrays["action_skill"][t])
        if not 0 <= k < len(SKILLS):
            raise DatasetError(f"{path}: field 'action_skill' has unknown skill id {k} at step {t}")
        p = arrays["action_params"][t]
        actions.append(
            Action(
                SKILLS[k], int(arrays["action_segment"][t]),
                tuple(float(x) for x in p[~np.isnan(p)]), bool(arrays["action_success"][t]),
                str(statuses[t]),
            )
        )
    try:
        index, seed, distractors = int(attrs["episode_index"]), int(attrs["seed"]), int(attrs["distractors"])
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: attribute 'episode_index', 'seed' or 'distractors' is not a number") from exc
    return Episode(
        split=str(attrs["split"]), index=index, seed=seed, scenario=str(attrs["scenario"]),
        distractors=distractors, scene=scene, segment_names=names, actions=actions,
        **{k: arrays[k] for k in FIELDS if not k.startswith("action_")},
    )


# Where stored values may lie: anything else is a corrupt or crafted file, not data (m, rad; world frame).
COORDINATE_LIMIT = 10.0  # m, any stored position or point
PUSH_LENGTH_LIMIT = 1.0  # m


def check_values(path: Path, arrays: dict[str, np.ndarray], dims: dict[str, int]) -> None:
    """Finite values in range and indices inside their arrays; DatasetError naming the file, field and step."""
    for name in ("poses", "boxes", "qpos", "points", "robot_points"):
        a = arrays[name]
        bad = ~np.isfinite(a) | (np.abs(a.astype(np.float64)) > (COORDINATE_LIMIT if name != "qpos" else 1e3))
        if bad.any():
            where = np.argwhere(bad)[0].tolist()
            raise DatasetError(f"{path}: field {name!r} holds a non-finite or out-of-range value "
                               f"({a[tuple(where)]!r} at index {where})")
    boxes = arrays["boxes"]
    if np.any(boxes[..., 0, :] > boxes[..., 1, :]):
        raise DatasetError(f"{path}: field 'boxes' has a box whose min exceeds its max")
    if np.any(arrays["visible_pixels"] < 0):
        raise DatasetError(f"{path}: field 'visible_pixels' holds a negative count")
    if np.any(np.diff(arrays["robot_offsets"]) < 0) or (arrays["robot_offsets"].size
                                                        and arrays["robot_offsets"][-1] != dims["R"]):
        raise DatasetError(f"{path}: field 'robot_offsets' does not index 'robot_points' consistently")
    for t in range(dims["T"]):
        seg = int(arrays["action_segment"][t])
        if not 0 <= seg < dims["N"]:
            raise DatasetError(f"{path}: field 'action_segment' is {seg} at step {t}, outside the {dims['N']} "
                               "segments")
        k, p = int(arrays["action_skill"][t]), arrays["action_params"][t].astype(np.float64)
        given = p[~np.isnan(p)]
        arity = SKILL_PARAMS.get(k)
        if arity is None:
            continue  # an unknown skill id: named when the actions are built below
        if np.isnan(p[: len(given)]).any() or len(given) not in arity or not np.isfinite(given).all():
            raise DatasetError(f"{path}: field 'action_params' at step {t} is {p.tolist()}, not the "
                               f"{' or '.join(map(str, arity))} finite numbers the skill takes")
        limit = (np.pi + 1e-3, PUSH_LENGTH_LIMIT) if k == 0 else (COORDINATE_LIMIT,) * 3
        if np.any(np.abs(given) > np.asarray(limit[: len(given)])):
            raise DatasetError(f"{path}: field 'action_params' at step {t} is {p.tolist()}, out of range")


def list_episodes(root: str | Path) -> list[Path]:
    """Episode files under ``root`` in index order (temporary files are skipped)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset directory")
    return sorted(root.glob(EPISODE_GLOB))


def dataset_split(root: str | Path) -> str:
    """The split a dataset directory holds, from its ``dataset.json``."""
    manifest = Path(root) / "dataset.json"
    if not manifest.exists():
        raise DatasetError(f"{root}: not a dataset directory (dataset.json missing)")
    try:
        return str(json.loads(manifest.read_text())["split"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, IndexError) as exc:
        raise DatasetError(f"{manifest}: no readable 'split' field ({exc})") from exc
