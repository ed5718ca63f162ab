"""A campaign's output folder: the plan, one Parquet file per finished case, the
consolidated table, and what makes a folder resumable.

    DIR/manifest.json        plan hash, failure rules, spec file, case count
    DIR/spec.toml            the spec as given
    DIR/plan.parquet         the input columns of every case
    DIR/cases/case_NNNNNN.parquet   one row, written (atomically) as the case finishes
    DIR/results.parquet      every finished row, sorted by case (pandas.read_parquet)

A case is finished when its file exists and its ``inputs_hash`` is the plan's: a
resumed sweep skips exactly those. A folder that holds another plan (other spec,
seed, rules) is refused rather than mixed.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from hdfra_rt.errors import UserError

CASE_DIR = "cases"


class ResultStore:
    def __init__(self, out_dir: str):
        self.dir = Path(out_dir)
        self.cases = self.dir / CASE_DIR

    # ------------------------------------------------------------------ setup
    def open(self, spec_text: str, spec_source: str, rows: list[dict], rules: dict, kind: str = "sweep") -> None:
        """Create the folder, or check that it holds this plan (then resume it)."""
        import pandas as pd

        plan_hash = hashlib.sha1("\n".join(r["inputs_hash"] for r in rows).encode()).hexdigest()
        manifest = {"kind": kind, "plan_hash": plan_hash, "cases": len(rows), "rules": rules,
                    "spec": str(spec_source)}
        path = self.dir / "manifest.json"
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                raise UserError(f"--out {self.dir}: unreadable manifest.json ({exc}); use another folder") from None
            if old.get("plan_hash") != plan_hash or old.get("rules") != rules or old.get("kind") != kind:
                raise UserError(f"--out {self.dir} holds another {old.get('kind', 'campaign')} "
                                f"(spec {old.get('spec')}, {old.get('cases')} cases): use another folder or delete it")
        try:
            self.cases.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"--out {self.dir}: cannot create: {exc.strerror}") from None
        _atomic_text(path, json.dumps(manifest, indent=2) + "\n")
        _atomic_text(self.dir / "spec.toml", spec_text)
        plan = pd.DataFrame(rows)
        tmp = self.dir / ".plan.parquet.tmp"
        plan.to_parquet(tmp, index=False)
        os.replace(tmp, self.dir / "plan.parquet")
        for stale in self.cases.glob(".*.tmp"):
            stale.unlink(missing_ok=True)

    # ------------------------------------------------------------------ cases
    def case_path(self, case: int) -> Path:
        return self.cases / f"case_{int(case):06d}.parquet"

    def finished(self, rows: list[dict]) -> set[int]:
        """Case ids of ``rows`` whose result file is there with the same inputs."""
        import pyarrow.parquet as pq

        done = set()
        for r in rows:
            p = self.case_path(r["case"])
            if not p.exists():
                continue
            try:
                h = pq.read_table(p, columns=["inputs_hash"]).column(0)[0].as_py()
            except Exception:  # noqa: BLE001 - a damaged file is a case to run again
                continue
            if h == r["inputs_hash"]:
                done.add(int(r["case"]))
        return done

    def write(self, row: dict) -> None:
        import pandas as pd

        p = self.case_path(row["case"])
        tmp = p.with_name(f".{p.name}.tmp")
        pd.DataFrame([row]).to_parquet(tmp, index=False)
        os.replace(tmp, p)

    def consolidate(self, cases: set[int] | None = None, name: str = "results.parquet"):
        """All finished rows (of ``cases`` if given) as one table, sorted by case, written
        to DIR/``name``; returns the DataFrame."""
        import pandas as pd

        files = sorted(self.cases.glob("case_*.parquet"))
        if cases is not None:
            files = [f for f in files if int(f.stem.split("_")[1]) in cases]
        frames = [pd.read_parquet(f) for f in files]
        df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
        if len(df):
            df = df.sort_values("case", kind="stable").reset_index(drop=True)
        tmp = self.dir / f".{name}.tmp"
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.dir / name)
        return df


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
