"""Python mirror of the constants in io_types.pxd (a test keeps them equal)."""
FRESH_ENCODERS = 1
FRESH_PRESSURES = 2
FRESH_STRAINS = 4
FRESH_VALVE_STATUS = 8
N_JOINTS = 3
N_MODES = 2
