"""`hdfra-hil bench`'s sections, one module each: plant (plant.py: the fixed-step compiled
plant against solve_ivp) and hil (rig.py: the HIL rig's own speed, over the bus and direct).
The controller's benches are hdfra_rt's (hdfra_rt/bench/)."""
