"""Skill executions per second (with labelled key frames) for 1 and 2 workers.

    .venv/bin/python benchmarks/generation_speed.py --episodes 24

Writes the numbers to stdout and to BENCHMARKS.md (section "Data generation").
"""

from __future__ import annotations

import argparse
import datetime
import platform
import tempfile
from pathlib import Path

import rdmemory  # noqa: F401  (sets the headless GL backend)
from rdmemory.data.generate import GenerateConfig, generate


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=24)
    parser.add_argument("--split", default="train")
    parser.add_argument("--out", default="BENCHMARKS.md")
    args = parser.parse_args()
    rows = []
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = GenerateConfig(args.split, args.episodes, workers, seed=123, out=tmp)
            t = generate(cfg)
            size = sum(p.stat().st_size for p in Path(tmp).glob("ep_*.h5"))
        rate = t["skills"] / t["seconds"]
        rows.append((workers, t["episodes"], t["skills"], t["succeeded"], t["seconds"], rate, size))
        print(f"workers={workers}: {t['skills']} skills in {t['seconds']:.1f} s = {rate:.2f}/s")
    date = datetime.date.today().isoformat()
    lines = [
        "## Data generation",
        "",
        f"`.venv/bin/python benchmarks/generation_speed.py --episodes {args.episodes} "
        f"--split {args.split}`, {date}, {platform.machine()} {platform.node()}, "
        "2 cores, CPU only (MuJoCo EGL software rendering, 480x360 key frames).",
        "",
        "| workers | episodes | skill executions | succeeded | seconds | skills/s | MB on disk |",
        "|---|---|---|---|---|---|---|",
    ]
    for w, e, s, ok, sec, rate, size in rows:
        lines.append(f"| {w} | {e} | {s} | {ok} | {sec:.1f} | {rate:.2f} | {size / 1e6:.2f} |")
    lines.append("")
    lines.append(f"Speed-up with 2 workers: {rows[1][5] / rows[0][5]:.2f}x (same run).")
    out = Path(args.out)
    text = out.read_text() if out.exists() else "# Benchmarks\n\n"
    if "## Data generation" in text:
        head, _, rest = text.partition("## Data generation")
        tail = rest.split("\n## ", 1)
        text = head + "\n".join(lines) + ("\n\n## " + tail[1] if len(tail) > 1 else "\n")
    else:
        text = text.rstrip() + "\n\n" + "\n".join(lines) + "\n"
    out.write_text(text)


if __name__ == "__main__":
    main()
