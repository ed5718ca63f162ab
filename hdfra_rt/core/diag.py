"""Layout of the flat diagnostics vector (the Diagnostics struct of controllers.pxd, field
by field): one definition for the compiled controllers and their pure-Python twin."""

DIAG_FIELDS = (
    ("t_s", 1), ("xd", 3), ("xd_dot", 3), ("xd_ddot", 3), ("gamma_hat", 3), ("gamma_dot_hat", 3),
    ("x3_hat", 3), ("x3_law", 3), ("nu", 3), ("s", 3), ("torque_ref_nm", 3), ("torque_meas_nm", 3),
    ("d1_hat", 3), ("current_a", 3), ("modal_hat", 2), ("modal_dot_hat", 2), ("torque_sfs_nm", 3),
)
DIAG_SIZE = sum(n for _, n in DIAG_FIELDS)


def diag_slices():
    """name -> slice into the flat diagnostics vector (see Controller.diag_into)."""
    out, i = {}, 0
    for name, n in DIAG_FIELDS:
        out[name] = slice(i, i + n)
        i += n
    return out
