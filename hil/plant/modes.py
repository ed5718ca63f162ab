"""The beam's assumed modes live with the controller's nominal model (hdfra_rt.core.beam);
the plant uses the same shapes. Re-exported here for the plant's modules."""
from hdfra_rt.core.beam import (  # noqa: F401
    N_MODES,
    ModalShapes,
    beam_frequency_hz,
    clamped_free_roots,
    pinned_free_roots,
)
