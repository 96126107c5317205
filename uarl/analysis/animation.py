"""A recorded training episode as a GIF (07's animations), written one draw per frame."""

from __future__ import annotations

import io
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from uarl.artifacts import atomic_path


def episode_animation(rec: dict, path, title: str, fps: int = 8) -> Path:
    """A recorded training episode as a GIF: camera view, and speed and g over time with the
    current frame and the collision marked. Written atomically."""
    n = len(rec["speed"])
    t = np.arange(n)
    fig = plt.figure(figsize=(7.5, 3.2))
    gs = fig.add_gridspec(2, 2, width_ratios=[1, 1.6])
    ax_img = fig.add_subplot(gs[:, 0])
    ax_v, ax_g = fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, 1])
    img = ax_img.imshow(np.transpose(rec["images"][0], (1, 2, 0)), interpolation="nearest")
    ax_img.axis("off")
    ax_v.plot(t, rec["speed"], color="tab:blue")
    ax_v.set_ylabel("speed (m/s)", fontsize=8)
    g = np.asarray(rec["g"], dtype=float)
    ax_g.plot(t, g, color="tab:purple")
    ax_g.set_ylabel("g", fontsize=8)
    ax_g.set_xlabel("step", fontsize=8)
    if rec.get("termination") == "collision":
        for ax in (ax_v, ax_g):
            ax.axvline(n - 1, color="red", lw=1.5, label="collision")
        ax_v.legend(fontsize=7, loc="upper left")
    cursors = [ax.axvline(0, color="k", alpha=0.5) for ax in (ax_v, ax_g)]
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()

    def update(i):
        img.set_data(np.transpose(rec["images"][i], (1, 2, 0)))
        for c in cursors:
            c.set_xdata([i, i])
        return [img, *cursors]

    path = Path(path)
    with atomic_path(path) as tmp:
        gif = tmp.with_suffix(".gif")
        _save_gif(fig, update, n, gif, fps)
        os.replace(gif, tmp)
    plt.close(fig)
    return path


def _save_gif(fig, update, n: int, gif: Path, fps: int) -> None:
    """``FuncAnimation(fig, update, frames=n).save(gif, writer=PillowWriter(fps=fps))``, frame for frame and
    byte for byte (tests/test_plots.py), drawing each frame once: matplotlib draws it twice (``draw_idle``
    after the update, then ``savefig``), which made the first study's eight animations 07's slowest cell."""
    import matplotlib as mpl
    from PIL import Image

    dpi = mpl.rcParams["savefig.dpi"]
    dpi = fig.dpi if dpi == "figure" else dpi
    w, h = fig.get_size_inches()
    size = int(w * dpi + 1e-8), int(h * dpi + 1e-8)
    update(0)  # FuncAnimation's initial draw
    frames = []
    for i in range(n):
        update(i)
        buf = io.BytesIO()
        fig.savefig(buf, format="rgba", dpi=dpi)
        im = Image.frombuffer("RGBA", size, buf.getbuffer(), "raw", "RGBA", 0, 1)
        frames.append(im if im.getextrema()[3][0] < 255 else im.convert("RGB"))
    frames[0].save(gif, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
