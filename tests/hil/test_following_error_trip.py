"""20 % random frame loss over the virtual bus: the joints' loops lose their grip and the
following-error rule puts the arm in the safe state, within its configured time of the
excursion beyond the window (docs/safety.md, "Following error"). The other side, no
trip on the paper's cases, the robustness cases and 5 % loss, is pinned by
tests/safety/test_supervisor_plant_trace.py and test_hil_faults.py and measured in
docs/safety.md."""
import pytest

from hil.harness import run_case


@pytest.mark.slow
def test_twenty_percent_random_loss_trips_on_the_following_error():
    res = run_case("cc", "paper-nominal", transport="virtual", duration_s=2.0, faults=["drop:0.2"], seed=0)
    safety = res.summary["safety"]
    first = safety["first"]
    assert safety["tripped"], safety["following_error"]
    assert first["cause"] == "following_error", first
    fe = safety["following_error"]
    j = int(first["target"][1]) - 1
    assert abs(first["value"]) > fe["window_rad"][j] == first["limit"]
    # tripped once the excursion had lasted the configured time, not later
    assert fe["time_s"][j] * 1e3 <= first["code"] <= fe["time_s"][j] * 1e3 + 1
    (fault,) = res.summary["faults"]
    assert fault["onset_s"] is not None and fault["detected_s"] == pytest.approx(first["t_s"])
