"""`hdfra-hil sweep`: run every case of a spec on a Dask cluster, keep each result as it
arrives, then summarise.

    rows = plan(spec)                      # hil.campaigns.sampling: inputs of every case
    store.open(...)                        # new folder, or resume: finished cases skipped
    client.map(run_row, todo)              # one task per case (hil.campaigns.runner)
    for each finished future: store.write(row)      # nothing lost if the run stops here
    store.consolidate(); summary.json; plots

A worker that dies takes only its running case with it: the scheduler runs that case
again on another worker (``distributed``'s own retry, up to its allowed failures). A case
that keeps killing workers is reported as lost (not written), so a resumed sweep tries
it again. Ctrl-C stops submitting, keeps every finished case and writes the partial
summary.
"""
from __future__ import annotations

import time
from typing import Callable

from hdfra_rt.errors import UserError

from ..progress import Progress
from .cluster import describe, open_client
from .runner import rules_dict, run_row, warm_up
from .sampling import plan
from .store import ResultStore


def run_sweep(spec, out_dir: str, *, workers: int | None = None, scheduler: str | None = None,
              progress: bool = True, on_result: Callable[[dict, object], None] | None = None,
              plots: bool = True) -> dict:
    """Run (or resume) a sweep; returns the summary (also written to DIR/summary.json).
    ``on_result(row, client)`` is called after each finished case is written."""
    from . import plots as campaign_plots
    from . import report

    rows = plan(spec)
    rules = rules_dict(spec.failure)
    store = ResultStore(out_dir)
    store.open(spec.text, spec.source, rows, rules)
    run = execute(rows, rules, store, workers=workers, scheduler=scheduler, progress=progress,
                  on_result=on_result, label=f"sweep {spec.points} points x {len(spec.controllers)}")
    run["rules"] = rules
    df = store.consolidate()
    summary = report.summarise(df, spec, run)
    report.write_summary(summary, out_dir)
    if plots and len(df):
        summary["plots"] = campaign_plots.plot_sweep(df, spec, summary, out_dir)
        report.write_summary(summary, out_dir)
    if run["interrupted"]:
        raise KeyboardInterrupt
    return summary


def execute(rows: list[dict], rules: dict, store: ResultStore, *, workers=None, scheduler=None,
            progress: bool = True, on_result=None, label: str = "cases") -> dict:
    """Run the rows not finished in ``store``; the run's facts (counts, times, workers)."""
    from distributed import as_completed

    done = store.finished(rows)
    todo = [r for r in rows if int(r["case"]) not in done]
    facts = {"cases": len(rows), "skipped": len(done), "run": 0, "lost": [], "interrupted": False,
             "wall_s": 0.0, "cluster_start_s": 0.0, "run_wall_s": 0.0, "cases_per_s": None}
    t0 = time.perf_counter()
    if not todo:
        return facts
    bar = Progress(label, total=len(todo), enabled=progress)
    with open_client(workers, scheduler) as client:
        facts["cluster"] = describe(client)
        if scheduler is None and workers is not None and workers > 0:
            client.wait_for_workers(workers, timeout=120)
            facts["cluster"] = describe(client)
        client.run(warm_up)
        facts["cluster_start_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        keys = [f"hdfra-case-{r['case']}-{r['inputs_hash']}" for r in todo]
        futures = client.map(run_row, todo, rules=rules, key=keys)
        by_key = {f.key: r for f, r in zip(futures, todo)}
        failed = 0
        try:
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker and the like: the case is lost
                    facts["lost"].append({"case": int(by_key[fut.key]["case"]), "error": f"{type(exc).__name__}: {exc}"})
                    continue
                store.write(row)
                facts["run"] += 1
                failed += bool(row["failed"])
                elapsed = time.perf_counter() - t1
                bar.update(facts["run"] + len(facts["lost"]),
                           f"{facts['run'] / elapsed:.2f} cases/s, {failed} failed")
                if on_result is not None:
                    on_result(row, client)
        except KeyboardInterrupt:
            facts["interrupted"] = True
            client.cancel(futures)
        facts["run_wall_s"] = time.perf_counter() - t1
    bar.close(f"{facts['run']} cases in {facts['run_wall_s']:.1f} s")
    facts["wall_s"] = time.perf_counter() - t0
    if facts["run"]:
        facts["cases_per_s"] = facts["run"] / facts["run_wall_s"]
    if facts["lost"] and not facts["interrupted"]:
        import sys

        print(f"warning: {len(facts['lost'])} case(s) lost (their workers died); rerun the same command to "
              f"retry them: {[x['case'] for x in facts['lost'][:10]]}", file=sys.stderr)
    return facts


__all__ = ["run_sweep", "execute", "UserError"]
