"""The timeline a person checks at a glance: thumbnails, phi, psi, tilt and speed, PIKs and the skills over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

THUMBNAILS = 6
SKILL_COLORS = {"approach": "#4C72B0", "scoop": "#DD8452", "retract": "#55A868", "transport": "#8172B3",
                "unscoop": "#C44E52", "grasp": "#937860", "guarded_move": "#DA8BC3", "visual_servoing": "#8C8C8C",
                "move_with_contact": "#CCB974", "move_to_contact": "#64B5CD"}
DPI = 110


def _thumbnails(ep, frames: list[int]) -> list[np.ndarray | None]:
    """RGB thumbnails of some frames of the episode, or None where the dataset has no camera."""
    key = next((k for k, v in ep.features.items() if v["dtype"] == "video"), None)
    if key is None:
        return [None] * len(frames)
    import warnings

    from lerobot.datasets.lerobot_dataset import (
        LeRobotDataset,  # a local root: whether the hub is tried is the CLI's
    )

    out = []
    with warnings.catch_warnings():  # torchvision's notice that its video API is deprecated, once per decode
        warnings.simplefilter("ignore", UserWarning)
        ds = LeRobotDataset("local/timeline", root=ep.root, episodes=[ep.episode], video_backend="pyav")
        for k in frames:
            img = ds[k][key]
            out.append((img.permute(1, 2, 0).numpy() * 255).astype(np.uint8))
    return out


def plot_timeline(path: Path, inference, ep, truth_frames: list[str] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = inference.features
    t = np.arange(f.n) / f.fps
    mids = [int((s.segment.start + s.segment.end) // 2) for s in inference.steps if s.segment is not None][:THUMBNAILS]
    try:
        thumbs = _thumbnails(ep, mids)
    except Exception:  # noqa: BLE001 - a plot without pictures is still a plot
        thumbs = [None] * len(mids)
    fig = plt.figure(figsize=(13, 8.5))
    grid = fig.add_gridspec(5, max(len(mids), 1), height_ratios=[1.5, 0.6, 0.8, 0.8, 0.5])
    for i, (k, img) in enumerate(zip(mids, thumbs)):
        ax = fig.add_subplot(grid[0, i])
        if img is not None:
            ax.imshow(img)
        ax.set_title(f"{inference.frame_labels()[k]} @ {k / f.fps:.2f} s", fontsize=9)
        ax.axis("off")
    ax_c = fig.add_subplot(grid[1, :])
    ax_c.step(t, f.phi + 1.2, where="post", label="phi (hand-tool)", color="k")
    ax_c.step(t, f.psi, where="post", label="psi (tool-object)", color="tab:red")
    ax_c.set_yticks([0.5, 1.7], ["psi", "phi"])
    ax_c.set_ylim(-0.2, 2.4)
    ax_c.legend(loc="upper right", fontsize=8)
    ax_t = fig.add_subplot(grid[2, :], sharex=ax_c)
    ax_t.plot(t, np.degrees(f.tilt), color="tab:purple")
    ax_t.set_ylabel("tool tilt (deg)")
    ax_s = fig.add_subplot(grid[3, :], sharex=ax_c)
    ax_s.plot(t, f.speed, color="tab:green")
    ax_s.set_ylabel("speed (m/s)")
    for ax in (ax_c, ax_t, ax_s):
        for kp in inference.keypoints:
            ax.axvline(kp.frame / f.fps, color="0.3", lw=1, ls="--")
            ax.axvline(kp.event_frame / f.fps, color="0.7", lw=0.8, ls=":")
    ax_seg = fig.add_subplot(grid[4, :], sharex=ax_c)
    rows = [("inferred", inference.frame_labels())] + ([("ground truth", truth_frames)] if truth_frames else [])
    for r, (name, labels) in enumerate(rows):
        start = 0
        for k in range(1, len(labels) + 1):
            if k == len(labels) or labels[k] != labels[start]:
                ax_seg.barh(r, (k - start) / f.fps, left=start / f.fps, color=SKILL_COLORS.get(labels[start], "0.8"))
                ax_seg.text((start + k) / 2 / f.fps, r, labels[start], ha="center", va="center", fontsize=8, color="w")
                start = k
    ax_seg.set_yticks(range(len(rows)), [n for n, _ in rows])
    ax_seg.set_xlabel("time (s)   dashed: PIK (segment boundary), dotted: the interaction change it was placed before")
    fig.suptitle("one-shot inference: contact features, PIKs and skills", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
