"""Shipped checkpoints give the outputs stored in ``tests/fixtures/compat.safetensors`` on its fixed input.

Guards refactors of the model, memory and checkpoint code: a change that alters what a shipped model predicts
fails here. The fixture is rewritten only when a checkpoint is replaced (``tests/fixtures/make_compat.py``).
"""

import importlib.util
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from rdmemory.models.checkpoint import load_checkpoint

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
_spec = importlib.util.spec_from_file_location("make_compat", FIXTURES / "make_compat.py")
make_compat = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_compat)
STORED = load_file(str(FIXTURES / "compat.safetensors"))


def test_stored_input_is_the_fixed_batch():
    for key, value in make_compat.fixed_batch().items():
        assert torch.equal(STORED[f"input.{key}"], value), key


@pytest.mark.parametrize("name", sorted(make_compat.SHIPPED))
def test_shipped_checkpoint_matches_stored_outputs(name):
    model, _ = load_checkpoint(make_compat.ROOT / make_compat.SHIPPED[name])
    batch = {k.removeprefix("input."): v for k, v in STORED.items() if k.startswith("input.")}
    got = make_compat.outputs(model.eval(), batch)
    expected = {k.removeprefix(f"{name}."): v for k, v in STORED.items() if k.startswith(f"{name}.")}
    assert set(got) == set(expected)
    for key, value in expected.items():
        if value.dtype == torch.bool:
            assert torch.equal(got[key], value), key
        else:
            torch.testing.assert_close(got[key], value, rtol=1e-4, atol=1e-5, msg=f"{name}: {key} changed")
