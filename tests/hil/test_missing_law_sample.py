"""The slow law (SRS, once per major cycle) runs on the encoder sample of its substep. When
every encoder sample of that substep is missing (lost frames, answers late, or a substep an
overrun skipped and the node caught up), the observer predicts to the law's time and the
law runs on the prediction. On the last sample's state instead, 10 ms old, the law saw the
reference's 10 ms of travel as tracking error and held the wrong command for a whole major
cycle: one lost sample set put 13 mrad on joint 3 (9x its peak), one real-time overrun 10 mrad."""
from __future__ import annotations

import numpy as np
import pytest

from hdfra_rt.config.controller import load_controller_config
from hil.scenarios import get_scenario
from hil.transports.direct import run_direct

CIA = load_controller_config(None, {"bus.profile": "cia"})
H = 1e-3


def _lose_every_encoder_at(t_s: float) -> list[str]:
    return [f"drop:EncoderJ{j}@{t_s}s+1ms" for j in (1, 2, 3)]


@pytest.mark.parametrize("t_lost", [3.571, 4.501])
def test_a_law_substep_without_any_encoder_sample_costs_the_tracking_nothing(t_lost):
    # cia: the encoders answer the SYNC of substep 1 of each major cycle, the law's substep
    assert round(t_lost / H) % CIA.substeps == 1
    sc = get_scenario("paper-nominal")
    plain = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=6.0)
    lost = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=6.0, faults=_lose_every_encoder_at(t_lost))
    assert sum(f["affected"] for f in lost.summary["faults"]) == 3          # one frame of each encoder
    a, b = plain.summary["metrics"], lost.summary["metrics"]
    for j in range(3):
        assert b["rmse_ss_rad"][j] <= 1.1 * a["rmse_ss_rad"][j], (j, a["rmse_ss_rad"], b["rmse_ss_rad"])
        assert b["max_abs_error_ss_rad"][j] <= 1.5 * a["max_abs_error_ss_rad"][j], \
            (j, a["max_abs_error_ss_rad"], b["max_abs_error_ss_rad"])
    # and the run is the plain one until the loss
    before = lost.t < t_lost
    assert np.array_equal(plain.current[before], lost.current[before])
