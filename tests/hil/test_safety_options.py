"""A site's safety configuration reaches the supervisor: `--safety FILE` and
`--set safety.<key>=<value>` on `hdfra-hil run` / `table5` / `ablation`, `--safety FILE`
on `hdfra-rt run` (docs/safety.md, "Configuration"). The run JSON names the file."""
from __future__ import annotations

import json

from hdfra_rt.cli import main as rt_main
from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE
from hil.cli import main as hil_main

DELAYED = ["run", "--transport", "virtual", "--controller", "cc", "--duration", "2.2",
           "--fault", "delay:5ms@1.5s", "--no-progress"]


def _first_trip(path):
    summary = json.loads(path.read_text())
    return summary["safety"], summary["faults"][0]


def test_the_packaged_rule_trips_a_delayed_stream_on_its_second_late_frame(tmp_path):
    js = tmp_path / "r.json"
    assert hil_main(DELAYED + ["--json", str(js)]) == 0
    safety, fault = _first_trip(js)
    assert safety["first"]["cause"] == "late_frame" and safety["first"]["value"] == 2
    assert safety["warnings"]["late_frame"] >= 1
    assert safety["config"].endswith("safety.toml")
    assert fault["detected_s"] - fault["onset_s"] <= 0.030


def test_set_safety_key_reaches_the_supervisor(tmp_path):
    js = tmp_path / "r.json"
    assert hil_main(DELAYED + ["--set", "safety.sync_window.max_late=1", "--json", str(js)]) == 0
    safety, fault = _first_trip(js)
    assert safety["first"]["cause"] == "late_frame" and safety["first"]["value"] == 1
    assert "late_frame" not in safety["warnings"]          # the first late frame tripped
    assert "with --set safety.*" in safety["config"]
    assert fault["detected_s"] - fault["onset_s"] <= 0.010


def test_a_safety_file_replaces_the_packaged_one(tmp_path):
    site = tmp_path / "site_safety.toml"
    site.write_text("[sync_window]\nmax_late = 1\n")
    js = tmp_path / "r.json"
    assert hil_main(DELAYED + ["--safety", str(site), "--json", str(js)]) == 0
    safety, _fault = _first_trip(js)
    assert safety["first"]["value"] == 1 and safety["config"] == str(site)


def test_the_deployed_controller_checks_its_reference_against_the_site_limits(tmp_path, capsys):
    """`hdfra-rt run --safety FILE`: the worker's supervisor is built from the file (the
    paper's reference swings joint 1 to +-1 rad, beyond this site's 0.5 rad: refused
    before any device is waited for)."""
    site = tmp_path / "narrow.toml"
    site.write_text("[limits]\nposition_min_rad = [-0.5, -1.1, -0.8]\nposition_max_rad = [0.5, 1.1, 0.8]\n")
    rc = rt_main(["run", "--bus", "virtual:safety-opt", "--config", str(DEFAULT_CONTROLLER_FILE),
                  "--safety", str(site), "--duration", "1", "--boot-timeout", "0.5", "--progress", "off"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "limits.* of " + str(site) in err and "joint 1" in err, err
