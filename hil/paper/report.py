"""Table 5 of the paper beside our figures, and plots like its Figures 5-9."""
from __future__ import annotations

import os

import numpy as np

# Table 5 of the paper (see ../shared/paper/TABLES.md). "RMSE" there is the paper's
# printed formula, a mean absolute error: compare it with our mae_ss_rad / mae_rad.
PAPER_TABLE5 = {
    "paper-nominal": {
        "cc":   {"rmse_x1e4": [1.23, 1.26, 0.63], "iater_x1e3": [1.339, 1.074, 0.408], "iaocd_x1e5": [29.225, 13.323, 3.200]},
        "adrc": {"rmse_x1e4": [20.20, 31.52, 15.67], "iater_x1e3": [32.274, 26.029, 9.810], "iaocd_x1e5": [29.228, 13.340, 3.202]},
        "pid":  {"rmse_x1e4": [158.94, 94.43, 28.45], "iater_x1e3": [292.149, 144.915, 39.368], "iaocd_x1e5": [29.218, 14.483, 4.186]},
    },
    "paper-disturbed": {
        "cc":   {"rmse_x1e4": [1.33, 1.29, 0.64], "iater_x1e3": [5.451, 1.417, 51.380], "iaocd_x1e5": [36.561, 13.542, 3.972]},
        "adrc": {"rmse_x1e4": [25.26, 35.54, 19.35], "iater_x1e3": [1374.075, 137.547, 135.516], "iaocd_x1e5": [237.603, 26.401, 23.688]},
        "pid":  {"rmse_x1e4": [165.34, 101.46, 30.27], "iater_x1e3": [794.665, 171.167, 85.619], "iaocd_x1e5": [90.693, 16.044, 9.983]},
    },
}
PAPER_NOTE = ("paper 'RMSE' is its printed formula (a mean absolute error): compare with MAE; "
              "paper IATER/IAOCD units are those of its own model; ours are rad and A")


def paper_json() -> dict:
    return {"table5": PAPER_TABLE5, "note": PAPER_NOTE}


def _fmt3(values, scale):
    return " ".join(f"{v * scale:9.3f}" for v in values)


def format_table(runs: list[dict]) -> str:
    """Our metrics (t >= 1 s) with the paper's beside them."""
    lines = []
    head = (f"{'case':<16}{'ctrl':<6}{'RMSE_ss x1e-4 rad (J1 J2 J3)':<32}{'MAE_ss x1e-4':<32}"
            f"{'paper RMSE*':<32}{'IATER_ss x1e-3':<32}{'IAOCD_ss x1e-3 A':<32}")
    lines.append(head)
    lines.append("-" * len(head))
    for r in runs:
        m = r["metrics"]
        paper = PAPER_TABLE5.get(r["scenario"], {}).get(r["controller"])
        pap = " ".join(f"{v:9.3f}" for v in paper["rmse_x1e4"]) if paper else "-"
        lines.append(f"{r['scenario']:<16}{r['controller']:<6}{_fmt3(m['rmse_ss_rad'], 1e4):<32}"
                     f"{_fmt3(m['mae_ss_rad'], 1e4):<32}{pap:<32}{_fmt3(m['iater_ss'], 1e3):<32}"
                     f"{_fmt3(m['iaocd_ss'], 1e3):<32}")
    lines.append("* " + PAPER_NOTE)
    cc_obs = [r for r in runs if r["controller"] == "cc" and r.get("observer")]
    for r in cc_obs:
        ratio = r["observer"].get("disturbance_error_ratio")
        if ratio:
            lines.append(f"CC observer ({r['scenario']}): disturbance estimation error / RMS "
                         f"(t >= 1 s, {r['observer'].get('band_hz')} Hz band) = "
                         + " ".join(f"{x:.3f}" for x in ratio))
    return "\n".join(lines)


def check_bars(runs: list[dict]) -> list[tuple[str, bool, str]]:
    """The issue's pass/fail bars, evaluated on the runs (shown, never hidden)."""
    by = {(r["scenario"], r["controller"]): r["metrics"] for r in runs}
    out = []
    for scen in ("paper-nominal", "paper-disturbed"):
        cc = by.get((scen, "cc"))
        if not cc:
            continue
        ok = all(x <= 5e-4 for x in cc["rmse_ss_rad"])
        out.append((f"{scen}: CC rmse_ss <= 5e-4 rad on every joint", ok,
                    " ".join(f"{x:.2e}" for x in cc["rmse_ss_rad"])))
        for other in ("adrc", "pid"):
            o = by.get((scen, other))
            if not o:
                continue
            for key in ("rmse_ss_rad", "iater_ss"):
                ok = all(a < b for a, b in zip(cc[key], o[key]))
                out.append((f"{scen}: CC {key} < {other.upper()} on every joint", ok,
                            " ".join(f"{a:.2e}<{b:.2e}" for a, b in zip(cc[key], o[key]))))
    cc, pid = by.get(("paper-disturbed", "cc")), by.get(("paper-disturbed", "pid"))
    if cc and pid:
        ratios = [a / b for a, b in zip(cc["iaocd_ss"], pid["iaocd_ss"])]
        out.append(("paper-disturbed: CC iaocd_ss <= 60 % of PID on every joint", all(x <= 0.6 for x in ratios),
                    " ".join(f"{x:.2f}" for x in ratios)))
    for r in runs:
        if r["controller"] == "cc" and r.get("observer", {}).get("disturbance_error_ratio"):
            ratio = r["observer"]["disturbance_error_ratio"]
            out.append((f"{r['scenario']}: CC disturbance estimation error ratio <= 0.1", all(x <= 0.1 for x in ratio),
                        " ".join(f"{x:.3f}" for x in ratio)))
    return out


def format_bars(bars) -> str:
    return "\n".join(f"[{'PASS' if ok else 'FAIL'}] {name}: {detail}" for name, ok, detail in bars)


# ---------------------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"cc": "tab:red", "adrc": "tab:blue", "pid": "tab:green"}


def plot_results(results: dict, out_dir: str) -> list[str]:
    """results: {(scenario, controller): RunResult}. Writes figures like the paper's 5-9."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for scen in sorted({s for s, _ in results}):
        runs = {c: r for (s, c), r in results.items() if s == scen}
        # tracking + error (Figures 5 / 7)
        fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
        for j in range(3):
            any_r = next(iter(runs.values()))
            axes[j, 0].plot(any_r.t, any_r.gamma_d[:, j], "k--", lw=1.2, label="desired")
            for c, r in runs.items():
                axes[j, 0].plot(r.t, r.gamma[:, j], color=COLORS.get(c), lw=0.9, label=c.upper())
                # |error| on a log axis: CC, ADRC and PID differ by orders of magnitude
                axes[j, 1].semilogy(r.t, np.abs(r.gamma[:, j] - r.gamma_d[:, j]) + 1e-9, color=COLORS.get(c),
                                    lw=0.7, label=c.upper())
            axes[j, 0].set_ylabel(f"joint {j + 1} (rad)")
            axes[j, 1].set_ylabel(f"|error {j + 1}| (rad)")
            axes[j, 1].set_ylim(1e-7, 2.0)
            axes[j, 1].axhline(5e-4, color="grey", lw=0.6, ls=":")
        axes[0, 0].legend(loc="upper right", fontsize=8)
        axes[0, 1].legend(loc="upper right", fontsize=8)
        written.append(_save(plt, fig, axes[2], os.path.join(out_dir, f"tracking_{scen}.png"),
                             f"Tracking, {scen} (dotted: 5e-4 rad)"))
        # currents (Figures 6 / 8)
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for j in range(3):
            for c, r in runs.items():
                axes[j].plot(r.t, r.current[:, j] * 1e3, color=COLORS.get(c), lw=0.8, label=c.upper())
            axes[j].set_ylabel(f"I{j + 1} (mA)")
        axes[0].legend(fontsize=8)
        written.append(_save(plt, fig, [axes[2]], os.path.join(out_dir, f"currents_{scen}.png"),
                             f"Valve currents, {scen}"))
        # observer (Figure 9): CC's x3 estimate vs the plant's truth
        if "cc" in runs:
            from hdfra_rt.core.controllers import diag_slices

            from ..metrics import lowpass

            r = runs["cc"]
            sl = diag_slices()
            dt = r.t[1] - r.t[0]
            # both in the band the ratio compares (the raw truth and the raw estimate
            # carry the 49 Hz bending and the torque loop's ringing)
            est_lp = lowpass(r.diag[:, sl["x3_hat"]], dt, 5.0)
            law = r.diag[:, sl["x3_law"]]
            tru_lp = lowpass(r.x3_true, dt, 5.0)
            fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
            for j in range(3):
                axes[j].plot(r.t, tru_lp[:, j], "k", lw=1.0, label="truth")
                axes[j].plot(r.t, est_lp[:, j], color="tab:red", lw=0.8, label="BESO estimate")
                axes[j].plot(r.t, law[:, j], color="tab:blue", lw=0.6, alpha=0.6,
                             label="compensated by the SRS law (unfiltered)")
                axes[j].set_ylabel(f"x3,{j + 1} (rad/s^2)")
                axes[j].set_ylim(*_robust_limits([tru_lp[:, j], est_lp[:, j]], r.t))
            axes[0].legend(fontsize=8)
            written.append(_save(plt, fig, [axes[2]], os.path.join(out_dir, f"observer_{scen}.png"),
                                 f"SRS lumped disturbance: estimate vs truth (both in the 5 Hz band), {scen}"))
    return written


def _save(plt, fig, bottom_axes, path: str, title: str) -> str:
    """Time on the bottom row, the title, and the figure written to ``path`` and closed."""
    for ax in bottom_axes:
        ax.set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _robust_limits(series, t, settle=1.0):
    vals = np.concatenate([np.asarray(s)[t >= settle] for s in series])
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        return (-1, 1)
    lo, hi = np.percentile(vals, [0.5, 99.5])
    pad = 0.2 * (hi - lo + 1e-12)
    return (lo - pad, hi + pad)
