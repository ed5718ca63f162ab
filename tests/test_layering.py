"""The folder contract of the architecture: the runtime that ships to the industrial PC
(hdfra_rt) never imports the rig (hil) or the device models (firmware_model)."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = re.compile(r"^\s*(from|import)\s+(hil|firmware_model)(\.|\s|$)", re.M)


def test_hdfra_rt_does_not_import_hil_or_firmware_model():
    offenders = []
    for path in sorted((ROOT / "hdfra_rt").rglob("*")):
        if path.suffix in (".py", ".pyx", ".pxd") and FORBIDDEN.search(path.read_text(encoding="utf-8")):
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == [], offenders
