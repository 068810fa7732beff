"""Does the current generator code still make a dataset's episodes? Re-simulates some and compares them with the files.

    .venv/bin/python benchmarks/data_identity.py data/train --episodes 0 1 2 ... [--renew]

A dataset's manifest names the generator code that made it (``generator``, a hash of the simulator and the
scenarios), and ``rdmemory generate`` refuses to resume a dataset made by other code. Code that only adds to the
generator (a new scenario for a new split) leaves every existing split's episodes as they were; this check shows
it: each named episode is simulated again from the manifest's split and seed and compared with its file (poses,
boxes, relations, points, occlusion, joint positions, the skills and their outcomes; float32 storage, so to
1e-6). With ``--renew``, and only when every episode compared is identical, the manifest is given the current code's
generator hash, so that the dataset resumes again.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from rdmemory.data.generate import generator_fingerprint, simulate_episode
from rdmemory.data.storage import episode_path, read_episode

ARRAYS = ("poses", "boxes", "relations", "points", "occluded", "qpos")


def same_episode(old, new) -> bool:
    if any(getattr(old, k).shape != getattr(new, k).shape for k in ARRAYS):
        return False
    if not all(np.allclose(getattr(old, k), getattr(new, k), atol=1e-6, rtol=0) for k in ARRAYS):
        return False
    outcome = [[(a.skill, a.segment, a.status) for a in ep.actions] for ep in (old, new)]
    params = [np.asarray([a.params for a in ep.actions], float) for ep in (old, new)]
    return outcome[0] == outcome[1] and params[0].shape == params[1].shape and np.allclose(*params, atol=1e-6)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data")
    parser.add_argument("--episodes", type=int, nargs="+", default=list(range(8)))
    parser.add_argument("--renew", action="store_true")
    args = parser.parse_args()
    manifest_path = Path(args.data) / "dataset.json"
    if not manifest_path.is_file():
        print(f"{args.data}: no dataset.json, not a generated dataset", file=sys.stderr)
        return 2
    manifest = json.loads(manifest_path.read_text())
    missing = [i for i in args.episodes if not episode_path(args.data, i).exists()]
    if missing:
        print(f"{args.data}: episodes {missing} are not there", file=sys.stderr)
        return 2
    current = generator_fingerprint()
    print(f"{args.data}: split {manifest['split']}, seed {manifest['seed']}, generator {manifest['generator']}; "
          f"the current code's {current}")
    results = []
    for i in args.episodes:
        old = read_episode(episode_path(args.data, i))
        results.append(same_episode(old, simulate_episode(manifest["split"], manifest["seed"], i)))
        print(f"  episode {i} ({old.scenario}): {'identical' if results[-1] else 'DIFFERENT'}", flush=True)
    print(f"{sum(results)}/{len(results)} identical")
    if args.renew and all(results) and manifest["generator"] != current:
        manifest["generator"] = current
        manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
        print(f"{manifest_path}: generator renewed to {current}")
    return 0 if all(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
