"""hdfra_rt/io_types_py.py mirrors the freshness bits of io_types.pxd: the compiled codec's
exported values are the reference."""
from hdfra_rt import io_types_py as P
from hdfra_rt.can.codec import FRESH_BITS


def test_python_mirror_equals_the_compiled_bits():
    assert P.FRESH_ENCODERS == FRESH_BITS["encoders"]
    assert P.FRESH_PRESSURES == FRESH_BITS["pressures"]
    assert P.FRESH_STRAINS == FRESH_BITS["strains"]
    assert P.FRESH_VALVE_STATUS == FRESH_BITS["valve_status"]
    for j in range(3):
        assert P.FRESH_ENC_J1 << j == FRESH_BITS[f"enc_j{j + 1}"]
        assert P.FRESH_PRES_J1 << j == FRESH_BITS[f"pres_j{j + 1}"]
        assert P.FRESH_VALVE_J1 << j == FRESH_BITS[f"valve_j{j + 1}"]
    assert P.FRESH_STRAIN_L3 == FRESH_BITS["strain_l3"]
