import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

import rdmemory  # noqa: E402,F401
from rdmemory.models.config import (
    ModelConfig,  # noqa: E402
    PointConvConfig,  # noqa: E402
)
from rdmemory.models.memory import prepare_points  # noqa: E402
from rdmemory.training.dataset import SequenceSample  # noqa: E402


def _tiny_config(memory: str = "doom") -> ModelConfig:
    """A model small enough for unit tests; same code path as the full one."""
    return ModelConfig(memory=memory, n_ids=8, point_dim=32, id_dim=32, width=64, heads=2, ff=64,
                       decoder_hidden=32,
                       pointconv=PointConvConfig(centres=(32, 16), neighbours=(8, 8), channels=(16, 16, 32)))


def _synthetic_sample(observed: np.ndarray, seed: int = 0) -> SequenceSample:
    """Segments as small clouds around moving centres; ``observed`` (F, N) decides visibility."""
    rng = np.random.default_rng(seed)
    f, n = observed.shape
    centres = rng.uniform(-0.3, 0.6, (n, 3)) + np.linspace(0, 0.1, f)[:, None, None]
    points = (centres[:, :, None, :] + rng.normal(0, 0.02, (f, n, 128, 3))) * observed[..., None, None]
    # FPS-ordered, as the dataset stores them.
    points = np.array([[prepare_points(p.astype(np.float16)) for p in frame] for frame in points])
    return SequenceSample(
        points=points.astype(np.float16), observed=observed.astype(bool), pose=centres.astype(np.float32),
        size=np.full((f, n, 3), 0.03, np.float32),
        relations=rng.random((f, n, n, 9)) < 0.3, env=np.arange(n) == 0,
        skill=rng.integers(0, 3, f - 1), actor=rng.integers(1, n, f - 1),
        theta=rng.normal(0, 0.1, (f - 1, 3)).astype(np.float32),
        success=np.ones(f - 1, bool), n_objects=n, distractors=0, index=seed)


@pytest.fixture
def hidden_sample() -> SequenceSample:
    """Segment 2 is seen at frame 0, hidden at frames 1-2 and reappears at frame 3."""
    obs = np.ones((4, 4), bool)
    obs[1:3, 2] = False
    return _synthetic_sample(obs)


@pytest.fixture
def tiny_config():
    return _tiny_config


@pytest.fixture
def tiny_checkpoint(tmp_path) -> str:
    """A saved untrained tiny DOOM (seeded): for the loops that load a checkpoint, not for what it predicts."""
    from rdmemory.models.checkpoint import save_checkpoint
    from rdmemory.models.relational import RelationalDynamics

    torch.manual_seed(0)
    return str(save_checkpoint(tmp_path / "ck", RelationalDynamics(_tiny_config("doom")).eval()))


@pytest.fixture
def synthetic_sample():
    return _synthetic_sample
