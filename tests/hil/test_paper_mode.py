"""`hdfra-hil table5 --plant paper --config paper`: the paper's scheme as printed on its own
model, by the paper's formulas over its window, beside Table 5; and the diagnosis of which
printed element fails (hil/paper/mode.py, hil/paper/diagnosis.py).

Short runs on a coarse integrator step: what is checked is the contract (rows, formulas,
bars, the refusal of bus transports) and the first finding (the printed TD cannot move),
not the 10 s figures of docs/control.md.
"""
from __future__ import annotations

import json

import pytest

from hil.cli import main
from hil.paper.mode import paper_bars, paper_row

COARSE = ["--set", "integrator.step_s=1e-5"]


@pytest.fixture(scope="module")
def paper_doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("t5p")
    path = out / "t5.json"
    rc = main(["table5", "--plant", "paper", "--config", "paper", "--duration", "1.2", "--no-diagnosis",
               "--no-progress", "--out", str(out), "--json", str(path), *COARSE])
    assert rc == 0
    return json.loads(path.read_text())


def test_six_cases_by_the_papers_formulas_beside_table5(paper_doc):
    mode = paper_doc["paper_mode"]
    assert [(r["scenario"], r["controller"]) for r in mode["rows"]] == [
        (s, c) for s in ("paper-nominal-rest", "paper-disturbed-rest") for c in ("cc", "adrc", "pid")]
    for row, run in zip(mode["rows"], paper_doc["runs"]):
        # the printed "RMSE" is the mean absolute error over the whole window
        assert row["paper_rmse_rad"] == run["metrics"]["mae_rad"]
        assert row["rmse_rad"] == run["metrics"]["rmse_rad"]
        assert row["iaocd_a"] == run["metrics"]["iaocd"]
        assert set(row["table5"]) == {"rmse_x1e4", "iater_x1e3", "iaocd_x1e5"}
        assert run["io"].startswith("ideal")
    assert "mean absolute error" in mode["formulas"]["paper_rmse"]


def test_the_printed_scheme_misses_the_goal_and_says_so(paper_doc):
    bars = {b["name"]: b for b in paper_doc["bars"]}
    goal = bars["paper-nominal-rest: CC paper_rmse_rad <= 0.0002 rad on every joint"]
    assert not goal["pass"]
    assert paper_doc["paper_mode"]["goal_met"] is False
    # as printed, CC's TD (delta = 0.0025 as fhan's r) never leaves the start: the arm
    # stays about where it started while cos 2t swings by 1 rad
    cc = paper_doc["paper_mode"]["rows"][0]
    assert cc["paper_rmse_rad"][0] > 0.3


def test_order_bars_need_a_real_difference():
    def row(ctl, v):
        return {"scenario": "paper-nominal-rest", "controller": ctl, "paper_rmse_rad": [v] * 3}

    tie = paper_bars([row("cc", 1.0), row("adrc", 1.0 + 1e-9), row("pid", 3.0)])
    assert [ok for _, ok, _ in tie] == [False, False, False]
    good = paper_bars([row("cc", 1e-4), row("adrc", 6e-4), row("pid", 1e-3)])
    assert [ok for _, ok, _ in good] == [True, True, True]


def test_paper_row_names_table5s_case():
    run = {"scenario": "paper-disturbed-rest", "controller": "pid",
           "metrics": {k: [1.0, 2.0, 3.0] for k in ("mae_rad", "rmse_rad", "iater", "iaocd")}}
    assert paper_row(run)["table5"]["rmse_x1e4"] == [165.34, 101.46, 30.27]


def test_bus_transports_refuse_the_paper_plant(capsys):
    rc = main(["run", "--plant", "paper", "--config", "paper", "--transport", "virtual", "--duration", "1.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("error: --plant paper runs over --transport direct only")


def test_diagnosis_finds_the_printed_td_first():
    from hil.paper.diagnosis import ELEMENTS, diagnose
    from hil.plant.params import load_plant_params

    diag = diagnose(load_plant_params("paper", {"integrator.step_s": 1e-5}), duration_s=1.2)
    assert [r["step"] for r in diag["rows"]] == ["printed"] + [e.name for e in ELEMENTS]
    first = diag["verdict"][0]
    assert (first["element"], first["controller"]) == ("td_speed", "cc")
    assert first["fails"] and first["factor"] > 10
    # the printed TD's own error is what its replacement removes
    assert max(first["td_error_rms_before_rad"]) > 10 * max(first["td_error_rms_after_rad"])


def test_model_info_describes_the_papers_oil_columns(tmp_path):
    path = tmp_path / "mi.json"
    assert main(["model-info", "--plant", "paper", "--json", str(path)]) == 0
    info = json.loads(path.read_text())
    assert info["hydraulic_model"] == "eq15"
    # joint 1's column over the 3.56 kg m^2 yaw inertia at home rings at ~20 kHz, barely damped
    assert 1.9e4 < info["oil_column_home"]["hz"][0] < 2.1e4
    assert info["oil_column_home"]["damping_ratio"][0] < 1e-5
    assert abs(info["velocity_gain_rad_s_per_a"] - 0.868) < 1e-3


def test_the_bus_plant_process_refuses_the_paper_plant(capsys):
    assert main(["plant", "--plant", "paper", "--bus", "virtual:x", "--mode", "lockstep"]) == 2
    assert "cannot be a bus plant" in capsys.readouterr().err
