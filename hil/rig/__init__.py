"""The field side of the HIL rig, on a bus: ``devices`` (the ten nodes' firmware models as
one set on the profile's schedule), ``plant_sim`` (the plant and that set answering the
controller's SYNCs over a CAN bus) and ``faults`` (what the rig can do wrong on purpose)."""
