"""A sweep's plots (PNG, matplotlib Agg), from the results table and the summary:

    rmse_ss.png          RMSE_ss distribution per controller, one panel per joint (log scale)
    failure_rate.png     failure rate per controller, stacked by criterion
    sensitivity.png      Spearman rho of RMSE_ss with each parameter, per controller and joint
    rmse_vs_params.png   RMSE_ss against each parameter (rows) per joint (columns), by controller
"""
from __future__ import annotations

import os

import numpy as np

from .runner import CRITERIA, JOINTS

COLORS = {"cc": "tab:blue", "adrc": "tab:orange", "pid": "tab:green"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_sweep(df, spec, summary: dict, out_dir: str) -> list[str]:
    plt = _plt()
    folder = os.path.join(out_dir, "plots")
    os.makedirs(folder, exist_ok=True)
    controllers = [c for c in spec.controllers if (df["controller"] == c).any()]
    ok = df[df["status"] == "ok"]
    paths = []

    fig, axes = plt.subplots(1, 3, figsize=(12, 4), sharey=True)
    for j, ax in zip(JOINTS, axes):
        data = [ok.loc[ok["controller"] == c, f"rmse_ss_rad_{j}"].to_numpy(float) for c in controllers]
        ax.boxplot(data, whis=(5, 95), showfliers=True)
        ax.set_xticks(range(1, len(controllers) + 1), [c.upper() for c in controllers])
        ax.set_yscale("log")
        ax.set_title(f"joint {j[1]}: RMSE_ss (whiskers 5-95 %)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("RMSE_ss [rad]")
    paths.append(_save(fig, folder, "rmse_ss.png"))

    fig, ax = plt.subplots(figsize=(6, 4))
    bottom = np.zeros(len(controllers))
    for crit in CRITERIA:
        share = np.array([(df.loc[df["controller"] == c, "failure"] == crit).mean() for c in controllers])
        if share.any():
            ax.bar([c.upper() for c in controllers], share * 100, bottom=bottom * 100, label=crit)
            bottom += share
    ax.set_ylabel("cases failed [%] (first criterion)")
    ax.set_ylim(0, 100)
    ax.set_title(f"failure rate ({len(df) // max(1, len(controllers))} cases per controller)")
    if bottom.any():
        ax.legend()
    paths.append(_save(fig, folder, "failure_rate.png"))

    params = [p.name for p in spec.parameters]
    sens = summary.get("sensitivity") or {}
    if params and sens:
        cols = [(c, j) for c in controllers for j in JOINTS if c in sens]
        mat = np.array([[sens[c][p][j] if sens[c][p][j] is not None else np.nan for c, j in cols] for p in params])
        fig, ax = plt.subplots(figsize=(1.0 + 0.6 * len(cols), 1.2 + 0.45 * len(params)))
        im = ax.imshow(mat, cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
        ax.set_xticks(range(len(cols)), [f"{c.upper()} {j.upper()}" for c, j in cols], rotation=60)
        ax.set_yticks(range(len(params)), params)
        for (r, c), v in np.ndenumerate(mat):
            if np.isfinite(v):
                ax.text(c, r, f"{v:.2f}", ha="center", va="center", fontsize=7)
        fig.colorbar(im, ax=ax, label="Spearman rho (RMSE_ss, parameter)")
        ax.set_title("sensitivity of RMSE_ss")
        paths.append(_save(fig, folder, "sensitivity.png"))

        fig, axes = plt.subplots(len(params), 3, figsize=(11, 2.4 * len(params)), squeeze=False)
        for r, p in enumerate(params):
            for cidx, j in enumerate(JOINTS):
                ax = axes[r, cidx]
                for c in controllers:
                    g = ok[ok["controller"] == c]
                    ax.scatter(g[p], g[f"rmse_ss_rad_{j}"], s=8, alpha=0.7, color=COLORS.get(c), label=c.upper())
                ax.set_yscale("log")
                ax.set_xlabel(p)
                if cidx == 0:
                    ax.set_ylabel("RMSE_ss [rad]")
                if r == 0:
                    ax.set_title(f"joint {j[1]}")
                ax.grid(True, alpha=0.3)
        axes[0, 0].legend(fontsize=7)
        paths.append(_save(fig, folder, "rmse_vs_params.png"))
    return paths


def _save(fig, folder: str, name: str) -> str:
    path = os.path.join(folder, name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
