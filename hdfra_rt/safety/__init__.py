"""Safety supervisor: the fixed check after every controller substep (STYLE.md, the
libfranka-style safety chain). See docs/safety.md.

* ``hdfra_rt.safety.config`` -- the typed schema and ``safety.toml`` defaults
  (``load_safety_config``).
* ``hdfra_rt.safety.supervisor`` -- the compiled ``Supervisor`` (C state, ``check``
  ``noexcept nogil``), its cause and event enums and the safe-state / re-arm frames.
"""
from .config import DEFAULT_SAFETY_FILE, SafetyConfig, load_safety_config  # noqa: F401
