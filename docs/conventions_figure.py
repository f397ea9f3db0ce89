"""Draw docs/conventions.png from vdinv's own camera frames (so the figure cannot drift from the code).

    python docs/conventions_figure.py
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vdinv.cameras import View, frame

NX, NY, P = 8, 6, 1.0
HEIGHTS = np.random.default_rng(3).uniform(0.3, 2.5, (NY, NX))


def main():
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for iy in range(NY):
        for ix in range(NX):
            ax.bar3d(ix * P, iy * P, 0, P, P, HEIGHTS[iy, ix], color="0.8", edgecolor="0.4", linewidth=0.3, shade=True)
    size = (NX * P, NY * P)
    for az, colour in ((0.0, "tab:green"), (90.0, "tab:red"), (180.0, "tab:blue")):
        f = frame(View(azimuth_deg=az, elevation_deg=40.0, extent_mm=10.0), size)
        eye = f.target - 9.0 * f.forward
        ax.quiver(*eye, *(6.0 * f.forward), color=colour, arrow_length_ratio=0.12, linewidth=2)
        ax.quiver(*eye, *(2.0 * f.right), color=colour, arrow_length_ratio=0.25, linestyle="dashed")
        ax.quiver(*eye, *(2.0 * f.up), color=colour, arrow_length_ratio=0.25, linestyle="dotted")
        ax.text(*(eye - 0.8 * f.forward), f"az {az:g}", color=colour)
    corner = np.array([-2.0, -2.0, 0.0])  # the axes drawn off the grid, where no bar hides them
    for vec, name in (((4, 0, 0), "x"), ((0, 4, 0), "y"), ((0, 0, 4), "z")):
        ax.quiver(*corner, *vec, color="k", arrow_length_ratio=0.15, linewidth=1.5)
        ax.text(*(corner + 1.15 * np.array(vec)), name, fontsize=12, fontweight="bold")
    ax.scatter([0], [0], [0], color="k", s=12)  # the grid's corner, the origin
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("World: bars on z = 0 from the origin (dot); views at elevation 40\n"
                 "solid: forward, dashed: image right, dotted: image up")
    ax.view_init(elev=28, azim=-62)
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.set_xlim(0, 4)
    ax2.set_ylim(3, 0)
    for r in range(3):
        for c in range(4):
            ax2.add_patch(plt.Rectangle((c, r), 1, 1, fill=False))
            ax2.plot(c + 0.5, r + 0.5, "k.")
            ax2.text(c + 0.55, r + 0.4, f"({r},{c})", fontsize=8)
    ax2.annotate("image right", (3.9, 3.3), (0.1, 3.3), annotation_clip=False, arrowprops={"arrowstyle": "->"})
    ax2.annotate("image up", (-0.3, 0.1), (-0.3, 2.9), annotation_clip=False, rotation=90,
                 arrowprops={"arrowstyle": "->"})
    ax2.set_title("Image: pixel (row, column), row 0 at the top;\nrays through pixel centres (dots)")
    ax2.set_xticks([])
    ax2.set_yticks([])
    fig.tight_layout()
    fig.savefig(Path(__file__).with_name("conventions.png"), dpi=110)


if __name__ == "__main__":
    main()
