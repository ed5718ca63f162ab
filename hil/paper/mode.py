"""`hdfra-hil table5 --plant paper --config paper`: the paper's scheme as printed on the
paper's own model, measured the way section 5 measures it.

* The window is the paper's, 0-10 s, with the arm at rest on the reference at t = 0 (the
  scenarios paper-nominal-rest / paper-disturbed-rest): the paper's figures show errors of
  1e-4 rad from the start, which an arm 1 rad away from cos 0 cannot have.
* The metrics are the paper's formulas over the whole window: its "RMSE"
  (1/10) int |e| dt (a mean absolute error: `mae_rad`), IATER int |de/dt| dt (`iater`) and
  IAOCD int |dI/dt| dt (`iaocd`), with the true root mean square beside them (`rmse_rad`).
* The goal of issue 16 is checked as bars: CC's paper-RMSE <= 2e-4 rad on every joint,
  CC < ADRC < PID, ADRC >= 5 x CC. When a bar fails, hil.paper.diagnosis says which element
  of the printed scheme fails, how, and the measurement behind it.
"""
from __future__ import annotations

from .report import PAPER_TABLE5

PAPER_SCENARIOS = ("paper-nominal-rest", "paper-disturbed-rest")
PAPER_CASES = [(s, c) for s in PAPER_SCENARIOS for c in ("cc", "adrc", "pid")]
GOAL_RAD = 2e-4
ADRC_FACTOR = 5.0
ORDER_MARGIN = 0.01
# the paper's printed IAOCD header reads x1e-5; its values match the total variation of
# eq. 15's flow current in amperes (docs/control.md): both are shown
FORMULAS = {
    "paper_rmse": "(1/10) int_0^10 |gamma - gamma_d| dt (the printed 'RMSE': a mean absolute error) = mae_rad",
    "rmse": "sqrt((1/10) int_0^10 (gamma - gamma_d)^2 dt) = rmse_rad",
    "iater": "int_0^10 |d(gamma - gamma_d)/dt| dt = iater",
    "iaocd": "int_0^10 |dI/dt| dt (A) = iaocd",
}


def table5_key(scenario: str) -> str:
    """Table 5's row for one of our scenarios."""
    return "paper-disturbed" if scenario.startswith("paper-disturbed") else "paper-nominal"


def paper_row(summary: dict) -> dict:
    """The paper's metrics of one run (full window), beside Table 5's printed values."""
    m = summary["metrics"]
    return {
        "scenario": summary["scenario"],
        "controller": summary["controller"],
        "paper_rmse_rad": m["mae_rad"],
        "rmse_rad": m["rmse_rad"],
        "iater": m["iater"],
        "iaocd_a": m["iaocd"],
        "table5": PAPER_TABLE5[table5_key(summary["scenario"])][summary["controller"]],
    }


def _below(a: float, b: float) -> bool:
    """a is lower than b by at least ORDER_MARGIN (a tie to 1 % is not an order)."""
    return a < (1.0 - ORDER_MARGIN) * b


def paper_bars(rows: list[dict], key: str = "paper_rmse_rad") -> list[tuple[str, bool, str]]:
    """Issue 16's goal on the paper's plant, per scenario (shown, never hidden)."""
    by = {(r["scenario"], r["controller"]): r for r in rows}
    out = []
    for scen in PAPER_SCENARIOS:
        cc, adrc, pid = (by.get((scen, c)) for c in ("cc", "adrc", "pid"))
        if not cc:
            continue
        x = cc[key]
        out.append((f"{scen}: CC {key} <= {GOAL_RAD:g} rad on every joint", all(v <= GOAL_RAD for v in x),
                    " ".join(f"{v:.2e}" for v in x)))
        if adrc and pid:
            ok = all(_below(a, b) and _below(b, c) for a, b, c in zip(x, adrc[key], pid[key]))
            out.append((f"{scen}: CC < ADRC < PID ({key}, by >= 1 %) on every joint", ok,
                        " ".join(f"{a:.2e}<{b:.2e}<{c:.2e}" for a, b, c in zip(x, adrc[key], pid[key]))))
        if adrc:
            ratios = [b / a if a > 0 else float("inf") for a, b in zip(x, adrc[key])]
            out.append((f"{scen}: ADRC >= {ADRC_FACTOR:g} x CC ({key}) on every joint",
                        all(q >= ADRC_FACTOR for q in ratios), " ".join(f"{q:.2f}" for q in ratios)))
    return out


def _pair(ours, printed, scale):
    return "  ".join(f"{o * scale:8.3g} ({p:<7.5g})" for o, p in zip(ours, printed))


def format_paper_table(rows: list[dict]) -> str:
    """Our figures over 0-10 s by the paper's formulas, Table 5's in brackets."""
    lines = []
    for title, ours, printed, scale in (
            ("paper RMSE x1e-4 rad, ours (Table 5), J1 J2 J3", "paper_rmse_rad", "rmse_x1e4", 1e4),
            ("IATER x1e-3, ours (Table 5)", "iater", "iater_x1e3", 1e3),
            ("IAOCD, ours in A (Table 5 as printed, header 'x1e-5')", "iaocd_a", "iaocd_x1e5", 1.0)):
        lines.append(f"{'case':<22}{'ctrl':<6}{title}")
        for r in rows:
            lines.append(f"{r['scenario']:<22}{r['controller']:<6}{_pair(r[ours], r['table5'][printed], scale)}")
    lines.append(f"{'case':<22}{'ctrl':<6}true RMSE x1e-4 rad")
    for r in rows:
        lines.append(f"{r['scenario']:<22}{r['controller']:<6}" + "  ".join(f"{x * 1e4:8.3g}" for x in r["rmse_rad"]))
    lines.append("paper RMSE = " + FORMULAS["paper_rmse"] + "; window 0-10 s, arm at rest on the reference at t = 0")
    return "\n".join(lines)
