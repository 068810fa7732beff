"""How far short of its stroke's start a push's hand stops, on the scripted test episodes.

    .venv/bin/python benchmarks/push_reach.py --episodes 60 --splits test-objects

Runs ``benchmarks/skill_reliability.py`` with the push's reach check off (the hand's distance from the stroke's
start is recorded instead of judged), then prints the distances' quantiles and how many pass 2, 4, 6, 8 cm. This
is how ``skills.PUSH_REACH_TOLERANCE`` was chosen.
"""

from __future__ import annotations

import inspect
import runpy
import sys
from pathlib import Path

import numpy as np

import rdmemory  # noqa: F401  (sets the headless GL backend)
import rdmemory.sim.skills as skills

errors: list[float] = []
_move = skills.Controller.move


def _recording_move(self, target, rot, step=1.0, tolerance=None, slowdown=1.0):
    if inspect.stack()[1].function != "push" or tolerance is None:
        return _move(self, target, rot, step, tolerance, slowdown)
    ok = _move(self, target, rot, step, None, slowdown)
    errors.append(float(np.linalg.norm(self.site_pose()[0] - target)))
    return ok


if __name__ == "__main__":
    skills.Controller.move = _recording_move
    sys.argv = ["skill_reliability.py", *sys.argv[1:]]
    runpy.run_path(str(Path(__file__).with_name("skill_reliability.py")), run_name="__main__")
    e = np.array(errors)
    print(f"push start short by (m), {len(e)} pushes: median {np.median(e):.3f}, 90% {np.quantile(e, 0.9):.3f}, "
          f"max {e.max():.3f}; over 2/4/6/8 cm: {[int((e > t).sum()) for t in (0.02, 0.04, 0.06, 0.08)]}")
