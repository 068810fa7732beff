"""Where a result came from: ``run.json`` beside what a command wrote (commit, command line, date, machine, time).

Results folders hold what backs a claim; this record makes each claim re-runnable: the exact command, the code
it ran (the git commit, and whether the tree had uncommitted changes) and the machine it ran on.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from rdmemory.results import write_json

RECORD = "run.json"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


# The libraries whose versions change results: a MuJoCo release can change what a scripted set-up does.
PACKAGES = ("mujoco", "mink", "torch", "numpy", "scipy")


def machine() -> dict:
    """The machine in a few fields: OS, CPU, cores, the GPU if torch sees one, and the versions that matter."""
    from importlib.metadata import PackageNotFoundError, version

    info = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version()}
    packages = {}
    for name in PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    info["packages"] = packages
    torch = sys.modules.get("torch")
    if torch is not None:
        info["torch"] = torch.__version__
        info["threads"] = torch.get_num_threads()
        if torch.cuda.is_available():
            info["gpu"] = torch.cuda.get_device_name(0)
    return info


def provenance(argv: list[str], seconds: float, program: str = "rdmemory") -> dict:
    """The record of one command: ``argv`` are its arguments after ``program`` (a benchmark script passes its own,
    e.g. ``python benchmarks/box_probe.py``)."""
    commit = _git("rev-parse", "HEAD")
    return {
        "command": " ".join([program, shlex.join(argv)]) if argv else program,
        "commit": commit or "unknown (not a git checkout)",
        "uncommitted_changes": bool(_git("status", "--porcelain", "--untracked-files=no")) if commit else None,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "seconds": round(seconds, 1),
    }


def write_provenance(out: str | Path, record: dict) -> Path:
    """``OUT/run.json``; where the command wrote a ``run.json`` of its own (``rdmemory run``'s summary), the record
    joins it under ``provenance``."""
    path = Path(out) / RECORD
    if path.exists():
        try:
            existing = json.loads(path.read_text())
        except json.JSONDecodeError:
            existing = None
        if isinstance(existing, dict) and "command" not in existing:
            existing["provenance"] = record
            record = existing
    write_json(path, record)
    return path


def write_benchmark(out: str | Path, name: str, markdown: str, started: float, data=None, script: str = "") -> Path:
    """What ``benchmarks/SCRIPT.py`` (``script``, by default ``name``) wrote with ``--out``: ``OUT/NAME.md``
    (``markdown``), ``OUT/NAME.json`` where ``data`` is given, and ``OUT/run.json`` with the script's command line
    and the seconds since ``started`` (a ``time.perf_counter()``). Returns OUT, created if it is not there."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text(markdown if markdown.endswith("\n") else markdown + "\n")
    if data is not None:
        write_json(out / f"{name}.json", data)
    write_provenance(out, provenance(sys.argv[1:], time.perf_counter() - started,
                                     program=f"python benchmarks/{script or name}.py"))
    return out
