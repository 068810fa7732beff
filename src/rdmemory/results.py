"""Result files as strict JSON: every writer of a ``*.json`` result goes through ``write_json``.

A metric without data (the F1 of a cell without pairs, a mean over no trials) is NaN in numpy; Python's
``json`` would write it as a bare ``NaN``, which strict parsers (``jq``, JavaScript, Rust's serde) reject. Here it
becomes ``null``; numpy scalars become plain numbers.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def strict_json(value):
    """``value`` with non-finite floats as None, numpy scalars and arrays as Python ones, tuples as lists."""
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path: str | Path, value) -> Path:
    """Write ``value`` to ``path`` as indented strict JSON (``strict_json``); returns the path."""
    path = Path(path)
    path.write_text(json.dumps(strict_json(value), indent=2, allow_nan=False) + "\n")
    return path
