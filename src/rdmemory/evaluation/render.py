"""Pictures of a closed-loop run: a GIF with one frame per key frame, and a PNG strip of all key frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rdmemory.results import write_json

Frames = list[tuple[np.ndarray, str]]  # (RGB image, caption) per key frame


def write_run(summary: dict, frames: Frames, out: Path) -> None:
    """``run.json``, ``run.gif`` (one frame per key frame) and ``run.png`` (all key frames) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_pictures(frames, summary, out)
    write_json(out / "run.json", summary)


def write_pictures(frames: Frames, summary: dict, out: Path) -> None:
    """``run.gif`` and ``run.png`` of a run whose summary has ``goal``, ``reached``, ``steps``, ``scenario``,
    ``memory`` and ``tracker``."""
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = []
    for rgb, caption in frames:
        fig = plt.figure(figsize=(rgb.shape[1] / 100, rgb.shape[0] / 100 + 0.5), dpi=100)
        ax = fig.add_axes((0, 0, 1, rgb.shape[0] / (rgb.shape[0] + 50)))
        ax.imshow(rgb)
        ax.axis("off")
        fig.text(0.01, 0.97, caption, fontsize=9, va="top")
        fig.text(0.01, 0.93, f"goal: {summary['goal']}", fontsize=8, va="top", color="0.3")
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    imageio.mimsave(out / "run.gif", images, duration=1.2, loop=0)
    n = len(images)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.9), squeeze=False)
    for ax, (rgb, caption) in zip(axes[0], frames, strict=True):
        ax.imshow(rgb)
        ax.set_title(caption, fontsize=8)
        ax.axis("off")
    verdict = "reached" if summary["reached"] else "not reached"
    fig.suptitle(f"{summary['scenario']} ({summary['memory']}, {summary['tracker']} tracker): "
                 f"{summary['goal']} - {verdict} in {summary['steps']} step(s)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "run.png", dpi=100)
    plt.close(fig)
