"""Checkpoints: ``model.safetensors`` (weights) + ``model.json`` (model config and training record).

Never pickles. Loading checks that the weights match the config exactly and names any tensor at fault.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from rdmemory.models.config import ModelConfig
from rdmemory.models.relational import RelationalDynamics

WEIGHTS, CONFIG = "model.safetensors", "model.json"


@dataclass(frozen=True)
class ExportConfig:
    """What ``rdmemory export`` does: a checkpoint's weights and config alone, for shipping."""

    source: str  # run or checkpoint directory
    out: str  # directory to write model.safetensors and model.json into
    half: bool = True  # store float16 weights (half the size on disk)


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded as this model; the message names the file and tensor."""


def save_checkpoint(
    directory: str | Path, model: RelationalDynamics, record: dict | None = None, half: bool = False
) -> Path:
    """Write weights and config atomically into ``directory``; returns the directory.

    ``half`` stores float16 weights (half the size, for checkpoints committed to the repository); loading
    casts them back to float32.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    save_file(state, str(d / (WEIGHTS + ".tmp")))
    meta = {"model": json.loads(model.cfg.to_json()), "record": record or {}}
    (d / (CONFIG + ".tmp")).write_text(json.dumps(meta, indent=2))
    # safetensors creates its file owner-only (0600); give the weights the mode the umask gives the config.
    os.chmod(d / (WEIGHTS + ".tmp"), stat.S_IMODE((d / (CONFIG + ".tmp")).stat().st_mode))
    os.replace(d / (WEIGHTS + ".tmp"), d / WEIGHTS)
    os.replace(d / (CONFIG + ".tmp"), d / CONFIG)
    return d


def export_checkpoint(source: str, out: str | Path, half: bool = True) -> Path:
    """Weights and config of ``source`` (run or checkpoint dir) alone in ``out``: no optimizer state, the
    training record kept and the source named in it."""
    path = resolve_checkpoint(source)[1]
    model, record = load_checkpoint(path)
    return save_checkpoint(out, model, {**record, "exported_from": path, "float16": half}, half=half)


def resolve_checkpoint(spec: str) -> tuple[str, str]:
    """``NAME=PATH`` or ``PATH`` -> (name, checkpoint dir); a run directory resolves to its ``best/``."""
    name, _, path = spec.rpartition("=")
    p = Path(path)
    if (p / "best" / CONFIG).exists():
        p = p / "best"
    return name or Path(path).name, str(p)


def checkpoint_problem(directory: str | Path) -> str | None:
    """Why ``directory`` is not a checkpoint, in words that name it; None where it is one (its config exists).

    A relative path is read from the current directory; where it names nothing there but a checkpoint of this
    repository (``checkpoints/doom`` run from elsewhere), the message says where that one lies."""
    d = Path(directory)
    if (d / CONFIG).is_file():
        return None
    if not d.exists():
        repo = Path(__file__).resolve().parents[3]  # src/rdmemory/models/checkpoint.py -> the repository
        there = repo / d
        hint = (f" (relative to the current directory {Path.cwd()}; this repository's is {there})"
                if not d.is_absolute() and (there / CONFIG).is_file() else "")
        return f"{d}: no such directory{hint}"
    return f"{d}: not a checkpoint ({CONFIG} missing)"


def check_checkpoints(specs) -> None:
    """Raise ``ValueError`` naming the first ``NAME=PATH`` spec of ``specs`` that is not a checkpoint, and why; for
    the configs that take a list of them, before any expensive work."""
    for spec in specs:
        problem = checkpoint_problem(resolve_checkpoint(spec)[1])
        if problem:
            raise ValueError(f"checkpoints: {spec!r}: {problem}")


def read_record(directory: str | Path) -> dict:
    """The JSON side of a checkpoint: {"model": config, "record": training record}."""
    path = Path(directory) / CONFIG
    problem = checkpoint_problem(directory)
    if problem:
        raise CheckpointError(problem)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from exc


def load_checkpoint(directory: str | Path, map_location: str = "cpu") -> tuple[RelationalDynamics, dict]:
    """Rebuild the model of a checkpoint directory; returns (model in eval mode, training record)."""
    d = Path(directory)
    meta = read_record(d)
    try:
        cfg = ModelConfig.from_dict(meta["model"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{d / CONFIG}: bad model config ({exc})") from exc
    if not (d / WEIGHTS).exists():
        raise CheckpointError(f"{d}: {WEIGHTS} missing")
    try:
        state = load_file(str(d / WEIGHTS), device=map_location)
    except Exception as exc:  # safetensors raises its own error types for corrupt files
        raise CheckpointError(f"{d / WEIGHTS}: unreadable ({exc})") from exc
    try:
        model = RelationalDynamics(cfg)
    except (RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{d / CONFIG}: no model can be built from this config ({exc})") from exc
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise CheckpointError(f"{d / WEIGHTS}: does not match its config (missing {missing[:3]}, "
                              f"unexpected {extra[:3]})")
    for k, v in expected.items():
        if state[k].shape != v.shape:
            raise CheckpointError(f"{d / WEIGHTS}: tensor {k} has shape {tuple(state[k].shape)}, "
                                  f"the config needs {tuple(v.shape)}")
        if state[k].dtype != v.dtype and not (state[k].dtype == torch.float16 and v.is_floating_point()):
            raise CheckpointError(f"{d / WEIGHTS}: tensor {k} is {state[k].dtype}, the model needs {v.dtype}")
        if state[k].is_floating_point() and not torch.isfinite(state[k]).all():
            raise CheckpointError(f"{d / WEIGHTS}: tensor {k} holds NaN or infinite weights")
    model.load_state_dict(state)
    model.to(torch.device(map_location)).eval()
    return model, meta.get("record", {})
