"""20 % random frame loss over the virtual bus: the joints' loops lose their grip and the
following-error rule puts the arm in the safe state, within its configured time of the
excursion beyond the window (docs/safety.md, "Following error"). The other side, no
trip on the paper's cases, the robustness cases and 5 % loss, is pinned by
tests/safety/test_supervisor_plant_trace.py and test_hil_faults.py and measured in
docs/safety.md.

With 20 % loss the frame timeouts may also fire (five encoder frames or seven pressure
frames lost in a row; more often on a loaded machine, where lockstep answers can miss
their substep), and whichever rule fires first trips. This test is about the
following-error rule, so it runs with the frame timeouts widened (every other rule and
the following error's window and time as shipped)."""
import pytest

import hdfra_rt.safety.config as safety_config
from hil.harness import run_case


@pytest.fixture
def timeouts_out_of_the_way(tmp_path, monkeypatch):
    text = safety_config.DEFAULT_SAFETY_FILE.read_text()
    for key in ("encoder", "pressure", "strain", "valve_status"):
        text = text.replace(f"\n{key}_lossy_s = ", f"\n{key}_lossy_s = 2.0  # was ")
    path = tmp_path / "safety.toml"
    path.write_text(text)
    monkeypatch.setattr(safety_config, "DEFAULT_SAFETY_FILE", path)
    assert safety_config.load_safety_config()["timeouts.pressure_lossy_s"] == 2.0


@pytest.mark.slow
def test_twenty_percent_random_loss_trips_on_the_following_error(timeouts_out_of_the_way):
    res = run_case("cc", "paper-nominal", transport="virtual", duration_s=2.0, faults=["drop:0.2"], seed=0)
    safety = res.summary["safety"]
    first = safety["first"]
    assert safety["tripped"], safety["following_error"]
    assert first["cause"] == "following_error", first
    fe = safety["following_error"]
    assert fe["window_rad"] == [0.5, 0.5, 0.15] and fe["time_s"] == [0.1, 0.1, 0.1]     # as shipped
    j = int(first["target"][1]) - 1
    assert abs(first["value"]) > fe["window_rad"][j] == first["limit"]
    # tripped once the excursion had lasted the configured time, not later
    assert fe["time_s"][j] * 1e3 <= first["code"] <= fe["time_s"][j] * 1e3 + 1
    (fault,) = res.summary["faults"]
    assert fault["onset_s"] is not None and fault["detected_s"] == pytest.approx(first["t_s"])
