"""Kernel search (paper Algorithm 1) in pictures: the kernel of Fig. 4, the LIFO recursion of Fig. 5, Fig. 6.

    python examples/kernel_search.py [output directory, default out/]

Writes ``kernel_search.png``: (a) the kernel inserted around a pair P_{n-1}, P_n
whose change in V exceeds eps -- node order encircled, the order of the
neighbour comparisons as plain numbers (Fig. 4); (b) a small search with three
levels (1x, 2x, 4x) explored node by node, last in first out (Fig. 5), on a
field with a stiff corner; (c) the ratio searched R_s against the ratio of
exceeding gradients R_g on random criterion fields (Fig. 6).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from palpate.diagrams.exploration.kernel import (
    COMPARISON_ORDER,
    KERNEL_OFFSETS,
    fig6_study,
    kernel_search,
    plot_kernel_search,
)

MM = 1e-3


def kernel_picture(ax):
    """Fig. 4 from the rules: the pair a = (-1, 0), b = (1, 0) (units of h), scan direction +x."""
    a, b = (-1, 0), (1, 0)
    nodes = [(al, be) for al, be in KERNEL_OFFSETS]  # d = +x, n = +y: position = (alpha, beta)
    explored = {a, b}
    comparisons = []
    for q in nodes:
        for dx, dy in COMPARISON_ORDER:
            other = (q[0] + dx, q[1] + dy)
            if other in explored:
                comparisons.append((other, q))
        explored.add(q)
    ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="tab:red", lw=3, alpha=0.5, zorder=1)
    for (p, q) in comparisons:
        ax.plot([p[0], q[0]], [p[1], q[1]], "-", color="0.75", lw=1, zorder=0)
    for k, (p, q) in enumerate(comparisons, 1):
        ax.text((p[0] + q[0]) / 2, (p[1] + q[1]) / 2, str(k), fontsize=8, ha="center", va="center",
                color="tab:gray", bbox=dict(fc="white", ec="none", pad=0.5))
    for name, p in (("$P_{n-1}$", a), ("$P_n$", b)):
        ax.scatter(*p, s=500, color="tab:blue", zorder=2)
        ax.text(p[0], p[1] - 0.32, name, ha="center", va="top", fontsize=10)
    for k, q in enumerate(nodes, 1):
        ax.scatter(*q, s=380, facecolor="white", edgecolor="tab:orange", lw=2, zorder=2)
        ax.text(*q, str(k), ha="center", va="center", fontsize=10, zorder=3)
    ax.annotate("", xy=(1.9, -1.55), xytext=(-1.9, -1.55), arrowprops=dict(arrowstyle="->"))
    ax.text(0, -1.7, "scan direction $P_{n-1} \\to P_n$ (d); n = d turned +90°", ha="center", va="top", fontsize=8)
    ax.set_xlim(-2, 2)
    ax.set_ylim(-2.1, 1.6)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("(a) kernel at half the step (Fig. 4): node order encircled,\ncomparison order plain", fontsize=10)
    return comparisons


def corner_field(x, y):
    """V = 2 in the corner x > 2.5 mm, y < 1.5 mm, 1 elsewhere (the Fig. 5 example of the tests)."""
    return 2.0 if (x > 2.5 * MM and y < 1.5 * MM) else 1.0


def main(out_dir="out"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.9))
    kernel_picture(axes[0])

    res = kernel_search(corner_field, (0.0, 4 * MM, 0.0, 4 * MM), 1 * MM, 4 * MM, eps=0.5)
    xs = np.arange(0.0, 4.0001, 0.02) * MM
    values = np.array([[corner_field(x, y) for x in xs] for y in xs])
    plot_kernel_search(res, axes[1], values=values, unit=MM, unit_label="mm",
                       title=f"(b) recursion 1x-2x-4x, last in first out (Fig. 5)\n"
                             f"{res.n_nodes} of {res.n_full} nodes, $R_s$ = {res.ratio_searched:.2f}; "
                             f"red: pairs with $|\\Delta V| > \\epsilon$")
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(0.02, 0.72))
    axes[1].set_xlim(-0.5, 4.5)
    axes[1].set_ylim(-0.5, 4.6)

    rows = fig6_study(seeds=(0, 1))
    for step_min in sorted({r.step_min for r in rows}):
        sel = [r for r in rows if r.step_min == step_min]
        axes[2].scatter([r.R_g for r in sel], [r.R_s for r in sel], s=12,
                        label=f"step_max = {sel[0].step_max / step_min:g} step_min")
    axes[2].plot([0, 1], [0, 1], ":", color="0.6", lw=1)
    axes[2].set_xlabel("$R_g$: full-resolution pairs with $|\\Delta V| > \\epsilon$")
    axes[2].set_ylabel("$R_s$: nodes palpated / full-resolution nodes")
    axes[2].set_xlim(0, 1)
    axes[2].set_ylim(0, 1.05)
    axes[2].grid(alpha=0.3)
    axes[2].legend(fontsize=8)
    axes[2].set_title("(c) random criterion fields, sweep of eps and step_min (Fig. 6)", fontsize=10)
    fig.tight_layout()
    path = out / "kernel_search.png"
    fig.savefig(path, dpi=120)
    order = ", ".join(f"{k + 1}:({i},{j})" for k, (i, j) in enumerate(res.lattice.tolist()))
    print(f"wrote {path}\nFig. 5 example, node: (i, j) in mm: {order}")
    return path, res, rows


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "out")
