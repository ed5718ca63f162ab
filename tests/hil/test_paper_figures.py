"""The paper-style figures (hil/paper/report.py): tracking and error (its Figures 5 / 7),
valve currents (6 / 8) and CC's disturbance estimate against the truth (9), per scenario."""
from hil.harness import run_case
from hil.paper.report import plot_results

PNG = b"\x89PNG\r\n\x1a\n"


def test_each_scenario_gets_its_tracking_currents_and_observer_figures(tmp_path):
    results = {("paper-nominal", c): run_case(c, "paper-nominal", transport="direct", duration_s=1.2)
               for c in ("cc", "pid")}
    written = plot_results(results, str(tmp_path))
    names = sorted(p.rsplit("/", 1)[1] for p in written)
    assert names == ["currents_paper-nominal.png", "observer_paper-nominal.png", "tracking_paper-nominal.png"]
    for p in written:
        assert (tmp_path / p.rsplit("/", 1)[1]).read_bytes()[:8] == PNG


def test_without_cc_there_is_no_observer_figure(tmp_path):
    results = {("paper-nominal", "pid"): run_case("pid", "paper-nominal", transport="direct", duration_s=1.2)}
    names = sorted(p.rsplit("/", 1)[1] for p in plot_results(results, str(tmp_path)))
    assert names == ["currents_paper-nominal.png", "tracking_paper-nominal.png"]
