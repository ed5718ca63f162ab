"""The accepted raw range of a DBC signal, as the tests compute it (independently of the codec)."""


def raw_range(sig):
    """Accepted raw range of a signal: bit range intersected with the DBC min/max."""
    import math

    if sig.is_signed:
        lo, hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        lo, hi = 0, (1 << sig.length) - 1
    s, o = sig.scale, sig.offset
    if sig.minimum is not None:
        lo = max(lo, math.ceil((sig.minimum - o) / s - 1e-6))
    if sig.maximum is not None:
        hi = min(hi, math.floor((sig.maximum - o) / s + 1e-6))
    return lo, hi
